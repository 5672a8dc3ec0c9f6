"""The closed loop, over one run or many in lockstep: `simulate` and `simulate_batch`.

Every run is a row. Per control period the loop logs each row's state, shows each
controller its sample (the references, and the rig's noise, encoder, speed by
difference and delay acting on the plant's θ, θ̇: `_RowSensors`), updates the
controllers, checks, clips and levels (PWM) the voltages, sets the disturbances
(`_RowDisturbances`) and has the physics advance every row still going, each as one
NumPy operation over the rows. A run's set-up, references, rare paths (a voltage that
is not three finite values, its last sample: `ClosedLoop.hold`, word for word) and
result are its `ClosedLoop`'s; `simulate` is the loop of one run, so a run of a batch
is `simulate` of its controller alone, bit for bit (tests/test_batch.py, against the
run stepped period by period by an `Episode`, as the environment steps it). Runs may last
different times: one that has had its last sample, or failed, stops; the others go on.

The controllers are updated in batches only: together where their class says it can
(`Controller.batch`: PID and FOPID, gains as arrays over the batch), through
`EachUpdate` (each one's own `update`, row by row) otherwise; a run alone is updated by
its controller's own `update` (`_Alone`).

The physics is one seam with three backends, which the loop asks only for bound row
arrays of the state and inputs, the closure residuals, `step`, `failure`, `hook`,
`messages` and `close` (another backend, a GPU one, plugs in there):

- `PhysicsBatch`: the MuJoCo plants of many runs as the rows of one
  `mujoco.batch.Batch`, whose `step` runs the MjData of all rows on a pool of threads
  and keeps each row's whole integration state (warm start included) between calls;
- `StepPhysics`: one run's own MjData stepped by `mujoco.mj_step` (a run alone, where a
  one-row Batch costs more, and the interpreted motor, whose Python callback MuJoCo's
  batch refuses);
- `DecoupledPhysics`: the decoupled plants of many runs as rows of one state array,
  each row stepped exactly by its own plant.

Why `mujoco.batch` and not `mujoco.rollout`: a rollout call starts each run from a
state vector and a warm start given to it, but gives back only the state
(mjSTATE_FULLPHYSICS, no qacc_warmstart); the next call then starts the constraint
solver from another point than sequential stepping does, and the runs drift apart by
~1e-12 within a few hundred periods (measured). `Batch` keeps mjSTATE_INTEGRATION
(warm start included) per run and is bit-identical to sequential mj_step. The Python
motor runs in the batch's threads as the compiled callback of
`physics.motor_callbacks.batch_motor_callbacks` (keyed by each run's MjModel, stateless
per call).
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

from maryland_mj.controllers.base import (
    BatchUpdate,
    Controller,
    EachUpdate,
    Observation,
    is_voltage,
)

from ..physics.motor_callbacks import batch_motor_callbacks
from ..physics.sensors import pwm_levels, quantise_angle
from ..physics.trajectories import Trajectory
from .loop import ClosedLoop, check_controller
from .plants import CHECK_EVERY, DecoupledPlant, MujocoPlant, closure_sites, mujoco_messages
from .result import SimulationDiverged, SimulationResult
from .settings import RunSettings, option_names

__all__ = [
    "BATCHED_MOTORS",
    "PER_RUN",
    "SHARED",
    "BatchRow",
    "DecoupledPhysics",
    "Episode",
    "PhysicsBatch",
    "StepPhysics",
    "lockstep_key",
    "simulate",
    "simulate_batch",
]

SHARED = ("plant", "motor", "variant", "dt", "control_period", "integrator", "solver")
"""`RunSettings` fields every run of a batch shares (one model layout, one step count)."""

PER_RUN = ("trajectory", *(name for name in option_names() if name not in SHARED))
"""What a run of a batch may set for itself (`simulate_batch(runs=...)`): its trajectory
and every other `RunSettings` field."""

BATCHED_MOTORS = ("python", "native")
"""The motors whose MuJoCo plant a batch steps (their callback runs in its threads)."""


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
    physics = _physics(plant, motor, len(controllers))
    if physics is StepPhysics:  # one MjData per run: each run is a loop of its own
        return [
            _Lockstep([c], [kw], settings, threads, physics).run()[0]
            for c, kw in zip(controllers, per_run, strict=True)
        ]
    return _Lockstep(controllers, per_run, settings, threads, physics).run()


def _physics(plant: str, motor: str, runs: int) -> type:
    """The physics seam that steps `runs` runs of a plant and motor together: the
    decoupled plant's rows; one `mujoco.batch.Batch` of many runs; else each run's own
    MjData by mj_step — a run alone (a one-row Batch costs about twice as much) or a
    motor whose callback a Batch refuses (the interpreted Python motor)."""
    if plant != "mujoco":
        return DecoupledPhysics
    return PhysicsBatch if runs > 1 and motor in BATCHED_MOTORS else StepPhysics


def simulate(
    controller: Controller,
    trajectory: str | Trajectory = "paper",
    settings: RunSettings | None = None,
    **overrides: Any,
) -> SimulationResult:
    """Run a controller on a trajectory in a plant: the loop of one run.

    Parameters
    ----------
    controller : controllers.Controller
        Reset once, then updated exactly once per control period.
    trajectory : str or Trajectory
        A name from `trajectories.TRAJECTORIES` or a `Trajectory` object.
    settings : RunSettings, optional
        The plant, its physics and the rig (default: `RunSettings()`: the MuJoCo plant
        with the python motor, RK4 at 1 ms, a 1 ms control period, ideal sensors).
    **overrides
        `RunSettings` fields (plant, motor, variant, duration in s, dt in s, integrator,
        control_period in s, params, nominal_params, noise, disturbances, sensors) that
        replace those of `settings`: ``simulate(pid, "helix", duration=2.0)``.

    Returns
    -------
    SimulationResult

    Raises
    ------
    TypeError
        `controller` is not a `maryland_mj.controllers.Controller`.
    ValueError
        Bad settings or an unreachable trajectory (before simulating); a controller
        that returns a voltage of the wrong shape or a non-finite one from a finite state.
    SimulationDiverged
        The run went unstable (NaN state, MuJoCo's bad-state warnings, or a loop-closure
        violation beyond `CLOSURE_LIMIT_M`).
    """
    check_controller(controller)
    settings = RunSettings.of(settings, **overrides)
    physics = _physics(settings.plant, settings.motor, 1)
    run = _Lockstep([controller], [{"trajectory": trajectory}], settings, 1, physics).run()
    (outcome,) = run
    if isinstance(outcome, BaseException):
        raise outcome
    return outcome


def lockstep_key(settings: RunSettings) -> tuple | None:
    """What runs must share to go through one `simulate_batch` in lockstep, or None for
    a run that would not (it runs alone, as `simulate`).

    Such a run is on the MuJoCo plant with a batched motor; runs with equal keys share
    the `SHARED` settings. Anything else of a run is its own row of the batch: its
    trajectory and length, parameters and nominal model, noise, sensors, PWM levels,
    disturbances and controller class (`Controller.batch`, or its own `update`).

    Parameters
    ----------
    settings : RunSettings
        The run's settings.

    Returns
    -------
    tuple or None
        Hashable; equal for runs that can share a batch.
    """
    if not settings.mujoco or settings.motor not in BATCHED_MOTORS:
        return None
    return tuple(getattr(settings, name) for name in SHARED)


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


def _shared_models(plants: list[MujocoPlant]) -> list[mujoco.MjModel]:
    """The MjModel each run steps on: one per set of physical parameters.

    Runs of a batch share the model layout and physics options; those with equal
    `Params` were compiled to equal models, so they step on one of them (the same
    numbers, and one model in the cache instead of one per run: measured ~12 % less
    physics per step at 128 runs). A run with a payload step keeps its own, since the
    payload edits its model's masses mid-run.
    """
    by_params: dict[Any, mujoco.MjModel] = {}
    return [
        p.model
        if p.disturbances is not None and p.disturbances.payload
        else by_params.setdefault(p.params, p.model)
        for p in plants
    ]


class _Member:
    """One run of the batch: its place, controller, loop, messages and outcome."""

    __slots__ = ("controller", "index", "loop", "messages", "outcome", "who")

    def __init__(self, index: int, controller: Controller, loop: ClosedLoop) -> None:
        self.index, self.controller, self.loop = index, controller, loop
        self.who = f"controller {controller.name!r}"
        self.messages = loop.messages
        self.outcome: SimulationResult | Exception | None = None


class _Controllers:
    """The members' controllers as batch updates only: those of a class that can
    (`Controller.batch`), and `EachUpdate` (each one's own `update`) for the rest."""

    def __init__(self, members: list[_Member]) -> None:
        if len(members) == 1:  # a run alone: its controller's own update, as it is
            self.batches = [(_Alone(members[0].controller), members)]
            return
        by_class: dict[type, list[_Member]] = {}
        for m in members:
            by_class.setdefault(type(m.controller), []).append(m)
        self.batches: list[tuple[BatchUpdate, list[_Member]]] = []
        for cls, group in by_class.items():
            controllers = [m.controller for m in group]
            updates = cls.batch(controllers)
            covered = {i for update in updates for i in update.members}
            rest = [i for i in range(len(group)) if i not in covered]
            if rest:
                updates = [*updates, EachUpdate(controllers, rest)]
            for update in updates:
                self.batches.append((update, [group[i] for i in update.members]))

    def finish(self) -> None:
        for update, _ in self.batches:
            update.finish()


class _Alone(BatchUpdate):
    """The controller of a run alone: its own `update`, shown its run's row as (3,)
    arrays (the loop fills its observation so), its voltage given back as the row
    (1, 3). What `EachUpdate` does for one row, without the per-period copying that
    makes the update of many rows uniform: this is `simulate`'s update of every period.
    A controller that raises, or returns anything but three float64 values, is
    `rejected` (its run's own `hold` then checks it, as `simulate`'s does).
    """

    def __init__(self, controller: Controller) -> None:
        super().__init__([0])
        self.controller = controller

    def update(self, obs: Observation) -> NDArray[np.float64]:
        try:
            volt = self.controller.update(obs)
        except Exception as exc:  # the run ends with it, in its own `hold`
            volt = exc
        row, self.rejected = _voltage_row(volt)
        return row

    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Nothing to drop: the one run stops with its loop."""

    def finish(self) -> None:
        """Nothing to hand back: the controller's own `update` kept its state."""


def _voltage_row(volt) -> tuple[NDArray[np.float64], dict[int, Any]]:
    """A run alone's voltage (V) as its row (1, 3), and what of it is rejected: nothing
    for three float64 values; else `volt` itself (an exception a controller raised, a
    list, another shape), its row NaN, for the run's own `hold` to convert or refuse."""
    if is_voltage(volt):
        return volt[None], _NO_REJECTS
    return _MISSING, {0: volt}


def _rows(mask: list[bool] | NDArray[np.bool_]) -> slice | NDArray[np.intp] | None:
    """The rows where `mask` holds: None for none, every row as a slice (views of the
    arrays it indexes, no copies), else their numbers."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    return slice(None) if mask.all() else np.flatnonzero(mask)


def _padded(rows: list, samples: int) -> NDArray[np.float64]:
    """Per-run series of up to `samples` rows of 3, as one (runs, samples, 3) array (zeros
    past a run's end: what a stopped run's row holds, never read as its own)."""
    out = np.zeros((len(rows), samples, 3))
    for i, series in enumerate(rows):
        if len(series):
            out[i, : len(series)] = np.asarray(series)
    return out


class _RowSensors:
    """The runs' rigs as operations on rows: what `_ControllerView` does to a run's θ, θ̇
    (noise, encoder, speed by difference, delay) and `ClosedLoop.hold` to its voltage
    (PWM levels), for every run at once, element by element the same arithmetic.

    Each condition acts on the rows of the runs that have it (a slice while that is
    every run); a run without any is shown its plant's θ, θ̇ untouched.
    """

    def __init__(self, loops: list[ClosedLoop], samples: int) -> None:
        views = [loop.view for loop in loops]
        self.control_period = loops[0].control_period  # shared (`SHARED`)
        noisy = [v.noises is not None for v in views]
        self.noisy = _rows(noisy)
        if self.noisy is not None:
            noises = [v.noises for v in views if v.noises is not None]
            self.noise_theta = _padded([theta for theta, _ in noises], samples)
            self.noise_omega = _padded([omega for _, omega in noises], samples)
        self.coded = _rows([bool(v.counts) for v in views])
        self.counts = np.array([[v.counts] for v in views if v.counts])  # per coded run
        self.difference = _rows([v.difference for v in views])
        delayed = np.flatnonzero([v.delay > 0 for v in views])
        self.delayed = delayed if delayed.size else None
        self.delay = np.array([views[i].delay for i in delayed], dtype=np.intp)
        rig = any(v.rig for v in views)
        # What the sensors gave at every sample: the previous one for the difference, the
        # old ones for the delay.
        self.measured = (
            (np.zeros((len(views), samples, 3)), np.zeros((len(views), samples, 3)))
            if rig
            else None
        )
        self.changes = self.noisy is not None or rig
        self.pwm = _rows([loop.pwm_step is not None for loop in loops])
        self.pwm_step = np.array([[loop.pwm_step] for loop in loops if loop.pwm_step is not None])

    def measure(self, k: int, theta: NDArray, omega: NDArray) -> tuple[NDArray, NDArray]:
        """Every run's measured θ, θ̇ (n, 3) at sample k from its plant's (not changed)."""
        if not self.changes:
            return theta, omega
        theta, omega = theta.copy(), omega.copy()
        noisy = self.noisy
        if noisy is not None:
            theta[noisy] += self.noise_theta[:, k]
            omega[noisy] += self.noise_omega[:, k]
        if self.measured is None:
            return theta, omega
        coded, difference = self.coded, self.difference
        if coded is not None:
            theta[coded] = quantise_angle(theta[coded], self.counts)
        measured_theta, measured_omega = self.measured
        if difference is not None:
            # Backward difference of what the encoder gave; the rig starts at rest.
            previous = measured_theta[difference, k - 1] if k else theta[difference]
            omega[difference] = (theta[difference] - previous) / self.control_period
        measured_theta[:, k] = theta
        measured_omega[:, k] = omega
        delayed = self.delayed
        if delayed is not None:
            then = np.maximum(k - self.delay, 0)
            theta[delayed] = measured_theta[delayed, then]
            omega[delayed] = measured_omega[delayed, then]
        return theta, omega

    def levels(self, volts: NDArray) -> NDArray:
        """The voltages (n, 3) as the amplifiers apply them: PWM levels where set."""
        pwm = self.pwm
        if pwm is None:
            return volts
        out = volts.copy()
        out[pwm] = pwm_levels(volts[pwm], self.pwm_step)
        return out


class _RowDisturbances:
    """The runs' disturbances as operations on the batch's rows: per period, the motor
    load torques and platform forces of every disturbed run written into its bound
    `qfrc_applied`/`xfrc_applied` row while a force acts and in the period after (which
    writes its zeros), and a payload step into its own MjModel
    (`MujocoPlant.load_payload`) in the period it starts."""

    def __init__(self, plants: list[MujocoPlant], samples: int):
        disturbed = [i for i, p in enumerate(plants) if p.disturbances is not None]
        self.any = bool(disturbed)
        if not self.any:
            return
        self.plants = plants
        self.rows = np.array(disturbed, dtype=np.intp)
        schedules = [plants[i].disturbances for i in disturbed]
        self.torque = _padded([d.motor_torque for d in schedules], samples)
        self.force = _padded([d.platform_force for d in schedules], samples)
        active = (self.torque != 0).any(axis=2) | (self.force != 0).any(axis=2)
        writes = active.copy()
        writes[:, 1:] |= active[:, :-1]
        self.writes = writes.T.copy()  # (sample, disturbed run): a period's column at once
        self.payloads: dict[int, list[int]] = {}
        for i, d in zip(disturbed, schedules, strict=True):
            for k in d.payload:
                self.payloads.setdefault(k, []).append(i)
        first = plants[disturbed[0]]
        # One layout for all: the input dofs, the platform body.
        self.dofs, self.platform = first.input_columns[1], first.layout.platform_body

    def bind(self, bound: dict[str, NDArray]) -> None:
        """Write into the bound `qfrc_applied`/`xfrc_applied` rows of a physics."""
        if self.any:
            self.qfrc, self.xfrc = bound["qfrc_applied"], bound["xfrc_applied"]

    def apply(self, k: int) -> None:
        """Set the disturbances of period k in every disturbed run's row and model."""
        if not self.any:
            return
        for i in self.payloads.get(k, ()):
            self.plants[i].load_payload(k)
        writes = self.writes[k]
        if writes.any():
            rows = self.rows[writes]
            at = rows[:, None] if isinstance(self.dofs, np.ndarray) else rows
            self.qfrc[at, self.dofs] = self.torque[writes, k]
            self.xfrc[rows, self.platform, :3] = self.force[writes, k]


class PhysicsBatch:
    """The MuJoCo plants of several runs as the rows of one `mujoco.batch.Batch`.

    Each plant's state moves into its row (its whole integration state, warm start
    included) and the plant is `attach`ed to the row's bound arrays; the loop-closure
    residuals of every row come from the bound sites (`measure_closures`). A row can
    take another plant later (`seat`: a new episode of an environment). `hook` is the
    motor callback for the rows' models (the python motor), entered around each call
    that steps them; `messages` collects MuJoCo's warnings while it is entered.
    """

    def __init__(self, plants: list[MujocoPlant], threads: int, motor: str) -> None:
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

    def seat(self, row: int, plant: MujocoPlant) -> None:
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
        batch.forward(rows, stage=_POSITION)
        batch.warning[at] = before  # put back whether or not they moved: one call, no test
        del self.messages[seen:]

    def _closures(self, model: mujoco.MjModel, sites: NDArray) -> None:
        """Where the loop-closure residuals of every run come from: the sites."""
        self.sites = sites
        self.site1, self.site2 = closure_sites(model)
        self.residual = np.empty((sites.shape[0], 3 * model.neq))

    def measure_closures(self) -> None:
        """Every run's loop-closure residual (m), from its sites: a site <connect>'s
        residual is site1 − site2, the subtraction MuJoCo's constraint row does.

        The sites are those of each run's last position stage: one substep behind the
        state, as MuJoCo's efc_pos after mj_step; at the state reached where the plant
        re-measures (RK4: `position_stage`, as `simulate` does).
        """
        out = self.residual.reshape(self.sites.shape[0], -1, 3)
        sites = self.sites
        np.subtract(sites.take(self.site1, axis=1), sites.take(self.site2, axis=1), out=out)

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

    def failure(self, row: int) -> Exception:
        """What MuJoCo raised for `row` in the last `step` (one of the rows it returned):
        the error its own mj_step would have raised."""
        return mujoco.FatalError(self.batch.error(row))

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


class StepPhysics:
    """One run's MuJoCo plant as the single row of the loop's physics: its own MjData,
    stepped by `mujoco.mj_step` (the code path of `simulate`'s plant).

    The same seam as `PhysicsBatch` (`rows`, `residual`, `step`, `failure`, `hook`,
    `messages`, `close`), for a run that a `Batch` cannot step: the interpreted Python
    motor, whose callback MuJoCo's batch refuses. The row arrays are views of the MjData
    (one row), so that the loop's row operations write the plant's own inputs.
    """

    def __init__(self, plants: list[MujocoPlant], threads: int, motor: str) -> None:
        (plant,) = plants  # one run: threads and motor are the plant's own business
        self.plants, self.plant, data = [plant], plant, plant.data
        self.rows = {
            name: getattr(data, name)[None]
            for name in ("qpos", "qvel", "act", "ctrl", "qfrc_applied", "xfrc_applied")
        }
        # A copy: MuJoCo's efc arrays live on its arena and move between steps.
        self.residual = plant.closure_residual()[None].copy()
        self._measured = self.residual[0]  # the row the plant measures into, each period
        self.messages: list[str] = []
        self.raised: Exception | None = None

    def hook(self) -> contextlib.AbstractContextManager:
        """The plant's motor callback (the interpreted motor), installed for its MjData."""
        return self.plant.running()

    def step(self, rows: NDArray | None, n_sub: int, remeasure: bool, who: Sequence) -> set[int]:
        """One control period of physics for the row (`rows` is None or the one row); its
        residual at the state reached as the plant measures it (`remeasure` is the
        plant's own). Returns {0} when MuJoCo or the motor raised (`failure`), else {}."""
        plant, messages = self.plant, self.messages
        seen = len(messages)
        try:
            mujoco.mj_step(plant.model, plant.data, n_sub)
        except Exception as exc:  # the run's own mj_step raised: the run stops with it
            self.raised = exc
            return {0}
        finally:
            if len(messages) > seen:
                who[0].messages.extend(messages[seen:])
        plant.closure_residual(out=self._measured)
        return _NO_FAILURE

    def failure(self, row: int) -> Exception:
        """What the last `step` raised."""
        return self.raised

    def close(self) -> None:
        """Drop the views into the plant's MjData."""
        self.rows = self.residual = self._measured = self.raised = None


class DecoupledPhysics:
    """The decoupled plants of several runs as the rows of one state array (n, 3, 3):
    per row the joints' current, speed and angle, as `DecoupledPlant.x`.

    The same seam as `PhysicsBatch`; each plant is `attach`ed to its row, and a period
    of a row is its own plant's exact step (x Φ + V Γ + w, its own matrices and load),
    the arithmetic of `simulate`'s.
    """

    def __init__(self, plants: list[DecoupledPlant], threads: int, motor: str) -> None:
        n = len(plants)
        self.plants = list(plants)
        self.x, self.volt = np.empty((n, 3, 3)), np.empty((n, 3))
        for row, p in enumerate(self.plants):
            p.attach(self.x[row], self.volt[row])
        x = self.x
        # Views of the state: what the loop reads as qpos, qvel and act, and writes as ctrl.
        self.rows = {"qpos": x[:, :, 2], "qvel": x[:, :, 1], "act": x[:, :, 0], "ctrl": self.volt}
        self.residual = np.empty((n, 0))  # no loop closures
        self.messages: list[str] = []
        self.k = [0] * n  # each row's period

    def hook(self) -> contextlib.AbstractContextManager:
        """Nothing to install: no MuJoCo."""
        return contextlib.nullcontext()

    def step(self, rows: NDArray | None, n_sub: int, remeasure: bool, who: Sequence) -> set[int]:
        """One control period of `rows` (None: every row), each by its own plant; never
        a failure (a NaN state is found by the plant's `check`)."""
        for row in range(len(self.plants)) if rows is None else rows.tolist():
            self.plants[row].step(self.k[row])
            self.k[row] += 1
        return _NO_FAILURE

    def failure(self, row: int) -> Exception:
        raise AssertionError("the decoupled plant's step never fails")

    def close(self) -> None:
        """Nothing to free (the plants keep their rows' arrays as their own)."""


class BatchRow:
    """Row `row` of a physics of many rows, as a physics of one row: what the loop of one
    run reads and writes once its run lives in a vector environment's batch, which steps
    every row at once (so there is no `step` here)."""

    def __init__(self, physics, row: int) -> None:
        self.physics, self.row = physics, row
        self.rows = {name: rows[row : row + 1] for name, rows in physics.rows.items()}
        self.residual = physics.residual[row : row + 1]
        self.messages = physics.messages

    def hook(self) -> contextlib.AbstractContextManager:
        """Nothing to install: the batch's hooks are entered by whoever steps it."""
        return contextlib.nullcontext()

    def failure(self, row: int) -> Exception:
        """What the batch's last step raised for this row."""
        return self.physics.failure(self.row)

    def close(self) -> None:
        """Nothing to free: the batch is its owner's."""


class Episode:
    """A run stepped one control period at a time from outside: the loop of one run, given
    each period's voltage (an environment's action) instead of a controller's update.

    `observe` logs sample k and fills `obs` with what the run's sensors give; `hold`
    takes the period's voltage (checked, clipped, levelled, logged and set, as the loop
    does for a controller's); `step` advances the run's own physics through the period
    and runs the checks that follow. In a vector environment the run's row lives in the
    batch (`seat`), which steps every row; the episode is then told `stepped`. Each of
    these needs `running()` entered (MuJoCo's warning collector, the motor callback).
    The run ends at its last sample (`outcome` is then its `SimulationResult`) or when
    it diverges (`outcome` is the `SimulationDiverged`, with its MuJoCo messages);
    another error of the run is raised.

    Parameters
    ----------
    trajectory : str or Trajectory
        As for `simulate`.
    settings : RunSettings
        The run's settings.
    controller : Controller
        What the result names as the run's controller (never updated).
    who : str
        What gives the voltages, as the run's errors name it.
    """

    def __init__(
        self, trajectory, settings: RunSettings, controller: Controller, who: str = "action"
    ) -> None:
        physics = _physics(settings.plant, settings.motor, 1)
        self.lockstep = lockstep = _Lockstep(
            [controller], [{"trajectory": trajectory}], settings, 1, physics
        )
        if not lockstep.members:
            raise lockstep.outcomes[0]
        (self.member,) = lockstep.members
        self.member.who = who
        self.run: ClosedLoop = self.member.loop
        self.obs = self.run.obs
        lockstep.physics = physics([self.run.plant], 1, settings.motor)
        self.rows = _Vectorised(lockstep, lockstep.physics, _Controllers(lockstep.members))
        self._theta = self._omega = self._hooks = None

    @property
    def outcome(self) -> SimulationResult | Exception | None:
        """None while the run goes on; its result or its divergence once it ended."""
        return self.member.outcome

    @property
    def seated(self) -> bool:
        """Whether the run lives in a vector environment's batch (which steps it)."""
        return isinstance(self.lockstep.physics, BatchRow)

    def running(self) -> _Hooks:
        """MuJoCo's warning collector and the motor callback of the run's physics (cheap
        to enter again and again: an environment enters it once per step)."""
        if self._hooks is None:
            self._hooks = _Hooks(self.lockstep.physics)
        return self._hooks

    def observe(self) -> Observation:
        """Log sample k and return the observation at t_k (`obs`, refilled)."""
        rows, run = self.rows, self.run
        theta, omega = rows.observe()
        self._theta, self._omega = theta, omega
        k = rows.k
        run.k, run.theta = k, rows.qpos[k, 0, rows.theta_cols]  # for `ClosedLoop.errors`
        return rows._fill(self.obs, k, 0, theta, omega)

    def hold(self, volt) -> bool:
        """Hold `volt` (V) for period k, checked as a controller's voltage is; whether the
        period is to be stepped (not at the run's last sample, nor when the run failed
        here).

        Raises
        ------
        ValueError
            Not three values, or non-finite while the state is finite (`who` named).
        """
        going = self.rows.hold(*_voltage_row(volt), self._theta, self._omega)
        self._raise_other()
        return going

    def step(self) -> None:
        """Advance the run's own physics through the held period, then its checks."""
        rows = self.rows
        rows.stepped(self.lockstep.physics.step(rows.rows, rows.n_sub, rows.remeasure, rows.going))
        self._raise_other()

    def stepped(self, failed: bool = False) -> None:
        """The held period has been stepped by a batch (`failed`: MuJoCo raised for the
        run's row): its checks, then sample k + 1 (to `observe`)."""
        self.rows.stepped(_ROW_FAILED if failed else _NO_FAILURE)
        self._raise_other()

    def check(self) -> None:
        """The run's divergence check now, up to the sample observed last, as the loop
        runs it every CHECK_EVERY periods: a run that has gone bad ends here with the
        same `SimulationDiverged` (the first bad sample, found looking back), not up to
        CHECK_EVERY − 1 periods later."""
        self.rows.check()
        self._raise_other()

    def seat(self, physics, row: int) -> None:
        """Live in `row` of a vector environment's `physics` (the run's plant seated
        there at the run's first sample, already observed)."""
        self.lockstep.physics = BatchRow(physics, row)
        self.rows.bind(self.lockstep.physics)
        self._hooks = None

    def _raise_other(self) -> None:
        outcome = self.member.outcome
        if isinstance(outcome, Exception) and not isinstance(outcome, SimulationDiverged):
            raise outcome


class _Hooks:
    """A physics' warning collector and motor callback, entered as one block.

    Entered once per step by an environment, so it enters the two by hand rather than
    through an ExitStack (19 µs a step more, measured).
    """

    __slots__ = ("hook", "messages")

    def __init__(self, physics) -> None:
        self.messages, self.hook = mujoco_messages(physics.messages), physics.hook()

    def __enter__(self) -> None:
        self.messages.__enter__()
        try:
            self.hook.__enter__()
        except BaseException:
            self.messages.__exit__(None, None, None)
            raise

    def __exit__(self, kind, exc, traceback) -> bool:
        try:
            self.hook.__exit__(kind, exc, traceback)
        finally:
            self.messages.__exit__(kind, exc, traceback)
        return False


_MISSING = np.full((1, 3), np.nan)
"""The voltage row of a run whose voltage its own `hold` checks (never written to)."""

_NO_REJECTS: dict[int, Any] = {}
"""The rejects of a period in which a run alone's voltage is three float64 values (read
only)."""


_NO_FAILURE: frozenset[int] = frozenset()
"""What a period of physics in which no row failed returns."""

_ROW_FAILED: frozenset[int] = frozenset({0})
"""What a period of physics in which a run alone's row failed returns."""


class _Lockstep:
    """The runs of `simulate` and `simulate_batch`, one control period at a time, as the
    rows of one `physics` (a class of the row seam: `PhysicsBatch`, `StepPhysics`,
    `DecoupledPhysics`)."""

    def __init__(self, controllers, per_run, settings, threads: int, physics: type) -> None:
        self.outcomes: list[SimulationResult | Exception | None] = [None] * len(controllers)
        self.members: list[_Member] = []
        for index, (controller, own) in enumerate(zip(controllers, per_run, strict=True)):
            try:
                check_controller(controller)
                own = dict(own)
                loop = ClosedLoop(own.pop("trajectory"), settings, **own)
                controller.reset(loop.control_period, loop.v_max)
            except Exception as exc:  # as simulate raises it, before anything is stepped
                self.outcomes[index] = exc
                continue
            self.members.append(_Member(index, controller, loop))
        self.threads, self.physics_class = threads, physics
        # Member i is row i of the physics (`_batch`).
        self.row_of = {id(m): row for row, m in enumerate(self.members)}

    def run(self) -> list[SimulationResult | Exception]:
        if self.members:
            with self._batch() as physics:
                controllers = _Controllers(self.members)
                _Vectorised(self, physics, controllers).run()
                controllers.finish()
        for m in self.members:
            self.outcomes[m.index] = m.outcome
        return self.outcomes

    @contextlib.contextmanager
    def _batch(self):
        """The Batch of the members' plants at their initial states, hooks installed."""
        plants = [m.loop.plant for m in self.members]
        motor = self.members[0].loop.settings.motor  # shared (`SHARED`)
        physics = self.physics_class(plants, self.threads, motor)
        self.physics = physics
        try:
            with mujoco_messages(physics.messages), physics.hook():
                yield physics
        finally:
            physics.close()

    def _fail_raised(self, members: list[_Member], failed: set[int]) -> None:
        """The members whose rows MuJoCo raised for stop with its error, as their own
        mj_step would have raised it."""
        if not failed:
            return
        for m in members:
            if self.row_of[id(m)] in failed:
                self._fail(m, self.physics.failure(self.row_of[id(m)]))

    def _fail(self, member: _Member, exc: Exception) -> None:
        """The member stops with `exc`, carrying its MuJoCo messages as simulate does."""
        if isinstance(exc, SimulationDiverged):
            exc = exc.with_messages(member.messages)
        # Without its traceback: its frames would keep the batch (and MuJoCo's thread
        # pool) alive for as long as the caller keeps the result.
        member.outcome = exc.with_traceback(None)


class _Vectorised:
    """The loop over rows, its per-run Python work done for all rows at once.

    Per period (`observe`, the controllers' update, `hold`, the physics' step, `stepped`):
    log the state, show the controllers their sample (references, noise, encoder, speed
    by difference, delay: `_RowSensors`), check, clip, level (PWM) and hold the
    voltages, set the disturbances (`_RowDisturbances`), each one NumPy operation over
    the rows, on logs that are rows of batch-wide arrays; the values are the same,
    element by element, whatever the number of rows, so each run of a batch is
    `simulate`'s bit for bit. Controllers are updated in batches only
    (`Controller.batch`, and `EachUpdate` — each one's own `update`, row by row — where
    their class declares none; `_Alone` for a run alone). A voltage
    that is not three finite values within ±V_max, and a run's last sample, go through
    the run's own `ClosedLoop.hold` (its checks and errors, word for word). Runs may have
    different lengths: one that has had its last sample stops, the others go on.
    """

    def __init__(self, lockstep: _Lockstep, physics, controllers: _Controllers) -> None:
        self.lockstep, self.controllers = lockstep, controllers
        self.members = lockstep.members
        loops = [m.loop for m in self.members]
        plants = [loop.plant for loop in loops]
        longest = max(loops, key=lambda loop: loop.t.size)
        n, samples, first = len(loops), longest.t.size, plants[0]
        # Each run's logs become (the start of) its column of one sample-major array
        # (samples, runs, ...), so that one assignment of a contiguous block logs a sample
        # of all; zeros past a run's end, where a stopped run's row is read (and never
        # shown to anyone). A run alone's column is contiguous, as its own logs were.
        self.qpos = np.zeros((samples, n, first.qpos_log.shape[1]))
        self.qvel = np.zeros((samples, n, first.qvel_log.shape[1]))
        self.current = np.zeros((samples, n, 3))
        self.residual = np.zeros((samples, n, first.nres))
        self.voltage = np.zeros((samples, n, 3))
        for i, (loop, plant) in enumerate(zip(loops, plants, strict=True)):
            length = loop.t.size
            plant.qpos_log, plant.qvel_log = self.qpos[:length, i], self.qvel[:length, i]
            plant.current, plant.residual = self.current[:length, i], self.residual[:length, i]
            loop.voltage = self.voltage[:length, i]
        # What `_ControllerView` shows of the references, stacked over the runs.
        # Sample-major, (samples, n, 3): a sample's rows of every run are one integer
        # index away (a view), as `_ControllerView`'s lists are for one run. A run alone
        # is shown them from its view's own lists, one index each.
        self.alone = loops[0].view if n == 1 else None
        self.shown = {
            name: np.ascontiguousarray(
                _padded([loop.view.references[name] for loop in loops], samples).transpose(1, 0, 2)
            )
            for name in (() if n == 1 else _SHOWN)
        }
        self.t = longest.view.t  # lockstep: every run has the same instants, t_k = k·Tc
        self.last = np.array([loop.last for loop in loops])
        self.ends = set(self.last.tolist())
        # Slices where evenly spaced, as the plant's own (a view of the log, not a copy).
        self.theta_cols, self.omega_cols = plants[0].input_columns
        self.v_max = np.array([[loop.v_max] for loop in loops])
        # One limit shared by every run (the usual case): two reductions decide a period.
        shared = np.unique(self.v_max)
        self.v_shared = float(shared[0]) if shared.size == 1 else None
        self.sensors = _RowSensors(loops, samples)
        self.disturbances = _RowDisturbances(plants, samples)
        self.position = lockstep.row_of
        self.bind(physics)
        self._plan(self.members)
        # Where the loop is: the sample k, the members going on and their rows (None
        # while that is every member, in row order).
        self.k, self.going, self.rows = 0, list(self.members), None
        # Where the plant re-measures the residual at the state reached (RK4, as resolved
        # from the settings), so do the rows: the plant's decision, shared (`SHARED`).
        self.n_sub, self.remeasure = first.n_sub, first.remeasure

    def bind(self, physics) -> None:
        """Read and write the rows of `physics` (at the start, or when an environment's
        run moves into a vector environment's batch at its first sample)."""
        self.physics = physics
        self.state = {name: physics.rows[name] for name in ("qpos", "qvel", "act", "ctrl")}
        self.disturbances.bind(physics.rows)
        self.residuals = physics.residual
        # What is logged of every run per sample: its state rows into its logs' row k.
        self.logged = [
            (log, self.state[name])
            for log, name in ((self.qpos, "qpos"), (self.qvel, "qvel"), (self.current, "act"))
        ]
        self.logged.append((self.residual, self.residuals))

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
            if isinstance(update, _Alone):
                at = 0  # its row as (3,) arrays: what the controller's own update takes
            elif everyone:
                at = slice(None)
            plan.append((update, at, Observation()))
        self.plan = plan
        # One update of every row in order (not a list of rows): `run` calls it directly.
        alone = len(plan) == 1 and not isinstance(plan[0][1], np.ndarray)
        self.single = plan[0] if alone else None

    def run(self) -> None:
        """Every period to the end: observe, update, hold, step the physics, then its checks.

        While every run goes on, each of these is one NumPy operation on whole arrays
        (slices, no row lists) and one physics call on every row; a member's own loop
        object is touched only when it stops, fails or needs its own `hold`. What a run
        has none of (sensors that change θ, θ̇; PWM levels; disturbances) costs it no
        call per period: at one run the loop's own work is about the per-run loop's
        (docs/performance.md).
        """
        physics, n_sub, remeasure = self.physics, self.n_sub, self.remeasure
        observe, hold, stepped, fill = self.observe, self.hold, self.stepped, self._fill
        while self.going:
            theta, omega = observe()
            if self.single is not None:  # `update`, inline: one update of every row
                update, shown, obs = self.single
                volts = update.update(fill(obs, self.k, shown, theta, omega))
                raw = update.rejected
            else:
                volts, raw = self._update(self.k, theta, omega)
            if not hold(volts, raw, theta, omega):
                break
            stepped(physics.step(self.rows, n_sub, remeasure, self.going))

    def observe(self) -> tuple[NDArray, NDArray]:
        """Log sample k of every run going on and return what its sensors give, θ and θ̇
        (n, 3) by member row (a stopped run's rows hold nothing of meaning)."""
        k, rows = self.k, self.rows
        if rows is None:
            for log, row in self.logged:
                log[k] = row
        else:
            for log, row in self.logged:
                log[k, rows] = row[rows]
        theta, omega = self.qpos[k][:, self.theta_cols], self.qvel[k][:, self.omega_cols]
        if self.sensors.changes:
            return self.sensors.measure(k, theta, omega)
        return theta, omega

    def hold(self, volts: NDArray, raw: dict, theta: NDArray, omega: NDArray) -> bool:
        """Period k's voltages (n, 3) checked, clipped, levelled (PWM), logged and set as
        the rows' inputs with the period's disturbances; whether any run is to be
        stepped (a run at its last sample ends here, `raw` and voltages that are not
        three finite values within ±V_max go through the run's own `ClosedLoop.hold`)."""
        k, rows, v_shared = self.k, self.rows, self.v_shared
        mine = volts if rows is None else volts[rows]
        if v_shared is None:
            fine = (np.abs(mine) <= self.v_max[self._at()]).all()  # NaN is not fine
        elif mine.size <= _FEW:  # `clip_voltage`'s test, on Python floats
            values = mine.ravel().tolist()
            fine = max(values) <= v_shared and min(values) >= -v_shared
        else:  # NaN is not fine: it fails both comparisons
            fine = mine.max() <= v_shared and mine.min() >= -v_shared
        if fine and not raw and k not in self.ends:
            applied = volts if self.sensors.pwm is None else self.sensors.levels(volts)
            if rows is None:
                self.voltage[k] = applied
                self.state["ctrl"][:] = applied
            else:
                self.voltage[k, rows] = applied[rows]
                self.state["ctrl"][rows] = applied[rows]
        else:
            stepping = self._apply_rows(k, self.going, self._at(), volts, raw, theta, omega)
            if len(stepping) < len(self.going):
                self.going, self.rows = self._regroup(stepping)
                if not self.going:
                    return False
        if self.disturbances.any:
            self.disturbances.apply(k)
        return True

    def stepped(self, failed: set[int] | frozenset[int]) -> None:
        """Period k has been stepped (`failed`: the rows MuJoCo raised for): those runs
        stop with its error, every CHECK_EVERY periods each run's divergence check
        (`MujocoPlant.check`), then sample k + 1."""
        k = self.k
        if failed:
            self.lockstep._fail_raised(self.going, failed)
        if (k % CHECK_EVERY == 0 and self._check(k, self.going)) or failed:
            self._drop_ended()
        self.k = k + 1

    def check(self) -> None:
        """Every going run's divergence check now, up to the sample logged last (the
        loop itself checks every CHECK_EVERY periods); a run that failed it stops."""
        if self._check(self.k, self.going):
            self._drop_ended()

    def _drop_ended(self) -> None:
        """Go on with the members whose run has not ended (their rows regrouped)."""
        self.going, self.rows = self._regroup([m for m in self.going if m.outcome is None])

    def _at(self) -> slice | NDArray:
        """The rows going on, as an index: every row (a slice) or their numbers."""
        return slice(None) if self.rows is None else self.rows

    def _check(self, k: int, going: list[_Member]) -> bool:
        """Every going run's divergence check of period k; whether one failed."""
        failed = False
        for m in going:
            if m.outcome is None:
                try:
                    m.loop.plant.check(k)
                except Exception as exc:
                    self.lockstep._fail(m, exc)
                    failed = True
        return failed

    def _apply_rows(self, k, going, at, volts, raw, theta, omega) -> list[_Member]:
        """Period k's voltages where some are beyond ±V_max, not finite or a run's last:
        clipped (`clip_voltage`'s arithmetic) and held for the whole batch at once, and
        through the run's own `hold` where not finite, raised, not three floats or at
        its last sample (its checks, errors and end). Returns the members to step."""
        v_max = self.v_max
        applied = self.sensors.levels(np.minimum(np.maximum(volts, -v_max), v_max))
        self.voltage[k, at] = applied[at]
        self.state["ctrl"][at] = applied[at]
        alone = ~np.isfinite(volts).all(axis=1) | (self.last == k)
        alone[list(raw)] = True
        if not alone[at].any():
            return going
        stepping = []
        for m in going:
            i = self.position[id(m)]
            if not alone[i]:
                stepping.append(m)
            elif self._apply_alone(m, k, raw.get(i, volts[i]), theta[i], omega[i]):
                if self.last[i] == k:
                    self._finish(m)
                else:
                    stepping.append(m)
        return stepping

    def _finish(self, member: _Member) -> None:
        """The member's result, on logs of its own (not views of the batch's arrays,
        which a run alone has to itself)."""
        loop = member.loop
        if len(self.members) > 1:
            plant = loop.plant
            plant.qpos_log, plant.qvel_log = plant.qpos_log.copy(), plant.qvel_log.copy()
            plant.current, plant.residual = plant.current.copy(), plant.residual.copy()
            loop.voltage = loop.voltage.copy()
        member.outcome = loop.result(member.controller)

    def _regroup(self, going: list[_Member]) -> tuple[list[_Member], NDArray | None]:
        """The members going on and their rows (None while that is every member)."""
        self._plan(going)
        if len(going) == len(self.members):
            return going, None
        return going, np.array([self.position[id(m)] for m in going], dtype=np.int32)

    def _update(self, k: int, theta: NDArray, omega: NDArray) -> tuple[NDArray, dict]:
        """Every controller's voltages of sample k, as rows of one (n, 3) array by member
        row (rows of members that have stopped hold nothing of meaning), and by row what
        a controller gave that is not three floats, or raised (`BatchUpdate.rejected`):
        that goes through its run's own `hold`."""
        plan = self.plan
        volts = np.zeros((len(self.members), 3))
        raw: dict[int, Any] = {}
        for update, at, obs in plan:
            volts[at] = self._batch_update(k, update, at, obs, theta, omega)
            for row, value in update.rejected.items():
                raw[row if isinstance(at, slice) else int(at[row])] = value
        return volts, raw

    def _fill(self, obs: Observation, k: int, at, theta: NDArray, omega: NDArray) -> Observation:
        """`obs` filled with sample k of the rows `at` (one row: a run's own Observation)."""
        obs.t = self.t[k]
        obs.theta = theta[at]
        obs.omega = omega[at]
        if at.__class__ is int:  # a run alone: its references as its own view holds them
            view = self.alone
            obs.theta_des = view.theta[k]
            obs.omega_des = view.omega[k]
            obs.alpha_des = view.alpha[k]
            obs.torque_des = view.torque[k]
            obs.voltage_ff = view.voltage[k]
            return obs
        shown = self.shown
        obs.theta_des = shown["theta_des"][k][at]
        obs.omega_des = shown["omega_des"][k][at]
        obs.alpha_des = shown["alpha_des"][k][at]
        obs.torque_des = shown["torque_des"][k][at]
        obs.voltage_ff = shown["voltage_ff"][k][at]
        return obs

    def _batch_update(self, k: int, update: BatchUpdate, at, obs, theta, omega) -> NDArray:
        """One controller batch's voltages of sample k, its observation filled first."""
        return update.update(self._fill(obs, k, at, theta, omega))

    def _apply_alone(self, member: _Member, k: int, volt, theta: NDArray, omega: NDArray) -> bool:
        """The run's own `ClosedLoop.hold` of sample k (its observation's measured θ, θ̇
        and time set first, as `clip_voltage` reads them); False when the run failed
        there (or its controller raised: `volt` is the exception)."""
        if isinstance(volt, Exception):
            self.lockstep._fail(member, volt)
            return False
        loop, i = member.loop, self.position[id(member)]
        loop.k = k  # the shared sample: a member's own counter is set only when used
        loop.theta = self.qpos[k, i][self.theta_cols]
        loop.obs.t, loop.obs.theta, loop.obs.omega = self.t[k], theta, omega
        try:
            applied = loop.hold(volt, member.who)  # logged there
        except Exception as exc:
            self.lockstep._fail(member, exc)
            return False
        self.state["ctrl"][i] = applied  # the row physics steps it with the others
        return True


_FEW = 12
"""Voltages (four runs) up to which Python's max and min beat NumPy's two reductions. A
NaN fails NumPy's comparisons; among Python floats it can pass, as in `clip_voltage`,
whose outcome for the run is then the same (the voltage held as given)."""

_POSITION = int(mujoco.mjtStage.mjSTAGE_POS)
"""The position stage, as `Batch.forward` takes it."""

_SHOWN = ("theta_des", "omega_des", "alpha_des", "torque_des", "voltage_ff")
"""The Observation fields of the references (`_ControllerView.references`)."""
