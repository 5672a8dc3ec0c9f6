"""Sets of runs: describe, validate, execute (in batches, in parallel processes).

A `RunConfig` names everything a run needs, as plain values (so it can cross a
process boundary and be written to JSON); `execute` turns it into a `RunRecord` with
status "ok" (metrics and the result) or "failed" (the reason; no numbers).

`execute_many` is the one way many runs are executed (`run_all`, sweeps, scores, the
tuning's costs and evaluations): it plans their batches (`batch_plan`), runs each batch
on the chosen `executors.Workers` so that only a run whose process dies fails, and
applies the caller's `RecordReducer` to every record where it was made (a score adds
its metrics, a sweep makes JSON, a tuning keeps a cost).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, Protocol, TypeVar

import numpy as np

from maryland_mj.controllers.base import Controller

from ..physics.trajectories import get_trajectory
from ..signals import STOP
from ..simulation import (
    PER_RUN,
    RunSettings,
    SimulationDiverged,
    SimulationResult,
    reachable_run_times,
    simulate,
    simulate_batch,
)
from ..simulation import lockstep_key as batch_key
from ..simulation.settings import read_tables, split_settings
from .executors import IN_PROCESS, Processes, WorkerDied, Workers, chunks, default_jobs
from .metrics import DEVIATION_REFERENCES, compute_metrics
from .outputs import json_safe
from .progress import Progress
from .registry import ControllerSpec, spec_label

__all__ = [
    "BATCH_MAX",
    "FAILURE_CAUSES",
    "RecordReducer",
    "RunConfig",
    "RunRecord",
    "batch_plan",
    "execute",
    "execute_grouped",
    "execute_many",
    "lockstep_key",
    "paper_runs",
    "run_all",
]


@dataclass(frozen=True)
class RunConfig:
    """One run: controller spec, trajectory name and the run's `RunSettings`.

    Plain values and frozen settings, so that it crosses a process boundary and is
    written to JSON flat (`to_dict`: the settings' fields beside the controller's);
    `of` builds one from `RunSettings` fields as keywords, `from_dict` from a file. The
    controller may be given parsed (a `registry.ControllerSpec`, shared by the runs of a
    suite); it is kept as its text, and `spec` is it parsed, once.
    """

    controller: str
    """The controller spec as written (a `ControllerSpec` given is kept as its text)."""
    trajectory: str = "paper"
    settings: RunSettings = field(default_factory=RunSettings)
    """The plant, its physics and the rig, validated (dt and integrator as resolved)."""
    name: str = ""
    deviation_from: str = "start"
    """What the disturbance metrics measure the deviation from, one of
    `metrics.DEVIATION_REFERENCES` ("undisturbed" also runs the config without them)."""

    def __post_init__(self) -> None:
        if isinstance(self.controller, ControllerSpec):
            self.__dict__["spec"] = self.controller  # what `spec` would parse again
            object.__setattr__(self, "controller", self.controller.text)
        if not isinstance(self.settings, RunSettings):
            raise TypeError(
                f"settings must be maryland_mj.RunSettings, got {type(self.settings).__name__}"
            )
        if not self.name:
            object.__setattr__(self, "name", default_run_name(self))

    @classmethod
    def of(
        cls,
        controller: str,
        trajectory: str = "paper",
        *,
        name: str = "",
        deviation_from: str = "start",
        settings: RunSettings | None = None,
        **overrides: Any,
    ) -> RunConfig:
        """A config from `RunSettings` fields as keywords (over `settings`, if given),
        in the files' form too: parameter tables are read (`settings.read_tables`).

        Raises
        ------
        TypeError, ValueError
            What `RunSettings` refuses (an unknown field is a TypeError), the run named
            when it has a name.
        """
        try:
            run = RunSettings.of(settings, **read_tables(overrides))
        except ValueError as exc:  # a set of runs names the one that is wrong
            raise ValueError(f"run {name!r}: {exc}" if name else str(exc)) from None
        return cls(controller, trajectory, run, name, deviation_from)

    @cached_property
    def spec(self) -> ControllerSpec:
        """The controller spec parsed (`ControllerSpec.parse`, once per config; it
        travels with the config to a worker). ValueError for a spec that does not parse."""
        return ControllerSpec.parse(self.controller)

    def validate(self) -> None:
        """Raise ValueError now for anything that would make the run fail to start.

        The settings were checked when made; here the controller spec, the trajectory,
        the settings against its duration and its reachability for these parameters:
        bad input is found before the first simulation, not reported as a failed run.
        The controller is built once per `spec` (`ControllerSpec.check`): runs given one
        parsed spec are checked by one build.
        """
        for field_name in ("controller", "trajectory", "name"):
            value = getattr(self, field_name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"run {field_name} must be a non-empty string, got {value!r}")
        if self.deviation_from not in DEVIATION_REFERENCES:
            raise ValueError(
                f"run deviation_from must be one of {list(DEVIATION_REFERENCES)}, "
                f"got {self.deviation_from!r}"
            )
        self.spec.check()
        trajectory = get_trajectory(self.trajectory)
        reachable_run_times(trajectory, self.settings.for_duration(trajectory.duration))

    def to_dict(self) -> dict[str, Any]:
        """The config as a flat JSON-ready dict; `from_dict` rebuilds it."""
        return {
            "controller": self.controller,
            "trajectory": self.trajectory,
            **self.settings.to_dict(),
            "name": self.name,
            "deviation_from": self.deviation_from,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """A config from `to_dict`'s form (as run, baseline and score files hold it).

        Raises
        ------
        ValueError
            Not a table, no controller, or settings `RunSettings.from_dict` refuses.
        """
        if not isinstance(data, dict) or "controller" not in data:
            raise ValueError(f"a run config must be a table with a controller, got {data!r}")
        own, settings = split_settings(data, (f.name for f in fields(cls)))
        return cls(settings=settings, **own)


def default_run_name(config: RunConfig) -> str:
    """`{trajectory}_{controller label}_{plant}`, e.g. paper_pid_mujoco."""
    return f"{config.trajectory}_{spec_label(config.controller)}_{config.settings.plant}"


FAILURE_CAUSES = ("diverged", "not finite", "refused", "raised", "lost")
"""Why a run failed (`RunRecord.cause`): it diverged (`SimulationDiverged`, its undisturbed
twin's included), a metric is not finite, it raised a ValueError (the project's bad-input
error: a spec that does not build, a controller refusing its gains or its input), it
raised anything else (a bug), or its worker process died."""


@dataclass
class RunRecord:
    """The outcome of one run: status "ok" with metrics and result, or "failed" with a reason."""

    config: RunConfig
    status: str
    reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)
    result: SimulationResult | None = None
    wall_time_s: float = 0.0
    metrics_time_s: float = 0.0
    messages: tuple[str, ...] = ()
    """MuJoCo's warnings during the run."""
    cause: str = ""
    """One of `FAILURE_CAUSES` for a failed run ("" for one that is ok): what a tuning
    tells a cost (a diverged run costs inf) from a failure (a bug stops it) by."""

    def to_json(self) -> dict[str, Any]:
        out = {
            "name": self.config.name,
            "controller": self.config.controller,
            "trajectory": self.config.trajectory,
            "plant": self.config.settings.plant,
            "status": self.status,
            "reason": self.reason,
            "metrics": self.metrics if self.status == "ok" else {},
            "wall_time_s": round(self.wall_time_s, 4),
            "config": self.config.to_dict(),
        }
        if self.result is not None:
            out["controller_config"] = json_safe(self.result.controller_config)
        return out


def _simulate(
    config: RunConfig, disturbed: bool = True, controller: Controller | None = None
) -> SimulationResult:
    """`simulate` of the config (a fresh controller: built from the spec, or a copy of
    `controller`); without its disturbances if told."""
    settings = config.settings if disturbed else config.settings.replace(disturbances=())
    fresh = config.spec.build() if controller is None else copy.deepcopy(controller)
    return simulate(fresh, config.trajectory, settings)


def execute(config: RunConfig, controller: Controller | None = None) -> RunRecord:
    """Run one config; divergence or an exception inside the run gives status "failed".

    `controller`, if given, is run (a copy of it per run) instead of the config's spec,
    which then only names it: how a controller object with no spec (a notebook's, a
    policy's) is scored (`score.score_controller`).
    """
    start = time.perf_counter()
    twin = _has_twin(config)
    undisturbed = None
    try:
        result = _simulate(config, controller=controller)
        if twin:  # the same run, same seeds, without the disturbances
            try:
                undisturbed = _simulate(config, disturbed=False, controller=controller)
            except SimulationDiverged as exc:
                raise _twin_diverged(exc) from None
    except STOP:  # Ctrl-C or SIGTERM stops the command, it is no failed run
        raise
    except BaseException as exc:  # a user's controller may raise anything, SystemExit too
        return _failed(config, exc, time.perf_counter() - start)
    return _finished(config, result, undisturbed, time.perf_counter() - start)


def _failed(config: RunConfig, exc: BaseException, wall: float) -> RunRecord:
    """The record of a run that raised `exc` (a divergence with its MuJoCo messages)."""
    if isinstance(exc, SimulationDiverged):
        return RunRecord(
            config, "failed", str(exc), wall_time_s=wall, messages=exc.messages, cause="diverged"
        )
    if isinstance(exc, WorkerDied):
        cause = "lost"
    else:
        cause = "refused" if isinstance(exc, ValueError) else "raised"
    return RunRecord(
        config, "failed", f"{type(exc).__name__}: {exc}", wall_time_s=wall, cause=cause
    )


def _finished(
    config: RunConfig,
    result: SimulationResult,
    undisturbed: SimulationResult | None,
    sim_time: float,
) -> RunRecord:
    """The record of a run that completed: its metrics, or "failed" if one is not finite."""
    t0 = time.perf_counter()
    metrics = compute_metrics(result, undisturbed)
    bad = _non_finite(metrics)
    if bad:  # a failed run is reported as failed, never as numbers
        reason = f"metric {bad} is not finite (the run went unstable without diverging)"
        return RunRecord(config, "failed", reason, wall_time_s=sim_time, cause="not finite")
    return RunRecord(
        config,
        "ok",
        metrics=metrics,
        result=result,
        wall_time_s=sim_time,
        metrics_time_s=time.perf_counter() - t0,
        messages=result.messages,
    )


def lockstep_key(config: RunConfig) -> tuple | None:
    """`simulation.lockstep_key` of the config's run: runs with equal keys share a batch in
    `execute_many`; None for a run that runs alone (or whose spec does not parse: it
    fails alone, in `execute`)."""
    try:
        _ = config.spec  # parsed once, kept for the run
    except Exception:
        return None
    return batch_key(config.settings)


T = TypeVar("T")


class RecordReducer(Protocol[T]):
    """What a caller keeps of each run's record, e.g. a score's metrics added and the
    sampled result dropped (`score.scored`), a sweep's JSON (`sweep.case_result`), a
    tuning's cost. Called in the process that ran the run, so that what crosses back
    is what it returns; a module-level function or a frozen dataclass (it crosses the
    process boundary). A run whose worker process died is given to it in the calling
    process, as a record with cause "lost"."""

    def __call__(self, record: RunRecord) -> T: ...


def execute_many(
    configs: Sequence[RunConfig],
    reduce: RecordReducer[T] | None = None,
    *,
    workers: Workers = IN_PROCESS,
    done: Callable[[int, T], None] | None = None,
    started: Callable[[], None] | None = None,
) -> list[T]:
    """`reduce(execute(config))` of every config, in batches, on `workers`.

    Configs of one `lockstep_key` run as one `simulate_batch` (`batch_plan`: with one
    worker, at most `BATCH_MAX` a batch; with several, one run per task). Each record
    equals `execute`'s: status, reason, MuJoCo messages and metrics bit for bit (a batch's
    result is `simulate`'s); a batched run's wall time is its share of the batch's. A run
    that raises fails alone; should a batch raise past its runs (a user's controller
    raising SystemExit) its runs are executed one at a time. A batch whose worker process
    dies (on `executors.Processes` or `executors.Cluster`) is run again alone, and should
    it die again each of its runs alone, so that only the guilty run fails (cause "lost").

    Parameters
    ----------
    configs : sequence of RunConfig
        Not validated here (`run_all` validates).
    reduce : RecordReducer, optional
        Applied to each record where it was made (default: the record itself).
    workers : executors.Workers
        Where the batches run (default: this process, one after the other).
    done : callable, optional
        ``done(i, value)`` as each run's value arrives (not in order).
    started : callable, optional
        Called once every batch is under way (`Workers.run`).

    Returns
    -------
    list
        ``reduce``'s value per config, in the order of `configs`.
    """
    plan = batch_plan(configs, workers.workers)
    return _execute_plan(list(configs), plan, reduce, workers, done, started)


def _execute_plan(configs, plan, reduce, workers, done=None, started=None) -> list:
    """`execute_many` of `configs` in the batches of `plan` (lists of positions)."""
    values: list = [None] * len(configs)

    def finish(i: int, value) -> None:
        values[i] = value
        if done is not None:
            done(i, value)

    if configs:
        _run_plan(_Batch(reduce), configs, plan, workers, finish, started)
    return values


def _run_plan(task, configs, plan, workers, finish, started=None) -> None:
    """`task` of every batch of `plan` on `workers`, `finish(i, value)` per run; the runs of
    a batch lost (twice: `Workers.run` tries it again) go again each alone."""
    split: list[int] = []

    def batch_done(b: int, values) -> None:
        members = plan[b]
        if isinstance(values, WorkerDied) and len(members) > 1:
            split.extend(members)  # each run alone tells the guilty one
        elif isinstance(values, WorkerDied):
            finish(members[0], task.lost(configs[members[0]], values))
        else:
            for i, value in zip(members, values, strict=True):
                finish(i, value)

    workers.run(task, [[configs[i] for i in members] for members in plan], batch_done, started)
    if split:
        _run_plan(task, configs, [[i] for i in sorted(split)], workers, finish)


def execute_grouped(
    groups: Sequence[Sequence[RunConfig]],
    reduce: RecordReducer[T] | None = None,
    *,
    workers: Workers = IN_PROCESS,
) -> list[list[T]]:
    """`execute_many` of several groups of configs at once, its values per group: the
    runs of each of a tuning's points, of each (suite, controller) pair of a split's score.

    With one worker the groups are planned together (runs of different groups share
    batches); with several, each group as one worker would plan it, so that a group of
    a few runs (a score-objective point: its split's tasks) is a task, or one per
    `lockstep_key`, not a task per run: 6 such points on 2 processes took 3.7 s a point
    per task (the tuning's plan before this seam, which it keeps) against 4.4 s one run per task, in
    one sitting, the costs bit for bit the same.
    """
    flat = [c for group in groups for c in group]
    if workers.workers == 1:
        plan = batch_plan(flat, 1)
    else:
        plan, start = [], 0
        for group in groups:
            plan += [[start + i for i in batch] for batch in batch_plan(group, 1)]
            start += len(group)
    values = iter(_execute_plan(flat, plan, reduce, workers))
    return [[next(values) for _ in group] for group in groups]


@dataclass(frozen=True)
class _Batch:
    """What a worker runs for one batch of `execute_many` (picklable when `reduce` is)."""

    reduce: RecordReducer | None = None

    def __call__(self, configs: list[RunConfig]) -> list:
        records = _execute_lockstep(configs) if len(configs) > 1 else [execute(configs[0])]
        return records if self.reduce is None else [self.reduce(r) for r in records]

    def lost(self, config: RunConfig, exc: WorkerDied):
        """The value of a run whose worker process died (made in the calling process)."""
        record = _failed(config, exc, 0.0)
        return record if self.reduce is None else self.reduce(record)


def _execute_lockstep(configs: list[RunConfig]) -> list[RunRecord]:
    """Configs of one `lockstep_key` as one `simulate_batch` (one thread), the
    undisturbed twin runs that `execute` adds (`deviation_from`) in it too; a run whose
    controller does not build fails alone, as in `execute`."""
    start = time.perf_counter()
    records: list[RunRecord | None] = [None] * len(configs)
    controllers, members = [], []
    for i, config in enumerate(configs):  # each run's own controller, built once
        try:
            controllers.append(config.spec.build())
            members.append(i)
        except STOP:
            raise
        except BaseException as exc:
            records[i] = _failed(config, exc, time.perf_counter() - start)
    together = [configs[i] for i in members]
    shared = together[0].settings if together else None
    runs = [
        {"trajectory": c.trajectory}
        | {name: getattr(c.settings, name) for name in PER_RUN[1:] if _differs(c, shared, name)}
        for c in together
    ]
    twins = [k for k, c in enumerate(together) if _has_twin(c)]
    runs += [runs[k] | {"disturbances": ()} for k in twins]
    try:
        controllers += [together[k].spec.build() for k in twins]
        results = simulate_batch(controllers, settings=shared, runs=runs) if together else []
    except STOP:
        raise
    except BaseException:  # not one run's failure: each on its own finds the guilty one
        return [execute(c) for c in configs]
    undisturbed: list[SimulationResult | BaseException | None] = [None] * len(together)
    for k, twin in zip(twins, results[len(together) :], strict=True):
        undisturbed[k] = twin
    share = (time.perf_counter() - start) / len(configs)
    for i, result, twin in zip(members, results[: len(together)], undisturbed, strict=True):
        records[i] = _batched_record(configs[i], result, twin, share)
    return records


def _has_twin(config: RunConfig) -> bool:
    """Whether `execute` runs the config again without its disturbances (its metrics
    are deviations from that run)."""
    return config.deviation_from == "undisturbed" and bool(config.settings.disturbances)


def _twin_diverged(exc: SimulationDiverged) -> SimulationDiverged:
    """A divergence of a run's undisturbed twin, as the run's own failure says it."""
    return SimulationDiverged(exc.time, f"the undisturbed twin run: {exc.reason}", exc.messages)


def _batched_record(config: RunConfig, result, undisturbed, share: float) -> RunRecord:
    """`execute`'s record of a run and its undisturbed twin (None: it has none) from a
    batch: the run's failure first, then the twin's."""
    if isinstance(result, BaseException):
        return _failed(config, result, share)
    if isinstance(undisturbed, SimulationDiverged):
        return _failed(config, _twin_diverged(undisturbed), share)
    if isinstance(undisturbed, BaseException):
        return _failed(config, undisturbed, share)
    return _finished(config, result, undisturbed, share)


def _differs(config: RunConfig, shared: RunSettings, name: str) -> bool:
    return getattr(config.settings, name) != getattr(shared, name)


def _non_finite(metrics: dict[str, Any]) -> str | None:
    """The first metric holding NaN or inf, or None (None values, "not reached", pass)."""

    def numbers(value: Any):
        if isinstance(value, list | tuple):
            for v in value:
                yield from numbers(v)
        elif value is not None:
            yield value

    for name, value in metrics.items():
        values = np.fromiter(numbers(value), dtype=float)
        if not np.isfinite(values).all():
            return name
    return None


def run_all(
    configs: Sequence[RunConfig],
    *,
    jobs: int | None = None,
    progress: bool = True,
    while_waiting: Callable[[], None] | None = None,
    reduce: RecordReducer[RunRecord] | None = None,
) -> list[RunRecord]:
    """Execute the runs (validated first), `jobs` at a time in processes; results in order.

    Every run gets a worker process, `jobs` = 1 and a single run included, so that a run
    whose process dies (a controller calling `os._exit`, a crash in compiled code) fails
    alone, named, with the others' results kept (`execute_many` on `executors.Processes`).
    With one job, runs that can share a batch (equal `lockstep_key`) go to the worker in
    batches (`batch_plan`); with several jobs every run is a task.

    Parameters
    ----------
    configs : sequence of RunConfig
        Names must be unique.
    jobs : int, optional
        Worker processes (default: all cores, at most one per run); 1 runs them one
        after the other, still each out of this process.
    progress : bool
        Show a progress line on stderr.
    while_waiting : callable, optional
        Called in this process once the workers are busy (to overlap other work, e.g.
        importing the plotting library, with the simulations).
    reduce : RecordReducer, optional
        Applied to each record in the worker process that made it (it crosses the
        process boundary by name: a module-level function), returning a `RunRecord`,
        e.g. one with metrics of its own added and the sampled result dropped
        (`score.scored`). Default: the record as `execute` makes it.

    Returns
    -------
    list of RunRecord
        In the order of `configs`.

    Raises
    ------
    ValueError
        A config that fails validation, or duplicate names (before any run starts).
    """
    for config in configs:
        config.validate()
    names = [c.name for c in configs]
    if len(set(names)) != len(names):
        raise ValueError(f"run names must be unique, got {names}")
    bar = Progress(len(configs), enabled=progress)

    def done(i: int, record: RunRecord) -> None:
        bar.step(record.config.name, record.status, record.wall_time_s)

    workers = Processes(default_jobs(jobs, len(configs)))
    return execute_many(configs, reduce, workers=workers, done=done, started=while_waiting)


def batch_plan(configs: Sequence[RunConfig], workers: int) -> list[list[int]]:
    """The tasks `execute_many` gives its workers, as lists of config positions, in the
    order of their first configs (a sequential sweep computes its cases in order).

    With one worker, the configs of each `lockstep_key` make batches of at most
    `BATCH_MAX` (consecutive runs), the others one per task. With several, every config
    is a task of its own: a pool balances runs of unequal cost one by one, and batches
    per worker measured slower than that on this project's 2-core machine, for the
    tuning and for a suite's score (docs/batching.md).
    """
    if workers > 1:
        return [[i] for i in range(len(configs))]
    groups: dict[tuple, list[int]] = {}
    tasks: list[list[int]] = []
    for i, config in enumerate(configs):
        key = lockstep_key(config)
        if key is None:
            tasks.append([i])
        else:
            groups.setdefault(key, []).append(i)
    for members in groups.values():
        tasks += chunks(members, -(-len(members) // BATCH_MAX))
    return sorted(tasks, key=min)


BATCH_MAX = 32
"""The most runs of one batch: a batch keeps every run's logs until it ends (about 4 MB
per 8 s run), and beyond 32 runs a batch gains little more (docs/batching.md)."""


PAPER_CONTROLLERS = ("pid", "fopid")
"""The paper's two controllers, by their registry names."""

PAPER_PLANTS = ("mujoco", "decoupled")
"""The coupled plant and the paper's decoupled model."""


def paper_runs(settings: RunSettings | None = None) -> list[RunConfig]:
    """The paper's study: its PID and PI^λD^μ on its trajectory, coupled and decoupled plant.

    `settings` (e.g. the real Table I as `params`) replace the defaults in both plants;
    the MuJoCo integrator is the coupled plant's only (the decoupled one is exact).
    """
    settings = RunSettings() if settings is None else settings
    by_plant = {
        "mujoco": settings.replace(plant="mujoco"),
        "decoupled": settings.replace(plant="decoupled", integrator=None),
    }
    return [RunConfig(c, "paper", by_plant[p]) for p in PAPER_PLANTS for c in PAPER_CONTROLLERS]
