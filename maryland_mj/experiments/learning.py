"""Residual policy learning on the training split, with Stable-Baselines3's PPO.

Needs the ``rl`` extra (``pip install -e ".[rl]"``: Stable-Baselines3 and torch's CPU
build); nothing else in the package imports this module. ``maryland-bench learn`` runs
`train_residual`; the policy it writes (`bench.policies`) is scored by ``maryland-bench
score`` with NumPy alone.

What is learned (docs/controllers.md, "The learned baseline"): a residual voltage on a
committed classical controller (`controllers.ResidualPolicy`), decided every `every`
control periods from `controllers.residual.residual_observation`, bounded by
``scale · V_max``, its network's last layer zero at the start (the untrained policy is
the base controller). Episodes are the environment's training distribution
(``maryland_mj/MarylandTracking-v0`` with ``trajectory="random"``: one of the training
split's conditions on a random minimum-jerk trajectory, 3 s as the split's tasks), many
at once on the native vector environment. The reward of one decision is

    r = −Σ_periods log((e_t / e_ref,c)² + FLOOR²)  −  effort_weight · every · |a|²

over the `every` control periods it holds: e_t the platform's error at the sample, e_ref,c
the reference controller's RMS error on the training split's task of the episode's
condition c, `a` ∈ [−1, 1]³ the normalised residual. The first term is the per-sample
form of the score's logarithm: the score is the geometric mean over tasks of
e_ref / RMS(e), and an episode's mean of log (e_t / e_ref)² is the log of the geometric
mean of the squared ratio over its samples. Both are scale-free — tracking 10 % better
counts the same in every condition — where the squared error itself would let the worst
tracked conditions drown the others (under the tuned PID, (e / e_ref)² is about 4e-4 a
sample in the ideal condition and about 1 on the rig). A diverged episode counts, for
each period it did not run, what a failed task counts in the score (e / e_ref =
1 / SCORE_FLOOR): ending an episode early never pays. The budget is
CPU time; the validation split (`VALIDATION_SPLIT`) scores the policy at the start and at
checkpoints, by the benchmark's own score, and the best one is written (the start, the
base controller itself, included: the result is never worse than its start on the
validation split).
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from maryland_mj.controllers.policy import FEEDFORWARD_BLOCKS, OBSERVATION_BLOCKS
from maryland_mj.controllers.residual import (
    OBSERVATION_CLIP,
    RESIDUAL_BLOCKS,
    Network,
    residual_observation,
)

from ..bench.policies import POLICY_FORMAT, write_policy
from ..bench.registry import build_controller
from ..bench.score import SCORE_FLOOR
from ..vector_env import MarylandTrackingVectorEnv
from .tuning.objective import loaded_suite, split_cost
from .tuning.protocol import TRAIN_SPLIT, VALIDATION_SPLIT
from .tuning.runner import _cpu_seconds

__all__ = ["ResidualVecEnv", "export_network", "train_residual"]

FLOOR = 1e-3
"""The smallest error ratio e / e_ref the reward tells apart (the episode's first samples,
where both errors are 0)."""

EPISODE_S = 2.999
"""Episode length (s): the training split's task length (3 s) less one period, so that an
episode's 3000 steps (one per sample, the last applying the final sample's voltage) are
a whole number of decisions for the default `every`: every episode's decisions then fall
on the periods a scored run's do (k % every == 0), episode after episode."""

PPO_SETTINGS = {
    # decisions per member per rollout: 16 members x 128 x 10 ms = 20 s simulated
    "n_steps": 128,
    "batch_size": 512,
    "n_epochs": 10,
    "gamma": 0.99,  # horizon ~100 decisions = 1 s, a move's time scale
    "gae_lambda": 0.95,
    "learning_rate": 3e-4,
    "clip_range": 0.2,
    "ent_coef": 0.0,
}
"""PPO's hyperparameters (Stable-Baselines3's defaults but for the rollout length)."""

HIDDEN = (64, 64)
"""The policy network's hidden layers (tanh), as Stable-Baselines3's default MLP."""


class ResidualVecEnv(VecEnv):
    """The residual task over `MarylandTrackingVectorEnv`, as a Stable-Baselines3 VecEnv.

    One step is one decision: `every` control periods in which each member's base
    controller runs every period and the agent's residual is held. A member whose
    episode ends inside a decision is reset there (same-step autoreset) and runs its
    base controller alone until the next decision; the transition reports the end,
    with the terminal observation and whether it was a time limit.

    Parameters
    ----------
    base : str
        The base controller's spec.
    num_envs : int
        Members stepped in one batch.
    every : int
        Control periods per decision.
    scale : float
        The residual's bound as a fraction of V_max.
    effort_weight : float
        Weight of |a|² per control period in the reward (mm² per unit action²).
    threads : int
        Threads that step the physics.
    """

    def __init__(
        self,
        base: str,
        num_envs: int = 16,
        *,
        every: int = 10,
        scale: float = 0.2,
        effort_weight: float = 0.01,
        threads: int = 1,
    ) -> None:
        self.venv = MarylandTrackingVectorEnv(
            num_envs,
            trajectory="random",
            duration=EPISODE_S,
            feedforward=True,  # the flat observations carry V_ff, which the policy reads
            autoreset_mode="SameStep",
            threads=threads,
        )
        self.bases = [build_controller(base) for _ in range(num_envs)]
        member = self.venv.envs[0]
        self.control_period = member.settings.control_period
        self.v_max = member.v_max
        self.every, self.scale, self.effort_weight = every, scale, effort_weight
        train = loaded_suite(TRAIN_SPLIT)
        self.reference_mm = {t.condition: train.reference_rms_mm[t.name] for t in train.tasks}
        self.periods_per_episode = round(EPISODE_S / self.control_period) + 1
        size = 3 * len(RESIDUAL_BLOCKS)
        observation_space = gymnasium.spaces.Box(
            -OBSERVATION_CLIP, OBSERVATION_CLIP, (size,), dtype=np.float32
        )
        action_space = gymnasium.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        super().__init__(num_envs, observation_space, action_space)
        self.periods = 0  # control periods simulated, every member counted
        self.episodes = 0
        self._actions = np.zeros((num_envs, 3))
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, dtype=int)

    # ------------------------------------------------------------------ VecEnv API

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        flat, _ = self.venv.reset(seed=seed)
        for base in self.bases:
            base.reset(self.control_period, self.v_max)
        self._reset_seeds()
        self._returns[:], self._lengths[:] = 0.0, 0
        return _observation(flat).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)

    def step_wait(self):
        n = self.num_envs
        residual = self.scale * self.v_max * self._actions
        rewards = np.zeros(n)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        fresh = np.zeros(n, dtype=bool)  # a new episode began inside this decision
        volts = np.empty((n, 3))
        weights = np.empty(n)
        for _ in range(self.every):
            for i, (env, base) in enumerate(zip(self.venv.envs, self.bases, strict=True)):
                volts[i] = base.update(env.observation)
                if not fresh[i]:
                    volts[i] += residual[i]
                weights[i] = self.reference_mm[env.condition] ** -2
            flat, reward, terminated, truncated, info = self.venv.step(volts)
            self.periods += n
            ended = terminated | truncated
            # The env's reward is −|p − p_d|² in mm² (0 for the step that ends an episode,
            # which observes no new sample): the log of its ratio to the reference's.
            ratio2 = -reward * weights
            counted = ~fresh & ~ended
            rewards[counted] -= np.log(ratio2[counted] + FLOOR**2)
            for i in np.flatnonzero(ended & ~fresh):
                dones[i] = True
                final = np.asarray(info["final_obs"][i], dtype=float)
                infos[i]["terminal_observation"] = _observation(final).astype(np.float32)
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if terminated[i]:  # diverged: the periods it did not run, at the floor
                    ran = int(info["final_info"]["samples"][i])
                    missed = max(self.periods_per_episode - ran, 0) + 1
                    rewards[i] -= missed * np.log(SCORE_FLOOR**-2)
            for i in np.flatnonzero(ended):
                self.bases[i].reset(self.control_period, self.v_max)
                fresh[i] = True
        rewards -= self.effort_weight * self.every * np.sum(self._actions**2, axis=1)
        self._returns += rewards
        self._lengths += 1
        for i in np.flatnonzero(dones):
            infos[i]["episode"] = {"r": float(self._returns[i]), "l": int(self._lengths[i])}
            self._returns[i], self._lengths[i] = 0.0, 0
            self.episodes += 1
        # the last period's observations (a member that ended: its new episode's first)
        return _observation(flat).astype(np.float32), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [
            getattr(self.venv.envs[i], method_name)(*args, **kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


_FLAT_BLOCKS = [name for name, _ in (*OBSERVATION_BLOCKS, *FEEDFORWARD_BLOCKS)]
"""The blocks of the environment's flat observation with the feed-forward, in order."""


def _observation(flat: np.ndarray) -> np.ndarray:
    """The policy's observation from the environment's flat ones (shape (..., 21), raw
    units, `controllers.policy`'s layout): the fields `residual_observation` reads."""
    fields = ("theta", "omega", "theta_des", "omega_des", "alpha_des", "voltage_ff")
    starts = [3 * _FLAT_BLOCKS.index(name) for name in fields]
    return residual_observation(*(flat[..., i : i + 3] for i in starts))


def export_network(model: PPO) -> Network:
    """The deterministic policy of a PPO MLP (the Gaussian's mean, clipped to [−1, 1]) as
    a NumPy `Network`: the actor's tanh layers and its action layer."""
    policy = model.policy
    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(policy.action_net)
    return Network(
        [layer.weight.detach().double().numpy().copy() for layer in layers],
        [layer.bias.detach().double().numpy().copy() for layer in layers],
    )


def _header(base: str, settings: dict[str, Any], training: dict[str, Any]) -> dict[str, Any]:
    import stable_baselines3

    from ..bench.provenance import versions

    return {
        "format": POLICY_FORMAT,
        "base": base,
        "scale": settings["scale"],
        "every": settings["every"],
        "algorithm": "PPO",
        "settings": settings,
        "training": training,
        "versions": {
            **versions(),
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        },
    }


class _Budget(BaseCallback):
    """Stops training when the CPU budget is spent; validates at the checkpoints."""

    def __init__(self, deadline_cpu_s: float, validate: Callable[[], None], every_s: float):
        super().__init__()
        self.deadline, self.validate, self.every_s = deadline_cpu_s, validate, every_s
        self.next_check = _cpu_seconds() + every_s

    def _on_step(self) -> bool:
        return _cpu_seconds() < self.deadline

    def _on_rollout_end(self) -> None:
        if _cpu_seconds() >= self.next_check:
            self.validate()
            self.next_check = _cpu_seconds() + self.every_s


def _ppo(env: VecEnv, seed: int, num_envs: int) -> PPO:
    """PPO on `env` (`PPO_SETTINGS`, `HIDDEN`), its residual starting at exactly zero."""
    model = PPO(
        "MlpPolicy",
        env,
        seed=seed,
        device="cpu",
        policy_kwargs={
            "net_arch": {"pi": list(HIDDEN), "vf": list(HIDDEN)},
            "activation_fn": torch.nn.Tanh,
            "log_std_init": -1.5,  # exploration std 0.22 of the bound (1.6 V)
        },
        # a whole number of minibatches per rollout however few the members
        **{**PPO_SETTINGS, "batch_size": min(PPO_SETTINGS["batch_size"], 128 * num_envs)},
    )
    with torch.no_grad():  # the untrained policy is the base controller, bit for bit
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    return model


class _Checkpoints:
    """The policy scored on the validation split at each call; the best one so far.

    Each call exports the network to ``out/checkpoints/``, scores it by the benchmark's
    score on `VALIDATION_SPLIT`, records it in `history` and prints a progress line.
    """

    def __init__(
        self,
        out: Path,
        base: str,
        settings: dict[str, Any],
        env: ResidualVecEnv,
        progress: Callable[[str], None] | None,
        started: tuple[float, float],
    ) -> None:
        self.out, self.base, self.settings, self.env = out, base, settings, env
        self.progress = progress
        self.model: PPO | None = None
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] = {}
        self.cpu0, self.wall0 = started  # CPU and monotonic seconds at the training's start

    def record(self) -> dict[str, Any]:
        """The training so far: its splits, simulated and CPU time, the validations."""
        return {
            "split": TRAIN_SPLIT,
            "validation": VALIDATION_SPLIT,
            "periods": self.env.periods,
            "simulated_s": self.env.periods * self.env.control_period,
            "decisions": int(self.model.num_timesteps),
            "episodes": self.env.episodes,
            "cpu_s": _cpu_seconds() - self.cpu0,
            "wall_s": time.monotonic() - self.wall0,
            "validation_evaluations": len(self.history),
            "history": self.history,
        }

    def __call__(self) -> None:
        decisions = int(self.model.num_timesteps)
        network = export_network(self.model)
        path = self.out / "checkpoints" / f"decisions_{decisions:09d}.npz"
        write_policy(path, network, _header(self.base, self.settings, self.record()))
        score = split_cost(VALIDATION_SPLIT, [f"residual(policy={str(path.resolve())!r})"])
        entry = {
            "decisions": decisions,
            "simulated_s": self.env.periods * self.env.control_period,
            "cpu_s": _cpu_seconds() - self.cpu0,
            "validation_score": score[0]["score"],
            "file": path.name,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        }
        self.history.append(entry)
        best = self.best.get("validation_score", -math.inf)
        if math.isfinite(entry["validation_score"]) and entry["validation_score"] > best:
            self.best = {**entry, "network": network}  # ties keep the earlier checkpoint
        if self.progress:
            self.progress(
                f"[{entry['cpu_s'] / 60:5.1f} of {self.settings['cpu_budget_s'] / 60:.0f} min "
                f"CPU] {entry['simulated_s'] / 3600:6.2f} h simulated, {self.env.episodes} "
                f"episodes: validation score {entry['validation_score']:.3f} (best "
                f"{self.best['validation_score']:.3f} at {self.best['decisions']} decisions)"
            )

    def write_best(self, path: Path) -> Path:
        """The best checkpoint as the policy file, with the whole training's record."""
        training = {
            **self.record(),
            "chosen": {k: v for k, v in self.best.items() if k != "network"},
        }
        return write_policy(path, self.best["network"], _header(self.base, self.settings, training))


def train_residual(
    base: str,
    out: str | Path,
    *,
    seed: int = 0,
    cpu_budget_s: float = 1800.0,
    validate_every_s: float = 300.0,
    num_envs: int = 16,
    every: int = 10,
    scale: float = 0.2,
    effort_weight: float = 0.01,
    progress: Callable[[str], None] | None = print,
) -> Path:
    """Train a residual policy on `base` and write the one the validation split chose.

    Parameters
    ----------
    base : str
        The base controller's spec (a committed tuning's, e.g. the score-tuned PID).
    out : str or Path
        Folder for ``policy.npz`` (the chosen policy) and ``checkpoints/``.
    seed : int
        Seeds PPO (its network, sampling) and the episodes.
    cpu_budget_s : float
        CPU seconds of the whole run, validations included (this process and its
        children).
    validate_every_s : float
        CPU seconds between validations (each ~1 s: the 7 tasks of the split).
    num_envs, every, scale, effort_weight
        As for `ResidualVecEnv`.
    progress : callable, optional
        Receives one line per validation.

    Returns
    -------
    Path
        The written policy file.
    """
    started = _cpu_seconds(), time.monotonic()
    torch.set_num_threads(1)  # a small MLP: threads only contend with the physics
    out = Path(out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    settings = {
        "every": every,
        "scale": scale,
        "effort_weight": effort_weight,
        "num_envs": num_envs,
        "episode_s": EPISODE_S,
        "hidden": list(HIDDEN),
        "ppo": PPO_SETTINGS,
        "seed": seed,
        "cpu_budget_s": cpu_budget_s,
    }
    raw = ResidualVecEnv(base, num_envs, every=every, scale=scale, effort_weight=effort_weight)
    raw.seed(seed)
    checkpoints = _Checkpoints(out, base, settings, raw, progress, started)
    env = VecNormalize(raw, norm_obs=False, norm_reward=True, gamma=PPO_SETTINGS["gamma"])
    checkpoints.model = model = _ppo(env, seed, num_envs)
    checkpoints()  # the start: the base controller itself
    budget = _Budget(checkpoints.cpu0 + cpu_budget_s, checkpoints, validate_every_s)
    model.learn(total_timesteps=10**12, callback=budget)
    checkpoints()  # the end
    env.close()
    return checkpoints.write_best(out / "policy.npz")
