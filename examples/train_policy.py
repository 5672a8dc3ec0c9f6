"""Train a small policy with Stable-Baselines3 PPO, then score it like any controller.

The plumbing only: the benchmark's learned baseline (a residual policy on the
score-tuned PID, trained on the training split and chosen on the validation split,
scored with NumPy alone) is ``maryland-bench learn`` (docs/controllers.md, "The learned
baseline").

Not run in CI (it trains for minutes). Needs the `rl` extra (torch's CPU build is enough)::

    pip install -e ".[rl]"
    python examples/train_policy.py --minutes 5 --out results/ppo

It trains in `maryland_mj/MarylandTracking-v0` on seeded random minimum-jerk moves (2 s
episodes; normalised observation with the feed-forward blocks) and then runs, on the
paper trajectory, ``maryland-bench compare`` of the tuned PID and FOPID and this file's
`Policy` (a `PolicyController`: it reads the observation vector the environment gave in
training). The policy is residual: its action is added to the normalised feed-forward
voltage V_ff/V_max that the observation carries, in training (`Residual`) and in the
benchmark alike — the usual way to give a learned controller the model's open-loop part.

The environment's reward is now the platform error the suite scores, and its random
episodes draw the training split's conditions (docs/controllers.md). What the example
reached with its earlier reward — the paper's angle and torque errors (``angle_weight
1e4, torque_weight 1``, no platform term), on ideal episodes — is kept below as the
finding that made the change (2 shared cores, 5 minutes, 187 000 environment steps,
seed 0), on the paper trajectory, scored by ``maryland-bench compare``:

=====================================  ============  =============  ============
controller                             Σ torque SSE  Σ angle SSE    platform RMS
=====================================  ============  =============  ============
tuned PID, position error (committed)  198.9         159.4 rad²     17.2 mm
tuned FOPID, position error            11 656        71.8 rad²      11.4 mm
PPO, residual on V_ff, 5 minutes       12.9          698 771 rad²   617 mm
=====================================  ============  =============  ============

The policy has learned to pass the feed-forward voltage through: the obtained torque
follows the desired one (the lowest torque SSE of all) while the links turn away and the
platform ends 0.6 m off — the failure the paper's own feed-forward variants show too
(docs/paper-reproduction.md §3): torque error alone is no tracking measure, and five
minutes of PPO do not learn the feedback. The example's point is the plumbing: a policy
trained in the environment enters the same benchmark and is scored by the same metrics.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium
import numpy as np

import maryland_mj.env as menv
from maryland_mj.controllers import PolicyController

TRAINING = {"trajectory": "random", "duration": 2.0, "normalize": True, "feedforward": True}
FEEDFORWARD = slice(18, 21)
"""Where V_ff/V_max sits in the normalised observation (controllers.policy's layout)."""


class Residual(gymnasium.Wrapper):
    """The agent's action is added to the feed-forward voltage of the latest observation."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._feedforward = obs[FEEDFORWARD]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action + self._feedforward)
        self._feedforward = obs[FEEDFORWARD]
        return obs, reward, terminated, truncated, info


class Policy(PolicyController):
    """A trained residual PPO policy (a Stable-Baselines3 .zip) as a benchmark controller."""

    name = "ppo"

    def __init__(self, path: str = "results/ppo/policy.zip") -> None:
        from stable_baselines3 import PPO

        self.path = path
        model = PPO.load(path, device="cpu")

        def act(observation):
            action, _ = model.predict(observation, deterministic=True)
            return np.asarray(action, dtype=float) + observation[FEEDFORWARD]

        super().__init__(act, feedforward=TRAINING["feedforward"], normalize=TRAINING["normalize"])


def train(minutes: float, out: Path, seed: int) -> Path:
    """PPO for `minutes` of wall time; the saved policy's path."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def __init__(self, seconds: float) -> None:
            super().__init__()
            self.deadline = time.monotonic() + seconds

        def _on_step(self) -> bool:
            return time.monotonic() < self.deadline

    env = Residual(gymnasium.make(menv.ENV_ID, **TRAINING))
    model = PPO("MlpPolicy", env, seed=seed, n_steps=4096, batch_size=256, device="cpu")
    model.learn(total_timesteps=10**9, callback=Clock(60.0 * minutes))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "policy.zip"
    model.save(path)
    print(f"trained {model.num_timesteps} steps in {minutes:g} min; saved {path}")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--out", default="results/ppo")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    path = train(args.minutes, Path(args.out), args.seed)
    from maryland_mj import cli

    policy = f'{Path(__file__).resolve()}:Policy(path="{path}")'
    controllers = f"tuned_pid_position,tuned_fopid_position,{policy}"
    out = str(Path(args.out) / "compare")
    argv = ["compare", "--trajectory", "paper", "--controllers", controllers, "--out", out]
    cli.main([*argv, "--no-figures", "--quiet"])


if __name__ == "__main__":
    main()
