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
from numpy.typing import NDArray

from .env import MarylandTrackingEnv
from .simulation import BATCHED_MOTORS, PhysicsBatch, RunSettings, mujoco_messages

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

    # ------------------------------------------------------------------ the batch

    def _seat_new_episodes(self) -> None:
        """Each member's new episode (a run its reset built and observed at its start, on
        its own MjData): its plant into the member's row; the batch opened once every
        member has one."""
        for i, env in enumerate(self.envs):
            loop = env.loop
            if loop is None or loop.plant is self._plants[i]:
                continue
            self._plants[i] = loop.plant
            if self._physics is not None:
                self._physics.seat(i, loop.plant)
                env.seat(self._physics, i)
        if self._physics is None and all(p is not None for p in self._plants):
            motor = self.envs[0].settings.motor
            self._physics = PhysicsBatch(self._plants, self.threads, motor)
            for i, env in enumerate(self.envs):
                env.seat(self._physics, i)

    def _step_physics(self, going: list[int]) -> None:
        """One control period of physics for the members `going` (their voltages held),
        then each one's checks and new sample, as its own `step` would run them."""
        physics = self._physics
        loops = [self.envs[i].loop for i in going]
        # None while every member steps: the batch then skips its check of a row list.
        rows = None if len(going) == self.num_envs else np.array(going, dtype=np.int32)
        plant = loops[0].plant
        with mujoco_messages(physics.messages), physics.hook():
            failed = physics.step(rows, plant.n_sub, plant.remeasure, loops)
        for i in going:  # a row MuJoCo raised for raises its error, as its own mj_step
            self.envs[i].stepped(failed=i in failed)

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
        actions = self._checked(actions)
        mode = self.autoreset_mode
        resetting = (
            self._autoreset_envs.copy()
            if mode == AutoresetMode.NEXT_STEP
            else np.zeros(self.num_envs, dtype=bool)
        )
        # Every member's action is checked before any member moves: a refused one leaves
        # the whole batch as it was.
        volts = {
            i: env.action_voltage(action)
            for i, (action, env) in enumerate(
                zip(iterate(self.action_space, actions), self.envs, strict=True)
            )
            if not resetting[i]
        }
        # Clipped and held; the batch steps them below.
        going = [i for i, volt in volts.items() if self.envs[i].hold(volt)]
        if going:
            self._step_physics(going)
        infos: dict[str, Any] = {}
        for i, env in enumerate(self.envs):
            if resetting[i]:
                self._env_obs[i], info = env.reset()
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
            else:
                obs, reward, terminated, truncated, info = env.outcome()
                self._env_obs[i], self._rewards[i] = obs, reward
                self._terminations[i], self._truncations[i] = terminated, truncated
                if mode == AutoresetMode.SAME_STEP and (terminated or truncated):
                    infos = self._add_info(infos, {"final_obs": obs, "final_info": info}, i)
                    self._env_obs[i], info = env.reset()
            infos = self._add_info(infos, info, i)
        self._seat_new_episodes()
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

    def _checked(self, actions) -> NDArray[np.float64]:
        """The actions as an array (num_envs, 3), once the batch is open.

        Raises
        ------
        ValueError
            Not numbers, or not of shape (num_envs, 3).
        RuntimeError
            The vector environment is closed, or not reset yet.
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
        if self._physics is None:
            raise RuntimeError("call reset() before step()")
        return actions

    def reset(self, *, seed=None, options=None):
        """Reset the members (see `gymnasium.vector.SyncVectorEnv.reset`), their new
        episodes seated in the batch."""
        out = super().reset(seed=seed, options=options)
        self._seat_new_episodes()
        return out

    def close_extras(self, **kwargs: Any) -> None:
        """Close the members and free the batch (and its threads); no step after it."""
        super().close_extras(**kwargs)
        if self._physics is not None:
            self._physics.close()
            self._physics = None
