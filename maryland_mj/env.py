"""The tracking task as a Gymnasium environment, for learned controllers.

Importing this module registers ``maryland_mj/MarylandTracking-v0``::

    import gymnasium
    import maryland_mj.env  # noqa: F401 - registers the environment

    env = gymnasium.make("maryland_mj/MarylandTracking-v0", trajectory="random")

One step is one control period. The physics is the runner's own: the environment steps
a `simulation.Episode`, the loop `simulate` runs, given the action as the period's
voltage, so a controller driven through the environment gives bit for bit the run
`simulate` gives (tested), and the plant options are `simulate`'s. A trained policy
comes back into the benchmark as a `maryland_mj.controllers.PolicyController`, which
reads the same observation vector (`maryland_mj.controllers.policy.observation_vector`).

- **Action**: the three motor voltages (V), ``Box(−V_max, V_max)``, clipped as the runner
  clips a controller's voltage (``normalize=True``: in [−1, 1], times V_max).
- **Observation**: θ, θ̇, θ_d, θ̇_d, θ̈_d and, with ``feedforward=True``, Tm_des and V_ff,
  a flat ``Box`` (layout and scales in `maryland_mj.controllers.policy`); the same as a
  `maryland_mj.controllers.Observation`, exposed as ``env.unwrapped.observation`` so that any
  `Controller` can drive the environment.
- **Reward** after the period: −(platform_weight·|p − p_d|²/mm² + angle_weight·Σ_i
  (θ_d − θ)² + torque_weight·Σ_i (Tm_des − Kt·i)²) at the new sample, from the plant's own
  state (no measurement noise). By default only the first: the per-sample summand of the
  platform's squared RMS error, the measure the suite scores (an episode's rewards add up
  to −N·RMS² in mm²); the others are the per-sample terms of the paper's angle and torque
  SSE. The last step, which applies the voltage of the final sample, observes nothing new
  and earns 0.
- **Episode**: one trajectory (``"paper"``, ``"circle"``, ``"helix"``, ``"minjerk"``,
  ``"hold"``, or ``"random"``: minimum-jerk moves through waypoints drawn from the
  environment's seeded ``np_random`` inside the workspace); ``terminated`` when the run
  diverges (the runner's rules), ``truncated`` at the trajectory's end. ``info`` holds the
  time, the running SSE of the angle and torque errors per motor and of the platform
  error (``sse_platform_mm2``, mm²), and at the end the
  full metrics (``info["metrics"]``; ``env.unwrapped.result()`` is the whole run).
- **The training distribution** (``conditions="maryland-train-v1"`` with
  ``trajectory="random"``: what ``gymnasium.make(ENV_ID)`` gives unless told otherwise):
  each episode draws one of the training split's conditions (ideal, a rig, a payload, a
  load step, a push, plant mismatch; uniformly, from ``np_random``) and runs it on a
  random trajectory — never one of a validation or test suite's, so that a policy is not
  trained on the tasks it is selected or scored on. ``info["condition"]`` names it. A
  validation or test suite is refused as ``conditions``.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from maryland_mj.controllers.base import (
    Controller,
    Observation,
    check_flag,
    check_integer,
    check_number,
)
from maryland_mj.controllers.policy import observation_scale, observation_size, observation_vector

from .bench.metrics import compute_metrics
from .physics.trajectories import (
    TRAJECTORIES,
    get_trajectory,
    random_minimum_jerk,
)
from .simulation import (
    ClosedLoop,
    Episode,
    RunSettings,
    SimulationDiverged,
    SimulationResult,
    reachable_run_times,
)

__all__ = ["ENV_ID", "TRAJECTORY_CHOICES", "MarylandTrackingEnv", "random_minimum_jerk"]

ENV_ID = "maryland_mj/MarylandTracking-v0"
"""The registered id (Gymnasium's namespace/name-version convention)."""

TRAIN_SPLIT = "maryland-train-v1"
"""The training suite whose conditions `gymnasium.make(ENV_ID)` draws its episodes from
(the score objective's training split, `experiments.tuning.TRAIN_SPLIT`)."""

TRAJECTORY_CHOICES = (*TRAJECTORIES, "random")
"""Episode trajectories: the built-in ones, or "random" minimum-jerk waypoints."""

PLATFORM_WEIGHT = 1.0
"""Default weight of |p − p_d|² in mm² in the reward (1/mm²): the per-sample summand of the
platform's squared RMS error, the benchmark's measure (an episode's rewards sum to −N·RMS²
in mm², N samples)."""

ANGLE_WEIGHT = 0.0
"""Default weight of Σ (θ_d − θ)² in the reward (1/rad²; 1e4 makes 1 mrad on each joint
cost 0.03)."""

TORQUE_WEIGHT = 0.0
"""Default weight of Σ (Tm_des − Tm)² in the reward (1/(N·m)²; the paper's torque error,
which is no tracking measure: a policy rewarded by it alone learns to pass the
feed-forward through)."""

LOST_PLATFORM_MM = 1e3
"""The platform error (mm) a sample without a platform pose counts in the reward (the
decoupled plant's angles beyond the workspace): the workspace's size, never NaN."""


class _Policy(Controller):
    """Stands in for the agent in the run's record (`result`)."""

    name = "gymnasium_policy"

    def update(self, obs: Observation) -> NDArray[np.float64]:  # pragma: no cover - unused
        raise NotImplementedError


class MarylandTrackingEnv(gymnasium.Env):
    """The Maryland manipulator's tracking task (see the module docstring).

    Parameters
    ----------
    trajectory : str
        One of `TRAJECTORY_CHOICES`.
    settings : RunSettings, optional
        The plant, its physics and the rig, as for `maryland_mj.simulate` (default:
        `RunSettings()`); disturbance times must lie inside every episode.
    feedforward : bool
        Observe the desired motor torque and the feed-forward voltage too.
    normalize : bool
        Normalised observation and action in [−1, 1] (see `maryland_mj.controllers.policy`).
    platform_weight, angle_weight, torque_weight : float
        Reward weights (1/mm², 1/rad², 1/(N·m)²), ≥ 0.
    render_mode : {None, "rgb_array"}
        "rgb_array" renders the mechanism with MuJoCo's renderer (needs OpenGL).
    width, height : int
        Rendered image size (pixels).
    conditions : str, optional
        A training suite (``"maryland-train-v1"``, `TRAIN_SPLIT`, or a suite file of split
        ``train``) whose conditions the episodes draw from, one per episode, on
        ``trajectory="random"`` (see the module docstring); by default `TRAIN_SPLIT` on
        random episodes, none otherwise, None for none. ``gymnasium.make(ENV_ID)`` is
        random episodes of this training distribution.
    **overrides
        `RunSettings` fields that replace those of `settings` (``plant="decoupled"``,
        ``duration=2.0``, ...), so that ``gymnasium.make(ENV_ID, duration=2.0)`` works.

    Raises
    ------
    ValueError
        An unknown trajectory, bad plant settings, reward weights that are not finite
        numbers >= 0, a flag that is not True or False, an image size below 1 pixel, a
        bad render mode.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        trajectory: str = "paper",
        settings: RunSettings | None = None,
        *,
        feedforward: bool = True,
        normalize: bool = False,
        platform_weight: float = PLATFORM_WEIGHT,
        angle_weight: float = ANGLE_WEIGHT,
        torque_weight: float = TORQUE_WEIGHT,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        conditions: str | None = "default",
        **overrides: Any,
    ) -> None:
        if conditions == "default":  # random episodes draw the training distribution
            conditions = TRAIN_SPLIT if trajectory == "random" else None
        if trajectory not in TRAJECTORY_CHOICES:
            raise ValueError(
                f"unknown trajectory {trajectory!r}; choose one of {list(TRAJECTORY_CHOICES)}"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.trajectory_name = trajectory
        self.settings = RunSettings.of(settings, **overrides)
        self.params = self.settings.params
        self._conditions, self._held_out = None, ()
        self.condition: str | None = None  # the episode's, when drawn from a suite
        if conditions is not None:
            if trajectory != "random":
                raise ValueError(
                    "conditions draw the suite's training distribution: trajectory must be "
                    f"'random' (a named one is one of its held-out tasks), got {trajectory!r}"
                )
            self._conditions, self._held_out = _suite_distribution(conditions, self.settings)
        self.feedforward = check_flag("MarylandTrackingEnv", "feedforward", feedforward)
        self.normalize = check_flag("MarylandTrackingEnv", "normalize", normalize)
        owner = "MarylandTrackingEnv"
        self.platform_weight = check_number(owner, "platform_weight", platform_weight, low=0.0)
        self.angle_weight = check_number(owner, "angle_weight", angle_weight, low=0.0)
        self.torque_weight = check_number(owner, "torque_weight", torque_weight, low=0.0)
        self.render_mode = render_mode
        self.width = check_integer(owner, "width", width, low=1)
        self.height = check_integer(owner, "height", height, low=1)
        v_max = self.params.motor.v_max
        self.v_max = v_max
        self._scale = observation_scale(self.feedforward, v_max) if self.normalize else None
        bound = 1.0 if self.normalize else v_max
        self.action_space = spaces.Box(-bound, bound, shape=(3,), dtype=np.float64)
        size = observation_size(self.feedforward)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)
        self._loop: ClosedLoop | None = None  # the episode's run
        self._episode: Episode | None = None  # what steps it
        self._check_settings()
        self._renderer = None

    def _check_settings(self) -> None:
        """Build one run now, so that bad settings fail at construction, not at reset
        (a "random" episode: one drawn with a fixed seed, as long as every one of them)."""
        if self.trajectory_name == "random":
            trajectory = random_minimum_jerk(np.random.default_rng(0), self.params)
        else:
            trajectory = get_trajectory(self.trajectory_name)
        ClosedLoop(trajectory, self.settings)
        for settings in (self._conditions or {}).values():  # their times and workspace
            reachable_run_times(trajectory, settings.for_duration(trajectory.duration))

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode at rest at the trajectory's start; (observation, info).

        Raises
        ------
        ValueError
            Any `options`: the environment takes none (its episode is set by its
            constructor), and an option it ignored would look applied.
        """
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        super().reset(seed=seed)
        settings, self.condition = self.settings, None
        if self._conditions is not None:
            names = list(self._conditions)
            self.condition = names[int(self.np_random.integers(len(names)))]
            settings = self._conditions[self.condition]
        if self.trajectory_name == "random":
            trajectory = random_minimum_jerk(self.np_random, self.params)
            while any(np.array_equal(trajectory.waypoints, w) for w in self._held_out):
                trajectory = random_minimum_jerk(self.np_random, self.params)
        else:
            trajectory = get_trajectory(self.trajectory_name)
        self._episode = episode = Episode(trajectory, settings, _Policy())
        self._loop = episode.run
        self._sse_angle, self._sse_torque = np.zeros(3), np.zeros(3)
        self._sse_platform_mm2 = 0.0
        self._diverged = None
        with episode.running():
            episode.observe()
        self._accumulate()
        return self._vector(), self._info()

    def step(self, action):
        """One control period with `action`: (observation, reward, terminated, truncated, info).

        Raises
        ------
        ValueError
            The action is not three finite numbers.
        RuntimeError
            Stepping an episode that has ended (reset first), or a member of a vector
            environment (which steps its members itself).
        """
        if self._episode is not None and self._episode.seated:
            raise RuntimeError(  # its plant only moves when the batch steps
                "this environment is a member of a vector environment: step that instead"
            )
        volt = self.action_voltage(action)
        episode = self._episode
        with episode.running():
            if episode.hold(volt):
                episode.step()
            if episode.outcome is None:
                episode.observe()
        self._note_divergence()
        return self.outcome()

    def render(self) -> NDArray[np.uint8] | None:
        """The mechanism at the current sample (rgb_array), or None without a render mode."""
        if self.render_mode is None or self._loop is None:
            return None
        if not self.settings.mujoco:
            raise ValueError("the decoupled plant has no mechanism to render")
        renderer, data = self._render_target()
        data.qpos[:] = self._loop.plant.qpos_log[min(self._loop.k, self._loop.last)]
        import mujoco

        mujoco.mj_kinematics(renderer.model, data)
        renderer.update_scene(data, camera="front")
        return renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            with contextlib.suppress(Exception):
                self._renderer[0].close()
            self._renderer = None

    # ---------------------------------------------------------------------- the run

    @property
    def observation(self) -> Observation:
        """The current sample's `maryland_mj.controllers.Observation`: what a controller sees."""
        if self._loop is None:
            raise RuntimeError("call reset() first")
        return self._loop.obs

    def result(self) -> SimulationResult:
        """The finished episode as `simulate` returns it."""
        if self._episode is None or not isinstance(self._episode.outcome, SimulationResult):
            raise RuntimeError("the episode is not finished")
        return self._episode.outcome

    # ------------------------------------- a step in three parts, for a batch's physics

    @property
    def loop(self) -> ClosedLoop | None:
        """The episode's run (None before the first reset): its plant is what a batch
        steps."""
        return self._loop

    def seat(self, physics, row: int) -> None:
        """The episode's run lives in `row` of a vector environment's batch `physics`
        from now on (its plant seated there at its first sample)."""
        self._episode.seat(physics, row)

    def action_voltage(self, action) -> NDArray[np.float64]:
        """The voltage (V) of an action, once the episode is known to be going on.

        Raises
        ------
        RuntimeError
            The episode has ended, or not begun.
        ValueError
            The action is not three finite numbers.
        """
        loop = self._loop
        if loop is None or loop.finished or self._diverged is not None:
            raise RuntimeError("the episode has ended (or not begun): call reset()")
        return self._voltage(action)

    def hold(self, volt: NDArray[np.float64]) -> bool:
        """Hold `volt` (V, from `action_voltage`) for the period without stepping it;
        whether the period is to be stepped (not when the run ended or diverged now)."""
        going = self._episode.hold(volt)
        self._note_divergence()
        return going

    def stepped(self, failed: bool = False) -> None:
        """The held period has been stepped (by a batch; `failed`: MuJoCo raised for the
        run's row): the run's checks, then the new sample observed."""
        episode = self._episode
        episode.stepped(failed)
        self._note_divergence()
        if episode.outcome is None:
            episode.observe()

    def outcome(self) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """`step`'s answer once the period has been stepped and the sample observed:
        (observation, reward, terminated, truncated, info)."""
        loop = self._loop
        reward = 0.0
        if self._diverged is None and not loop.finished:
            reward = self._accumulate()
            if not math.isfinite(reward):  # the state ran away: end it now (`Episode.check`)
                self._episode.check()
                self._note_divergence()
        terminated = self._diverged is not None
        if terminated:
            reward = 0.0
        truncated = loop.finished
        info = self._info()
        if truncated:
            info["metrics"] = compute_metrics(self.result())
        return self._vector(), reward, terminated, truncated, info

    # ---------------------------------------------------------------------- helpers

    def _note_divergence(self) -> None:
        """The episode's divergence (with its MuJoCo messages), once it diverged."""
        if isinstance(self._episode.outcome, SimulationDiverged):
            self._diverged = str(self._episode.outcome)

    def _voltage(self, action) -> NDArray[np.float64]:
        action = np.asarray(action, dtype=float)
        if action.shape != (3,):
            raise ValueError(
                f"action must have shape (3,) (three motor voltages), got {action.shape}"
            )
        if not all(map(math.isfinite, action.tolist())):  # 3 floats: cheaper than NumPy's
            raise ValueError(f"action must be finite, got {action.tolist()}")
        return action * self.v_max if self.normalize else action

    def _vector(self) -> NDArray[np.float64]:
        return observation_vector(self._loop.obs, self.feedforward, self._scale)

    def _accumulate(self) -> float:
        angle, torque = self._loop.errors()
        angle2, torque2 = angle * angle, torque * torque
        self._sse_angle += angle2
        self._sse_torque += torque2
        platform_mm = 1e3 * self._loop.platform_error()
        if not math.isfinite(platform_mm):
            platform_mm = LOST_PLATFORM_MM
        self._sse_platform_mm2 += platform_mm * platform_mm
        # Three terms each, summed in Python (a NumPy sum costs ~1 µs a call; same order,
        # same bits): this runs once per step.
        a0, a1, a2 = angle2.tolist()
        t0, t1, t2 = torque2.tolist()
        return -(
            self.platform_weight * platform_mm * platform_mm
            + self.angle_weight * (a0 + a1 + a2)
            + self.torque_weight * (t0 + t1 + t2)
        )

    def _info(self) -> dict[str, Any]:
        loop = self._loop
        info = {
            "t": float(loop.obs.t),
            "samples": min(loop.k + 1, loop.t.size),
            "sse_angle": self._sse_angle.copy(),
            "sse_platform_mm2": self._sse_platform_mm2,
            "sse_torque": self._sse_torque.copy(),
        }
        if self._diverged is not None:
            info["diverged"] = self._diverged
        if self.condition is not None:
            info["condition"] = self.condition
        return info

    def _render_target(self):
        if self._renderer is None:
            global _RENDER_ERROR
            if _RENDER_ERROR is not None:  # a second try would abort the process (MuJoCo)
                raise RuntimeError(_RENDER_ERROR)
            import mujoco

            from .physics.model import load_model

            model = load_model(self.params, variant=self.settings.variant, scene=True)
            try:
                renderer = mujoco.Renderer(model, self.height, self.width)
            except Exception as exc:  # no OpenGL context: MuJoCo's FatalError, ImportError
                _RENDER_ERROR = (
                    f"cannot render: MuJoCo found no OpenGL context ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0] if str(exc) else ''}); without a screen set "
                    "MUJOCO_GL=egl (Mesa's libegl) or osmesa before Python starts"
                )
                raise RuntimeError(_RENDER_ERROR) from None
            self._renderer = (renderer, mujoco.MjData(model))
        return self._renderer


_RENDER_ERROR: str | None = None
"""Why MuJoCo could not make a renderer in this process, once it failed (MuJoCo aborts the
process on a second attempt after a failed OpenGL context)."""


def _suite_distribution(
    suite_name: str, base: RunSettings
) -> tuple[dict[str, RunSettings], tuple[np.ndarray, ...]]:
    """A training suite's conditions as settings over `base` (its plant, rig and
    disturbances), and the waypoints of every validation and test suite's random
    trajectories (which an episode must not draw).

    Raises
    ------
    ValueError
        A suite that is not a ``train`` split: an environment never trains on the tasks
        that select or rank.
    """
    from .bench.suite import available_suites, load_suite
    from .physics.trajectories import RANDOM_PREFIX

    suite = load_suite(suite_name, check_reachable=False)
    if suite.split != "train":
        raise ValueError(
            f"conditions must come from a train suite (e.g. {TRAIN_SPLIT}); {suite.name} is "
            f"a {suite.split} suite"
        )
    conditions = {
        name: base.replace(**changes) for name, changes in suite.condition_settings.items()
    }
    held_out = []
    for name in available_suites():
        other = load_suite(name, check_reachable=False)
        if other.split == "train":
            continue
        random_ones = {t.trajectory for t in other.tasks if t.trajectory.startswith(RANDOM_PREFIX)}
        held_out += [np.asarray(get_trajectory(n).waypoints) for n in sorted(random_ones)]
    return conditions, tuple(held_out)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point=MarylandTrackingEnv,
        # gymnasium.make(ENV_ID) is the training distribution (the module docstring).
        kwargs={"trajectory": "random"},
        # gymnasium.make_vec(ENV_ID, num_envs=N) steps all N in one batch (vector_env).
        vector_entry_point="maryland_mj.vector_env:MarylandTrackingVectorEnv",
    )
