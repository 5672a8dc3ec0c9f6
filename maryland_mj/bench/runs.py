"""Sets of runs: describe, validate, execute (in parallel processes).

A `RunConfig` names everything a run needs, as plain values (so it can cross a
process boundary and be written to JSON); `execute` turns it into a `RunRecord` with
status "ok" (metrics and the result) or "failed" (the reason; no numbers).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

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
from .executors import WorkerDied, chunks, default_jobs, run_isolated_batches
from .metrics import DEVIATION_REFERENCES, compute_metrics
from .outputs import json_safe
from .progress import Progress
from .registry import build_controller, spec_label

__all__ = [
    "RunConfig",
    "RunRecord",
    "execute",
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
    `of` builds one from `RunSettings` fields as keywords, `from_dict` from a file.
    """

    controller: str
    trajectory: str = "paper"
    settings: RunSettings = field(default_factory=RunSettings)
    """The plant, its physics and the rig, validated (dt and integrator as resolved)."""
    name: str = ""
    deviation_from: str = "start"
    """What the disturbance metrics measure the deviation from, one of
    `metrics.DEVIATION_REFERENCES` ("undisturbed" also runs the config without them)."""

    def __post_init__(self) -> None:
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

    def validate(self) -> None:
        """Raise ValueError now for anything that would make the run fail to start.

        The settings were checked when made; here the controller spec, the trajectory,
        the settings against its duration and its reachability for these parameters:
        bad input is found before the first simulation, not reported as a failed run.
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
        build_controller(self.controller)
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
    fresh = build_controller(config.controller) if controller is None else copy.deepcopy(controller)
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
        return RunRecord(config, "failed", str(exc), wall_time_s=wall, messages=exc.messages)
    return RunRecord(config, "failed", f"{type(exc).__name__}: {exc}", wall_time_s=wall)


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
        return RunRecord(config, "failed", reason, wall_time_s=sim_time)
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
    `execute_many`; None for a run that runs alone (or whose spec does not build: it
    fails alone, in `execute`)."""
    try:
        build_controller(config.controller)
    except Exception:
        return None
    return batch_key(config.settings)


def execute_many(configs: Sequence[RunConfig]) -> list[RunRecord]:
    """`execute` of every config, those with equal `lockstep_key`s in one `simulate_batch`.

    Each record equals `execute`'s: status, reason, MuJoCo messages and metrics bit for
    bit (a batch's result is `simulate`'s); a batched run's wall time is its share of
    the batch's. A run that raises fails alone. Should a batch raise past its runs (a
    user's controller raising SystemExit), its configs are executed one at a time
    instead, so that only the guilty run fails.
    """
    records: list[RunRecord | None] = [None] * len(configs)
    groups: dict[tuple, list[int]] = {}
    for i, config in enumerate(configs):
        key = lockstep_key(config)
        if key is None:
            records[i] = execute(config)
        else:
            groups.setdefault(key, []).append(i)
    for members in groups.values():
        together = [configs[i] for i in members]
        done = _execute_lockstep(together) if len(members) > 1 else [execute(together[0])]
        for i, record in zip(members, done, strict=True):
            records[i] = record
    return records


execute.many = execute_many  # what `run_all` sends a worker for a batch of configs


def _execute_lockstep(configs: list[RunConfig]) -> list[RunRecord]:
    """Configs of one `lockstep_key` as one `simulate_batch` (one thread), the
    undisturbed twin runs that `execute` adds (`deviation_from`) in it too."""
    start = time.perf_counter()
    shared = configs[0].settings
    runs = [
        {"trajectory": c.trajectory}
        | {name: getattr(c.settings, name) for name in PER_RUN[1:] if _differs(c, shared, name)}
        for c in configs
    ]
    twins = [i for i, c in enumerate(configs) if _has_twin(c)]
    runs += [runs[i] | {"disturbances": ()} for i in twins]
    try:
        controllers = [build_controller(c.controller) for c in configs]
        controllers += [build_controller(configs[i].controller) for i in twins]
        results = simulate_batch(controllers, settings=shared, runs=runs)
    except STOP:
        raise
    except BaseException:  # not one run's failure: each on its own finds the guilty one
        return [execute(c) for c in configs]
    undisturbed: list[SimulationResult | BaseException | None] = [None] * len(configs)
    for i, twin in zip(twins, results[len(configs) :], strict=True):
        undisturbed[i] = twin
    share = (time.perf_counter() - start) / len(configs)
    return [
        _batched_record(c, r, u, share)
        for c, r, u in zip(configs, results[: len(configs)], undisturbed, strict=True)
    ]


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
    worker: Callable[[RunConfig], RunRecord] | None = None,
) -> list[RunRecord]:
    """Execute the runs (validated first), `jobs` at a time in processes; results in order.

    Every run gets a worker process, `jobs` = 1 and a single run included, so that a run
    whose process dies (a controller calling `os._exit`, a crash in compiled code) fails
    alone, named, with the others' results kept (`executors.run_isolated`). With one
    job, runs that can share a batch (equal `lockstep_key`) go to the worker in batches
    (`batch_plan`) when the worker has a ``many`` (`execute` has: `execute_many`); a
    batch whose process dies is run again alone, and if it dies again each of its runs
    alone, so that only the guilty run fails. With several jobs every run is a task.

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
    worker : callable, optional
        What runs one config in a worker process (default `execute`): a module-level
        function (it crosses the process boundary by name) returning a `RunRecord`, e.g.
        one that adds metrics of its own and drops the sampled result. Its ``many``
        attribute, if any, runs a list of configs at once (records equal the worker's
        one by one), and is what batches are given to.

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
    jobs = default_jobs(jobs, len(configs))
    bar = Progress(len(configs), enabled=progress)
    run = worker or execute
    batches = (
        batch_plan(configs, jobs) if hasattr(run, "many") else [[i] for i in range(len(configs))]
    )
    records: list[RunRecord | None] = [None] * len(configs)

    def done(i: int, result) -> None:
        if isinstance(result, WorkerDied):  # only this run: the others are rerun alone
            result = RunRecord(configs[i], "failed", f"{type(result).__name__}: {result}")
        records[i] = result
        bar.step(result.config.name, result.status, result.wall_time_s)

    run_isolated_batches(run, list(configs), batches, jobs, done, started=while_waiting)
    return records


def batch_plan(configs: Sequence[RunConfig], workers: int) -> list[list[int]]:
    """The tasks `run_all` gives its workers, as lists of config positions, in the order
    of their first configs (a sequential sweep computes its cases in order).

    With one worker, the configs of each `lockstep_key` make batches of at most
    `BATCH_MAX` (consecutive runs), the others one per task. With several, every config
    is a task of its own: a pool balances runs of unequal cost one by one, and batches
    per worker measured slower than that on this project's 2-core machine, for the
    tuning (`executors.batched_map`) and for a suite's score (docs/batching.md).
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
