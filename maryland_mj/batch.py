"""Many closed-loop runs in lockstep: `simulate_batch` (one result per controller).

Each run is the `ClosedLoop` that `simulate` steps (its references, sensors, noise,
disturbances, clipping, logs and result), so a run of a batch is `simulate` of its
controller alone, bit for bit. What changes is who advances the physics: per control
period the MuJoCo plant of every run still going is stepped by one call of
`mujoco.batch.Batch.step`, which runs the MjData of all runs on a pool of threads and
keeps each run's whole integration state (warm start included) between calls. The
controllers are updated together where their class says it can (`Controller.batch`:
PID and FOPID, gains as arrays over the batch), one at a time otherwise.

Why `mujoco.batch` and not `mujoco.rollout`: a rollout call starts each run from a
state vector and a warm start given to it, but gives back only the state
(mjSTATE_FULLPHYSICS, no qacc_warmstart); the next call then starts the constraint
solver from another point than sequential stepping does, and the runs drift apart by
~1e-12 within a few hundred periods (measured). `Batch` keeps mjSTATE_INTEGRATION
(warm start included) per run and is bit-identical to sequential mj_step.

The Python motor runs in the batch's threads as the compiled callback of
`physics.actuator.batch_motor_callbacks` (keyed by each run's MjModel, stateless per
call). The interpreted motor cannot run there (MuJoCo's batch refuses Python
callbacks) and the decoupled plant has no MuJoCo physics to batch: both run as a loop
of `simulate`, one run after the other, with the same results.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from mujoco.batch import Batch, SimulationError
from numpy.typing import NDArray

from maryland_mj.controllers.base import BatchUpdate, Controller, Observation

from .physics.actuator import batch_motor_callbacks
from .physics.trajectories import get_trajectory
from .simulation import (
    ClosedLoop,
    MujocoPlant,
    RunSettings,
    SimulationDiverged,
    SimulationResult,
    check_controller,
    mujoco_messages,
    simulate,
)
from .simulation.plants import CHECK_EVERY
from .simulation.settings import option_names

__all__ = ["PER_RUN", "SHARED", "lockstep_key", "simulate_batch"]

SHARED = ("plant", "motor", "variant", "dt", "control_period", "integrator", "solver")
"""`RunSettings` fields every run of a batch shares (one model layout, one step count)."""

PER_RUN = ("trajectory", *(name for name in option_names() if name not in SHARED))
"""What a run of a batch may set for itself (`simulate_batch(runs=...)`): its trajectory
and every other `RunSettings` field."""

_BATCHED_MOTORS = ("python", "native")


def simulate_batch(
    controllers: Sequence[Controller],
    trajectory: Any = "paper",
    settings: RunSettings | None = None,
    *,
    runs: Sequence[Mapping[str, Any]] | None = None,
    threads: int | None = None,
    **overrides: Any,
) -> list[SimulationResult | Exception]:
    """Run many controllers in lockstep; each result is `simulate` of that controller.

    Parameters
    ----------
    controllers : sequence of controllers.Controller
        One run each, reset once and updated once per control period, as by
        `simulate`. Each must be its own object (a run keeps its controller's state).
    trajectory : str or Trajectory
        The trajectory of every run that does not set its own in `runs`.
    settings : RunSettings, optional
        The settings of every run (default: `RunSettings()`).
    runs : sequence of mappings, optional
        Per run (one per controller), that run's own settings, keys among `PER_RUN`
        ("trajectory" included); they override `settings` and `overrides`.
    threads : int, optional
        Threads that step the MuJoCo plants, the calling one included (default 1).
    **overrides
        `RunSettings` fields that replace those of `settings` for every run: the
        `SHARED` ones (plant, motor, variant, dt, control_period, integrator, solver) and the
        `PER_RUN` ones (duration in s, params, nominal_params, noise, disturbances,
        sensors).

    Returns
    -------
    list of SimulationResult or Exception
        In the order of `controllers`: the run's `SimulationResult`, or the exception
        `simulate` would have raised for it (TypeError, ValueError, SimulationDiverged
        with the same time, reason and MuJoCo messages). A run that fails stops alone;
        the others go on. Runs may last different times (trajectories, durations).

    Raises
    ------
    ValueError
        `runs` of another length than `controllers`, a key outside `PER_RUN`, a
        setting outside `SHARED` and `PER_RUN`, `threads` < 1, or one controller object
        given twice (two runs would share, and overwrite, its state).

    Notes
    -----
    MuJoCo's warnings are collected per period; when several runs warn for the first
    time in the same period on more than one thread, their messages are given to them
    in run order, which may not be the order in which the threads printed them.
    """
    seen: dict[int, int] = {}
    for k, controller in enumerate(controllers):
        if id(controller) in seen:
            raise ValueError(
                f"controllers {seen[id(controller)]} and {k} are one object: each run needs "
                "its own (copy.deepcopy it)"
            )
        seen[id(controller)] = k
    per_run = _per_run_settings(controllers, trajectory, runs, overrides)
    threads = 1 if threads is None else threads
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
    base = RunSettings() if settings is None else settings
    plant, motor = overrides.get("plant", base.plant), overrides.get("motor", base.motor)
    if plant != "mujoco" or motor not in _BATCHED_MOTORS:
        return [
            _simulate_alone(c, settings, kw) for c, kw in zip(controllers, per_run, strict=True)
        ]
    return _Lockstep(controllers, per_run, settings, motor, threads).run()


def lockstep_key(
    controller: type[Controller], trajectory: Any, settings: RunSettings
) -> tuple | None:
    """What runs must share to go through one `simulate_batch` as whole-batch NumPy
    operations (`_Vectorised`), or None for a run that would not.

    Such a run is on the MuJoCo plant with a batched motor, has ideal sensors, no
    noise and no disturbances, and a controller class that updates batches
    (`Controller.batch`); runs with equal keys also share the `SHARED` settings and
    their length. Any other grouping gives the same results, more slowly: a batch of
    other runs is stepped run by run (~2x the Python work of `simulate` per period,
    measured), so callers that group runs (`bench.runs.execute_many`) batch these only.

    Parameters
    ----------
    controller : type
        The run's controller class.
    trajectory : str or Trajectory
        The run's trajectory (its duration, where the settings set none).
    settings : RunSettings
        The run's settings.

    Returns
    -------
    tuple or None
        Hashable; equal for runs that can share a batch.
    """
    if (
        not settings.mujoco
        or settings.motor not in _BATCHED_MOTORS
        or not _ideal(settings)
        or getattr(controller.batch, "__func__", None) is Controller.batch.__func__
    ):
        return None
    duration = settings.for_duration(get_trajectory(trajectory).duration).duration
    return (*(getattr(settings, name) for name in SHARED), duration)


def _ideal(settings: RunSettings) -> bool:
    """No noise, sensor rig, PWM or disturbances: nothing of a run's own between its
    plant and its controller, so the batch logs and shows all runs at once."""
    return not (settings.noise or settings.checked_sensors or settings.checked_disturbances)


def _per_run_settings(controllers, trajectory, runs, overrides) -> list[dict[str, Any]]:
    """Each run's trajectory and overrides: the batch's, its own over them."""
    unknown = set(overrides) - set(PER_RUN) - set(SHARED)
    if unknown:
        raise ValueError(
            f"unknown setting(s) {sorted(unknown)}; shared: {', '.join(SHARED)}; "
            f"per run: {', '.join(PER_RUN)}"
        )
    if runs is None:
        runs = [{}] * len(controllers)
    if len(runs) != len(controllers):
        raise ValueError(f"{len(runs)} runs for {len(controllers)} controllers")
    out = []
    for own in runs:
        unknown = set(own) - set(PER_RUN)
        if unknown:
            raise ValueError(f"a run may set only {', '.join(PER_RUN)}, not {sorted(unknown)}")
        out.append({"trajectory": trajectory, **overrides, **own})
    return out


def _simulate_alone(
    controller, settings: RunSettings | None, own: dict[str, Any]
) -> SimulationResult | Exception:
    own = dict(own)
    try:
        return simulate(controller, own.pop("trajectory"), settings, **own)
    except Exception as exc:  # the run's own failure, given back in its place
        return exc


def _shared_models(plants: list[MujocoPlant]) -> list[mujoco.MjModel]:
    """The MjModel each run steps on: one per set of physical parameters.

    Runs of a batch share the model layout and physics options; those with equal
    `Params` were compiled to equal models, so they step on one of them (the same
    numbers, and one model in the cache instead of one per run: measured ~12 % less
    physics per step at 128 runs). A run with disturbances keeps its own, since a
    payload edits its model's masses mid-run.
    """
    by_params: dict[Any, mujoco.MjModel] = {}
    return [
        p.model if p.disturbances is not None else by_params.setdefault(p.params, p.model)
        for p in plants
    ]


class _BatchedPlant(MujocoPlant):
    """A run's MuJoCo plant whose state lives in a row of a `Batch`, stepped by it.

    Built as `MujocoPlant` (model, initial state, logs), then `attach`ed: its views
    of qpos, qvel, act, ctrl, the applied forces and the warning counters become the
    row's, and its loop-closure residual the row of `_Lockstep.residual`.
    """

    def attach(self, rows: dict[str, NDArray], row: int) -> None:
        self.row = row
        self._residuals = rows["residual"]
        self._qpos, self._qvel, self._act = rows["qpos"][row], rows["qvel"][row], rows["act"][row]
        self._ctrl = rows["ctrl"][row]
        self._qfrc, self._xfrc = rows["qfrc_applied"][row], rows["xfrc_applied"][row]
        self._times = rows["time"]
        self._warnings = rows["warning"][row, :, 1]  # (lastinfo, number) per warning

    def detach(self) -> None:
        """Drop the views into the batch's memory, so that the batch can go."""
        self._residuals = self._qpos = self._qvel = self._act = self._ctrl = None
        self._qfrc = self._xfrc = self._times = self._warnings = None

    _residuals: NDArray | None = None  # until attached: the plant's own MjData serves

    def closure_residual(self) -> NDArray:
        if self._residuals is None:  # not in a batch yet (an environment's first sample)
            return super().closure_residual()
        return self._residuals[self.row]

    def advance(self, k: int, volt: NDArray) -> None:
        self.drive(k, volt)  # the batch steps every run at once, then calls `stepped`

    def now(self) -> float:
        return float(self._times[self.row])


class _BatchedLoop(ClosedLoop):
    mujoco_plant = _BatchedPlant


class _Member:
    """One run of the batch: its place, controller, loop, messages and outcome."""

    __slots__ = ("controller", "index", "loop", "messages", "outcome", "who")

    def __init__(self, index: int, controller: Controller, loop: ClosedLoop) -> None:
        self.index, self.controller, self.loop = index, controller, loop
        self.who = f"controller {controller.name!r}"
        self.messages = loop.messages
        self.outcome: SimulationResult | Exception | None = None


class _Controllers:
    """The members' controllers: batches of a class that can (`Controller.batch`), and
    the others one at a time."""

    def __init__(self, members: list[_Member]) -> None:
        by_class: dict[type, list[_Member]] = {}
        for m in members:
            by_class.setdefault(type(m.controller), []).append(m)
        self.batches: list[tuple[BatchUpdate, list[_Member]]] = []
        batched: set[int] = set()
        for cls, group in by_class.items():
            for update in cls.batch([m.controller for m in group]):
                chosen = [group[i] for i in update.members]
                self.batches.append((update, chosen))
                batched.update(id(m) for m in chosen)
        self.alone = [m for m in members if id(m) not in batched]

    def update(self, going: set[int], obs: dict[int, Observation]) -> dict[int, Any]:
        """The voltage of every member going on, by member id, from its observation."""
        volts: dict[int, Any] = {}
        for number, (update, chosen) in enumerate(self.batches):
            if not all(id(m) in going for m in chosen):
                keep = np.array([id(m) in going for m in chosen])
                update.keep(keep)
                chosen = [m for m, k in zip(chosen, keep, strict=True) if k]
                self.batches[number] = (update, chosen)
            if not chosen:
                continue
            rows = update.update(_stack([obs[id(m)] for m in chosen]))
            for m, volt in zip(chosen, rows, strict=True):
                volts[id(m)] = volt
        for m in self.alone:
            if id(m) in going:
                try:
                    volts[id(m)] = m.controller.update(obs[id(m)])
                except Exception as exc:  # the run's controller failed: that run stops
                    volts[id(m)] = exc
        return volts

    def finish(self) -> None:
        for update, _ in self.batches:
            update.finish()


_ROWS = ("theta", "omega", "theta_des", "omega_des", "alpha_des", "torque_des", "voltage_ff")


def _stack(observations: list[Observation]) -> Observation:
    """One Observation of a batch: each field's rows, member by member, shape (n, 3)."""
    out = Observation(t=observations[0].t)  # lockstep: every run is at the same t_k
    for name in _ROWS:
        setattr(out, name, np.array([getattr(o, name) for o in observations]))
    return out


class _PhysicsBatch:
    """The MuJoCo plants of several runs as the rows of one `mujoco.batch.Batch`.

    Each plant's state moves into its row (its whole integration state, warm start
    included) and the plant is `attach`ed to the row's bound arrays; the loop-closure
    residuals of every row come from the bound sites (`measure_closures`). A row can
    take another plant later (`seat`: a new episode of an environment). `hook` is the
    motor callback for the rows' models (the python motor), entered around each call
    that steps them; `messages` collects MuJoCo's warnings while it is entered.
    """

    def __init__(self, plants: list[_BatchedPlant], threads: int, motor: str) -> None:
        self.plants = list(plants)
        self.models = _shared_models(self.plants)
        self.motor = motor
        self.batch = Batch(self.plants[0].model, len(self.plants), nthread=threads)
        self.batch.set_models(self.models)
        batch = self.batch
        integration = mujoco.mjtState.mjSTATE_INTEGRATION
        for row, p in enumerate(self.plants):
            mujoco.mj_getState(p.model, p.data, batch.state[row], integration)
        rows = {
            name: batch.bind(name)
            for name in ("qpos", "qvel", "act", "ctrl", "qfrc_applied", "xfrc_applied")
        }
        rows.update(time=batch.bind("time"), warning=batch.warning)
        self._closures(self.plants[0].model, batch.bind("site_xpos"))
        rows["residual"] = self.residual
        self.rows = rows
        for row, p in enumerate(self.plants):
            p.attach(rows, row)
        self.messages: list[str] = []
        self._hook = None
        # The sites at the initial states (simulate's plant ran mj_forward there).
        with mujoco_messages(self.messages):
            self.position_stage(np.arange(len(self.plants), dtype=np.int32))
        self.measure_closures()

    def hook(self) -> contextlib.AbstractContextManager:
        """The motor callback of the rows' models (built once per set of models)."""
        if self.motor != "python":
            return contextlib.nullcontext()
        if self._hook is None:
            distinct = {
                id(model): (model, p.params.motor)
                for model, p in zip(self.models, self.plants, strict=True)
            }
            self._hook = batch_motor_callbacks(*zip(*distinct.values(), strict=True))
        return self._hook

    def seat(self, row: int, plant: _BatchedPlant) -> None:
        """Put `plant` (at its initial state) into `row`, in place of the row's plant; its
        sites computed there, as `simulate`'s plant ran mj_forward at its start."""
        self.plants[row].detach()
        self.plants[row] = plant
        self.models[row] = plant.model
        self.batch.set_models(self.models)
        self._hook = None  # another model: another table for the motor callback
        integration = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_getState(plant.model, plant.data, self.batch.state[row], integration)
        plant.attach(self.rows, row)
        self.batch.warning[row] = 0  # not part of the state: the last episode's counters
        with mujoco_messages(self.messages):
            self.position_stage(np.array([row], dtype=np.int32))
        self.measure_closures()

    def close(self) -> None:
        """Drop the batch and every view into it.

        The Batch owns MuJoCo's thread pool. Freed here, in the process that made its
        threads: a process forked later (a figure, a pool worker) that inherited it
        would wait forever for those threads when its garbage collector freed it.
        """
        for p in self.plants:
            p.detach()
        self.sites = self.rows = self.batch = self._hook = None
        gc.collect()

    def position_stage(self, rows: NDArray | None) -> None:
        """The position stage of `rows` (None: every row) at their state, as simulate's
        mj_fwdPosition: the sites, without the trace of the checks that come with it.

        A Batch computes a stage as mj_step1 does, after mj_checkPos and mj_checkVel of
        the state. Those checks are the next mj_step's own first ones (simulate meets
        them there, after its divergence check of this period); run here they would
        count and print a warning a period early, or at all for a run that stops now.
        So their counters are put back and their messages dropped: the next step raises
        them again, where simulate does.
        """
        batch = self.batch
        at = slice(None) if rows is None else rows
        before = batch.warning[at].copy()
        seen = len(self.messages)
        batch.forward(rows, stage=int(mujoco.mjtStage.mjSTAGE_POS))
        if len(self.messages) > seen or not np.array_equal(batch.warning[at], before):
            batch.warning[at] = before
            del self.messages[seen:]

    def _closures(self, model: mujoco.MjModel, sites: NDArray) -> None:
        """Where the loop-closure residuals of every run come from: the sites."""
        connects = (model.eq_type == mujoco.mjtEq.mjEQ_CONNECT) & (
            model.eq_objtype == mujoco.mjtObj.mjOBJ_SITE
        )
        if not connects.all():
            raise ValueError("a batched run needs loop closures that are site <connect>s")
        self.sites, self.site1, self.site2 = sites, model.eq_obj1id.copy(), model.eq_obj2id.copy()
        self.residual = np.empty((sites.shape[0], 3 * model.neq))

    def measure_closures(self) -> None:
        """Every run's loop-closure residual (m), from its sites: a site <connect>'s
        residual is site1 − site2, the subtraction MuJoCo's constraint row does.

        The sites are those of each run's last position stage: one substep behind the
        state, as MuJoCo's efc_pos after mj_step; at the state reached where the plant
        re-measures (RK4: `position_stage`, as `simulate` does).
        """
        out = self.residual.reshape(self.sites.shape[0], -1, 3)
        np.subtract(self.sites[:, self.site1], self.sites[:, self.site2], out=out)

    def step(self, rows: NDArray | None, n_sub: int, remeasure: bool, who: Sequence) -> set[int]:
        """One control period of physics for `rows` (None: every row; `remeasure`: their
        residuals at the state reached, not one substep behind); the rows MuJoCo raised
        for, which stop there. The period's new MuJoCo messages go to `who` (one object
        with a `messages` list per row stepped, `attribute`). Call it with `hook()` and
        `mujoco_messages(messages)` entered.

        None spares MuJoCo's check of a row list (sorted, unique, in range) on each of
        the period's two calls, which cost as much as a run's Python work in a batch of
        ten (measured).
        """
        batch, failed = self.batch, set()
        at = slice(None) if rows is None else rows
        counts = batch.warning[at, :, 1].copy()
        seen = len(self.messages)
        try:
            batch.step(rows, nstep=n_sub)
            if remeasure:
                self.position_stage(rows)
        except SimulationError as exc:  # MuJoCo raised for some runs: those stop there
            failed = set(exc.ids.tolist())
            if remeasure:  # the others stepped: their residuals at the state reached
                stepped = np.arange(batch.nsim, dtype=np.int32) if rows is None else rows
                self.position_stage(stepped[~np.isin(stepped, exc.ids)])
        self.measure_closures()
        if len(self.messages) > seen:
            new = self.messages[seen:]
            self.attribute(who, counts, batch.warning[at, :, 1], new)
        return failed

    @staticmethod
    def attribute(who: list, before, after, messages: list[str]) -> None:
        """Give a period's new MuJoCo messages to the runs that warned first in it (`who`:
        objects with a `messages` list, one per row stepped, in row order).

        MuJoCo prints a warning the first time its counter leaves zero, so a run gets
        as many messages as it has counters that left zero in this period.
        """
        firsts = ((before == 0) & (after > 0)).sum(axis=1)
        warned = [m for m, n in zip(who, firsts, strict=True) if n]
        if len(warned) <= 1:
            (warned or who)[0].messages.extend(messages)
            return
        start = 0
        for m, n in zip(who, firsts, strict=True):
            if n:
                m.messages.extend(messages[start : start + int(n)])
                start += int(n)
        warned[-1].messages.extend(messages[start:])


class _Lockstep:
    """The runs of `simulate_batch` on the MuJoCo plant, one control period at a time."""

    def __init__(self, controllers, per_run, settings, motor: str, threads: int) -> None:
        self.outcomes: list[SimulationResult | Exception | None] = [None] * len(controllers)
        self.members: list[_Member] = []
        for index, (controller, own) in enumerate(zip(controllers, per_run, strict=True)):
            try:
                check_controller(controller)
                own = dict(own)
                loop = _BatchedLoop(own.pop("trajectory"), settings, **own)
                controller.reset(loop.control_period, loop.v_max)
            except Exception as exc:  # as simulate raises it, before anything is stepped
                self.outcomes[index] = exc
                continue
            self.members.append(_Member(index, controller, loop))
        self.threads, self.motor = threads, motor

    def run(self) -> list[SimulationResult | Exception]:
        if self.members:
            with self._batch() as batch:
                self._loop(batch)
        for m in self.members:
            self.outcomes[m.index] = m.outcome
        return self.outcomes

    @contextlib.contextmanager
    def _batch(self):
        """The Batch of the members' plants at their initial states, hooks installed."""
        physics = _PhysicsBatch([m.loop.plant for m in self.members], self.threads, self.motor)
        self.physics = physics
        try:
            with mujoco_messages(physics.messages), physics.hook():
                yield physics.batch
        finally:
            physics.close()

    def _loop(self, batch: Batch) -> None:
        controllers = _Controllers(self.members)
        going = list(self.members)
        n_sub = going[0].loop.n_sub
        # Where simulate's plant re-measures the residual at the state reached (RK4, as
        # resolved from the settings: the default physics included), so does the batch;
        # it is the plant's decision, shared by every run.
        remeasure = going[0].loop.plant.remeasure
        if _Vectorised.applies(self.members, controllers):
            _Vectorised(self, batch, controllers).run(n_sub, remeasure)
            controllers.finish()
            return
        while going:
            obs = {id(m): m.loop.observe() for m in going}
            volts = controllers.update({id(m) for m in going}, obs)
            stepping = []
            for m in going:
                volt = volts[id(m)]
                try:
                    if isinstance(volt, Exception):
                        raise volt
                    m.loop.apply(volt, m.who)
                except Exception as exc:
                    self._fail(m, exc)
                    continue
                if m.loop.finished:
                    m.outcome = m.loop.result(m.controller)
                else:
                    stepping.append(m)
            if stepping:
                self._step(stepping, n_sub, remeasure)
            going = [m for m in stepping if m.outcome is None]
        controllers.finish()

    def _step(self, stepping: list[_Member], n_sub: int, remeasure: bool) -> None:
        """One control period of physics for `stepping`, then their divergence checks
        (`remeasure`: the residuals at the state reached, not one substep behind)."""
        rows = np.array([m.loop.plant.row for m in stepping], dtype=np.int32)
        failed = self.physics.step(rows, n_sub, remeasure, stepping)
        self._fail_raised(stepping, failed)
        for m in stepping:
            if m.outcome is None:
                try:
                    m.loop.plant.stepped(m.loop.k - 1)
                except Exception as exc:
                    self._fail(m, exc)

    def _fail_raised(self, members: list[_Member], failed: set[int]) -> None:
        """The members whose rows MuJoCo raised for stop with its error, as their own
        mj_step would have raised it."""
        for m in members:
            if m.loop.plant.row in failed:
                self._fail(m, mujoco.FatalError(self.physics.batch.error(m.loop.plant.row)))

    def _fail(self, member: _Member, exc: Exception) -> None:
        """The member stops with `exc`, carrying its MuJoCo messages as simulate does."""
        if isinstance(exc, SimulationDiverged):
            exc = SimulationDiverged(exc.time, exc.reason, tuple(member.messages))
        # Without its traceback: its frames would keep the batch (and MuJoCo's thread
        # pool) alive for as long as the caller keeps the result.
        member.outcome = exc.with_traceback(None)


class _Vectorised:
    """The lockstep loop with its per-run Python work done for the whole batch at once.

    For batches whose every run has ideal sensors (no noise, encoder, speed difference,
    delay or PWM), no disturbances, as many samples as the others, and a controller
    updated in a batch (`Controller.batch`): the tuning's runs, say. What `ClosedLoop`
    does per run and period — log the state (`record`), show the controller its
    sample (`_ControllerView.observe`), check, clip and hold the voltage (`apply`) — is
    here one NumPy operation over the runs, on logs that are rows of batch-wide arrays;
    the values are the same, element by element, so each run is still `simulate`'s
    bit for bit. A voltage that is not finite or beyond ±V_max, and the last sample,
    go through the run's own `ClosedLoop.apply` (its checks and errors, word for word).
    """

    def __init__(self, lockstep: _Lockstep, batch: Batch, controllers: _Controllers) -> None:
        self.lockstep, self.batch, self.controllers = lockstep, batch, controllers
        self.members = lockstep.members
        loops = [m.loop for m in self.members]
        plants = [loop.plant for loop in loops]
        n, samples, model = len(loops), loops[0].t.size, plants[0].model
        # Each run's logs become its row of one array, so that one assignment logs all.
        self.qpos = np.empty((n, samples, model.nq))
        self.qvel = np.empty((n, samples, model.nv))
        self.current = np.empty((n, samples, 3))
        self.residual = np.empty((n, samples, plants[0].nres))
        self.voltage = np.empty((n, samples, 3))
        for i, (loop, plant) in enumerate(zip(loops, plants, strict=True)):
            plant.qpos_log, plant.qvel_log = self.qpos[i], self.qvel[i]
            plant.current, plant.residual = self.current[i], self.residual[i]
            loop.voltage = self.voltage[i]
        # What `_ControllerView` shows, stacked over the runs: (n, samples, 3) each.
        self.shown = {
            name: np.stack([np.asarray(getattr(loop.view, view)) for loop in loops])
            for name, view in _SHOWN.items()
        }
        self.t = loops[0].view.t  # lockstep: every run has the same instants
        # Slices where evenly spaced, as the plant's own (a view of the log, not a copy).
        self.theta_cols, self.omega_cols = plants[0]._theta, plants[0]._omega
        self.v_max = np.array([[loop.v_max] for loop in loops])
        self.state = {name: batch.bind(name) for name in ("qpos", "qvel", "act", "ctrl")}
        # The batch row of member i is i (`_Lockstep._batch`).
        self.position = {id(m): i for i, m in enumerate(self.members)}
        self.residuals = lockstep.physics.residual
        self._plan(self.members)

    def _plan(self, going: list[_Member]) -> None:
        """Each controller batch's members still going and where their rows are: a slice
        of every row while all members of the batch go on in row order (views, no
        copies), else their row numbers. Called when a run stops, not every period."""
        ids = {id(m) for m in going}
        plan = []
        for number, (update, chosen) in enumerate(self.controllers.batches):
            keep = [id(m) in ids for m in chosen]
            if not all(keep):
                update.keep(np.array(keep, dtype=bool))
                chosen = [m for m, kept in zip(chosen, keep, strict=True) if kept]
                self.controllers.batches[number] = (update, chosen)
            if not chosen:
                continue
            at = np.array([self.position[id(m)] for m in chosen])
            everyone = len(chosen) == len(self.members) and (at == np.arange(at.size)).all()
            plan.append((update, slice(None) if everyone else at, Observation()))
        self.plan = plan

    @staticmethod
    def applies(members: list[_Member], controllers: _Controllers) -> bool:
        samples = members[0].loop.t.size
        return not controllers.alone and all(
            m.loop.t.size == samples and _ideal(m.loop.settings) for m in members
        )

    def run(self, n_sub: int, remeasure: bool) -> None:
        """Period by period: log, update, check the voltages, step, check for divergence.

        While every run goes on, each of these is one NumPy operation on whole arrays
        (slices, no row lists) and one physics call on every row; a member's own loop
        object is touched only when it stops, fails or needs its own `apply`.
        """
        lockstep, physics = self.lockstep, self.lockstep.physics
        going, rows = list(self.members), None  # rows None: every member, in row order
        done: list[_Member] = []
        last = going[0].loop.last
        k = going[0].loop.k
        while going:
            at = slice(None) if rows is None else rows
            self._record(k, at)
            volts = self._update(k)
            if k == last:  # the run's own apply: its last check, and its result
                done = [m for m in going if self._apply_alone(m, k, volts[self.position[id(m)]])]
                break
            u = volts[at]
            fine = (np.abs(u) <= self.v_max[at]).all(axis=1)  # NaN is not fine
            stepping = going
            if fine.all():
                self.voltage[at, k] = u
                self.state["ctrl"][at] = u
            else:
                stepping = []
                for m, ok in zip(going, fine.tolist(), strict=True):
                    i = self.position[id(m)]
                    if ok:
                        self.voltage[i, k] = self.state["ctrl"][i] = volts[i]
                        stepping.append(m)
                    elif self._apply_alone(m, k, volts[i]):
                        stepping.append(m)
                if len(stepping) < len(going):
                    going, rows = self._regroup(stepping)
                    if not going:
                        break
            failed = physics.step(rows, n_sub, remeasure, going)
            lockstep._fail_raised(going, failed)
            stopped = bool(failed)  # whether a run stopped this period: regroup then only
            if k % CHECK_EVERY == 0:  # `MujocoPlant.stepped` of period k, run by run
                for m in going:
                    if m.outcome is None:
                        try:
                            m.loop.plant.check(k)
                        except Exception as exc:
                            lockstep._fail(m, exc)
                            stopped = True
            k += 1
            if stopped:
                going, rows = self._regroup([m for m in going if m.outcome is None])
        for m in done:  # results of their own, not views of the batch's arrays
            plant = m.loop.plant
            plant.qpos_log, plant.qvel_log = plant.qpos_log.copy(), plant.qvel_log.copy()
            plant.current, plant.residual = plant.current.copy(), plant.residual.copy()
            m.loop.voltage = m.loop.voltage.copy()
            m.outcome = m.loop.result(m.controller)

    def _regroup(self, going: list[_Member]) -> tuple[list[_Member], NDArray | None]:
        """The members going on and their rows (None while that is every member)."""
        self._plan(going)
        if len(going) == len(self.members):
            return going, None
        return going, np.array([self.position[id(m)] for m in going], dtype=np.int32)

    def _record(self, k: int, at: slice | NDArray) -> None:
        """`MujocoPlant.record` of sample k for every run going on (rows `at`)."""
        state = self.state
        self.qpos[at, k] = state["qpos"][at]
        self.qvel[at, k] = state["qvel"][at]
        self.current[at, k] = state["act"][at]
        self.residual[at, k] = self.residuals[at]

    def _update(self, k: int) -> NDArray:
        """Every batch's voltages of sample k, as rows of one (n, 3) array by member row
        (rows of members that have stopped hold nothing of meaning)."""
        plan = self.plan
        if len(plan) == 1 and isinstance(plan[0][1], slice):  # one batch of every member
            return self._batch_update(k, *plan[0])
        volts = np.zeros((len(self.members), 3))
        for update, at, obs in plan:
            volts[at] = self._batch_update(k, update, at, obs)
        return volts

    def _batch_update(self, k: int, update: BatchUpdate, at, obs: Observation) -> NDArray:
        """One controller batch's voltages of sample k, its observation filled first."""
        obs.t = self.t[k]
        obs.theta = self.qpos[at, k][:, self.theta_cols]
        obs.omega = self.qvel[at, k][:, self.omega_cols]
        shown = self.shown
        obs.theta_des = shown["theta_des"][at, k]
        obs.omega_des = shown["omega_des"][at, k]
        obs.alpha_des = shown["alpha_des"][at, k]
        obs.torque_des = shown["torque_des"][at, k]
        obs.voltage_ff = shown["voltage_ff"][at, k]
        return update.update(obs)

    def _apply_alone(self, member: _Member, k: int, volt: NDArray) -> bool:
        """The run's own `ClosedLoop.apply` of sample k (its observation filled first, as
        `clip_voltage` reads it); False when the run failed there."""
        loop, i = member.loop, self.position[id(member)]
        loop.k = k  # the shared sample: a member's own counter is set only when used
        loop.theta = self.qpos[i, k][loop.plant._theta]
        loop.view.observe(loop.obs, k, loop.theta, self.qvel[i, k][loop.plant._omega])
        try:
            loop.apply(volt, member.who)
        except Exception as exc:
            self.lockstep._fail(member, exc)
            return False
        return True


_SHOWN = {
    "theta_des": "theta",
    "omega_des": "omega",
    "alpha_des": "alpha",
    "torque_des": "torque",
    "voltage_ff": "voltage",
}
"""Observation fields of the references, by `_ControllerView` attribute."""
