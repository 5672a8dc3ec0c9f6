"""`tune`: every candidate searched under one protocol, evaluated, assessed."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ...bench.executors import open_workers
from ...bench.provenance import versions
from ..optimizers import SearchResult
from .assessment import assess
from .evaluation import comparisons, evaluate
from .files import load
from .protocol import COSTS, Protocol
from .search import (
    TuningFailed,
    check_budget,
    nested_start,
    order_nested,
    reusable_starts,
    search_candidate,
)
from .space import Candidate, candidate


def _entry(
    cand: Candidate, best: SearchResult, starts: list[dict], protocol: Protocol, wall: float
) -> dict[str, Any]:
    gains = cand.space.decode(best.x)
    evaluations = sum(s["evaluations"] for s in starts)
    reused = sum(s["evaluations"] for s in starts if "reused_from" in s)
    return {
        "spec": cand.label,
        "class": f"{cand.cls.__module__}.{cand.cls.__qualname__}",
        "controller": cand.spec(gains),
        "gains": gains,
        "fixed": cand.fixed,
        "train_cost": float(best.fun),
        "evaluations": evaluations,
        "tuning_cost": _tuning_cost(protocol, evaluations, len(starts), wall, reused),
        "starts": starts,
        "bounds": cand.space.to_json(),
        "at_bound": cand.space.at_bound(best.x),
    }


def _tuning_cost(
    protocol: Protocol, evaluations: int, starts: int, wall: float, reused: int = 0
) -> dict:
    """What a controller's search cost: evaluations, simulated seconds, wall time (s).

    Under the score objective each start's best point is also evaluated once on the
    validation split (counted in ``validation_evaluations``); the physics check and the
    final evaluation are not counted (they choose nothing). Evaluations of starts taken
    from an earlier tuning (``reused_evaluations``) count as made: they are the method's
    cost, though this run's wall time does not include them.
    """
    if protocol.on_splits:
        from .objective import suite_seconds

        simulated = evaluations * suite_seconds(protocol.split)
        simulated += starts * suite_seconds(protocol.validation)
        extra = {"validation_evaluations": starts}
    else:
        from ...physics.trajectories import get_trajectory

        simulated = evaluations * get_trajectory(protocol.trajectory).duration
        extra = {}
    if reused:
        extra["reused_evaluations"] = reused
    return {"evaluations": evaluations, **extra, "simulated_s": simulated, "wall_s": wall}


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished child processes (s)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def tune(
    specs: Sequence[str] = ("pid", "fopid"),
    protocol: Protocol | None = None,
    *,
    executor: str = "process",
    jobs: int | None = None,
    address: str | None = None,
    progress: Callable[[str], None] | None = None,
    reuse: str | Path | Sequence[str | Path] | None = None,
) -> dict[str, Any]:
    """Tune controllers under one protocol; then evaluate them on the held-out cases.

    Parameters
    ----------
    specs : sequence of str
        Controller specs (registry names, ``Class(...)``, ``module:Class``); each class
        must declare a `search_space`.
    protocol : Protocol, optional
        Cost, budget, starts, optimiser, training trajectory, error signal, held-out
        cases (default: `Protocol()`).
    executor : str
        Where cost evaluations run: one of `bench.executors.EXECUTORS`; the result does
        not depend on it.
    jobs : int, optional
        Processes of the "process" executor (default: all cores).
    address : str, optional
        Scheduler address of the "dask" executor.
    progress : callable, optional
        Called with one line of text after every start.
    reuse : str or Path, or a sequence of them, optional
        Earlier tuning files of the same protocol but for the seed or the budget: the
        starts whose deterministic searches this tuning would repeat (the hand-set ones)
        are taken from them once they re-evaluate bit for bit (`search.reusable_starts`;
        the first file that has a start wins). The result is the same as without them;
        only the time differs.

    Returns
    -------
    dict
        The tuning document (JSON-ready): the protocol, and per controller (by spec)
        its class, gains, training cost, evaluations, starts, bounds, parameters at a
        bound, convergence and held-out costs; the special-case/general comparisons.

    Raises
    ------
    ValueError
        Bad protocol settings or specs, before any evaluation.
    """
    protocol = Protocol() if protocol is None else protocol
    protocol.validate()
    if not specs:
        raise ValueError("no controller to tune")
    cands = [candidate(spec, protocol.error) for spec in specs]
    if len({c.label for c in cands}) != len(cands):
        raise ValueError(f"controllers to tune must be distinct, got {list(specs)}")
    ordered, special_of = order_nested(cands)
    check_budget(ordered, protocol)
    reusable: dict[str, list[dict]] = {}
    if isinstance(reuse, str | Path):
        reuse = [reuse]
    for path in reuse or ():
        for label, starts in reusable_starts(load(path), protocol, Path(path).name).items():
            reusable.setdefault(label, []).extend(starts)
    start, cpu = time.perf_counter(), _cpu_seconds()
    entries: dict[str, dict] = {}
    doing = "starting the executor"
    try:
        # A user's controller is evaluated out of this process even on one job: one that
        # ends its process takes a worker down, which is reported (`_worker_lost`).
        user_code = any(":" in c.name for c in cands)
        with open_workers(executor, jobs=jobs, address=address, isolate=user_code) as workers:
            for cand in ordered:
                doing = f"tuning {cand.label!r}"
                special = special_of.get(cand.label)
                nested = nested_start(cand, entries[special]) if special else None
                began = time.perf_counter()
                best, starts = search_candidate(
                    cand, protocol, workers, nested, progress, reusable.get(cand.label, ())
                )
                wall = time.perf_counter() - began
                entries[cand.label] = _entry(cand, best, starts, protocol, wall)
            doing = f"evaluating the tuned {', '.join(map(repr, entries))} on the held-out cases"
            evaluate(entries, protocol, workers)
    except TuningFailed as exc:
        raise TuningFailed(f"{doing}: {exc}") from None
    pairs = [(special, general) for general, special in special_of.items()]
    doc = {
        "protocol": protocol.to_dict(),
        "cost": _describe(protocol),
        "versions": versions(),
        "wall_time_s": time.perf_counter() - start,
        # the pool's workers are reaped when it closes: their CPU time is in by now
        "cpu_time_s": _cpu_seconds() - cpu,
        "executor": executor,
        "controllers": {c.label: entries[c.label] for c in cands},
        "comparisons": comparisons(entries, pairs, protocol),
    }
    return assess(doc)


def _describe(protocol: Protocol) -> str:
    """The objective in words, as the tuning file states it."""
    if protocol.on_splits:
        return (
            f"1 / score on the training split {protocol.split} (the benchmark's objective; "
            f"best start chosen on {protocol.validation})"
        )
    return (
        f"sum over motors of {COSTS[protocol.cost]} on the {protocol.settings.plant} plant "
        f"(the paper's criterion on the {protocol.trajectory} trajectory)"
    )
