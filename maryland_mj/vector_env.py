"""Many tracking environments stepped in one batch: a native Gymnasium vector environment.

``gymnasium.make_vec("maryland_mj/MarylandTracking-v0", num_envs=N)`` builds it (the
environment registers it as its ``vector_entry_point``). Each member is a
`maryland_mj.env.MarylandTrackingEnv` (its seeding, trajectories, suite conditions,
observation, reward and info), and the vector environment is Gymnasium's
`SyncVectorEnv` over them (its seeding, autoreset modes, batched observations and
infos) with one change: per step, the physics of every member still going is one call
of `mujoco.batch.Batch.step` on `threads` threads (as `maryland_mj.simulate_batch`
steps its runs), instead of one `mj_step` per member. Member by member the results are
those of `SyncVectorEnv` over the single environments, bit for bit (tested).

Where no batch applies (the decoupled plant, the interpreted Python motor), use
``gymnasium.make_vec(..., vectorization_mode="sync")``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import concatenate, iterate

from .env import MarylandTrackingEnv
from .simulation import (
    BATCHED_MOTORS,
    BatchedLoop,
    ClosedLoop,
    PhysicsBatch,
    RunSettings,
    SimulationDiverged,
    mujoco_messages,
)

__all__ = ["MarylandTrackingVectorEnv"]


class MarylandTrackingVectorEnv(SyncVectorEnv):
    """`num_envs` tracking environments whose physics is stepped in one batch.

    Parameters
    ----------
    num_envs : int
        Number of member environments (≥ 1).
    trajectory : str
        As for `MarylandTrackingEnv`.
    settings : RunSettings, optional
        As for `MarylandTrackingEnv`; the plant must be "mujoco" with the "python" or
        "native" motor (the ones a batch steps).
    threads : int, optional
        Threads that step the physics, the calling one included (default 1).
    autoreset_mode : gymnasium.vector.AutoresetMode or str
        As for `gymnasium.vector.SyncVectorEnv` (default: next step).
    copy : bool
        Return a copy of the batched observations (as `SyncVectorEnv`).
    **kwargs
        Every other `MarylandTrackingEnv` argument (feedforward, normalize, reward
        weights, conditions, `RunSettings` fields such as ``duration=2.0``).

    Raises
    ------
    ValueError
        `num_envs` or `threads` not a whole number ≥ 1, a plant or motor no batch
        steps, or anything `MarylandTrackingEnv` refuses.
    """

    def __init__(
        self,
        num_envs: int = 1,
        trajectory: str = "paper",
        settings: RunSettings | None = None,
        *,
        threads: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        **kwargs: Any,
    ) -> None:
        for name, value in (("num_envs", num_envs), ("threads", 1 if threads is None else threads)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
        member = MarylandTrackingEnv(trajectory, settings, **kwargs)  # checks them once
        if not member.settings.mujoco or member.settings.motor not in BATCHED_MOTORS:
            raise ValueError(
                f"a batch steps the MuJoCo plant with the {' or '.join(BATCHED_MOTORS)} "
                f"motor, not plant {member.settings.plant!r} with motor "
                f"{member.settings.motor!r}: use gymnasium.make_vec(..., "
                "vectorization_mode='sync')"
            )
        members = iter([member, *(None for _ in range(num_envs - 1))])

        def make() -> MarylandTrackingEnv:
            return next(members) or MarylandTrackingEnv(trajectory, settings, **kwargs)

        super().__init__([make] * num_envs, copy=copy, autoreset_mode=autoreset_mode)
        self.threads = 1 if threads is None else threads
        self._physics: PhysicsBatch | None = None
        self._plants: list = [None] * num_envs
        for i, env in enumerate(self.envs):
            env._loop_class = BatchedLoop
            env._seat = lambda loop, i=i: self._seat(i, loop)

    # ------------------------------------------------------------------ the batch

    def _seat(self, i: int, loop: ClosedLoop) -> None:
        """A member's new episode: its plant into row i (once the batch exists)."""
        self._plants[i] = loop.plant
        if self._physics is not None:
            self._physics.seat(i, loop.plant)

    def _open(self) -> PhysicsBatch:
        """The batch of the members' plants (their episodes' initial states)."""
        if self._physics is None:
            if any(p is None for p in self._plants):
                raise RuntimeError("call reset() before step()")
            motor = self.envs[0].settings.motor
            self._physics = PhysicsBatch(self._plants, self.threads, motor)
        return self._physics

    def _step_physics(self, going: list[int]) -> None:
        """One control period of physics for the members `going` (their voltages held),
        then each one's divergence checks, as its own plant would run them."""
        physics = self._physics
        loops = [self.envs[i]._loop for i in going]
        # None while every member steps: the batch then skips its check of a row list.
        rows = None if len(going) == self.num_envs else np.array(going, dtype=np.int32)
        plant = loops[0].plant
        with mujoco_messages(physics.messages), physics.hook():
            failed = physics.step(rows, plant.n_sub, plant.remeasure, loops)
        if failed:  # what the member's own mj_step would have raised
            raise physics.failure(min(failed))
        for i, loop in zip(going, loops, strict=True):
            env = self.envs[i]
            try:
                loop.plant.stepped(loop.k - 1)
            except SimulationDiverged as exc:  # with its MuJoCo messages, as `running` adds
                env._diverged = str(SimulationDiverged(exc.time, exc.reason, tuple(loop.messages)))
                loop.k -= 1  # as in its own `apply`, which raises before counting the period
                continue
            loop.observe()

    # ------------------------------------------------------------------ gymnasium API

    def step(self, actions):
        """Step every member (see `gymnasium.vector.SyncVectorEnv.step`).

        Raises
        ------
        ValueError
            An action that is not three finite numbers.
        RuntimeError
            A member stepped past its episode's end with autoreset disabled, or a step
            before the first reset.
        """
        if self.closed:
            raise RuntimeError("the vector environment is closed")
        try:
            actions = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"actions must be numbers, shape ({self.num_envs}, 3), got {type(actions).__name__}"
            ) from None
        if actions.shape != (self.num_envs, 3):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 3) (three voltages per member), "
                f"got {actions.shape}"
            )
        self._open()
        mode = self.autoreset_mode
        resetting = (
            self._autoreset_envs.copy()
            if mode == AutoresetMode.NEXT_STEP
            else np.zeros(self.num_envs, dtype=bool)
        )
        # Every member's action is checked before any member moves: a refused one leaves
        # the whole batch as it was.
        volts = {
            i: env._checked_action(action)
            for i, (action, env) in enumerate(
                zip(iterate(self.action_space, actions), self.envs, strict=True)
            )
            if not resetting[i]
        }
        going = []
        for i, volt in volts.items():
            env = self.envs[i]
            loop = env._loop
            try:
                loop.apply(volt, "action")  # clipped and held; the batch steps it below
            except SimulationDiverged as exc:
                env._diverged = str(SimulationDiverged(exc.time, exc.reason, tuple(loop.messages)))
                continue
            if not loop.finished:
                going.append(i)
        if going:
            self._step_physics(going)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if resetting[i]:
                self._env_obs[i], info = env.reset()
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
            else:
                obs, reward, terminated, truncated, info = env._outcome()
                self._env_obs[i], self._rewards[i] = obs, reward
                self._terminations[i], self._truncations[i] = terminated, truncated
                if mode == AutoresetMode.SAME_STEP and (terminated or truncated):
                    infos = self._add_info(infos, {"final_obs": obs, "final_info": info}, i)
                    self._env_obs[i], info = env.reset()
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(
            self.single_observation_space, self._env_obs, self._observations
        )
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        observations = self._observations.copy() if self.copy else self._observations
        return (
            observations,
            np.copy(self._rewards),
            np.copy(self._terminations),
            np.copy(self._truncations),
            infos,
        )

    def close_extras(self, **kwargs: Any) -> None:
        """Close the members and free the batch (and its threads); no step after it."""
        super().close_extras(**kwargs)
        if self._physics is not None:
            self._physics.close()
            self._physics = None
