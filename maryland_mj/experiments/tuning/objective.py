"""The benchmark's own objective: the suite score on the training split, as a cost.

`score` ranks a controller by the geometric mean over a suite's tasks of
s_t = e_ref,t / e_t (the reference's platform RMS error over the controller's, a failed
task at `bench.score.SCORE_FLOOR`). Tuning by it minimises

    cost = 1 / score = geometric mean over the tasks of min(e_t / e_ref,t, 1 / SCORE_FLOOR)

on a ``train`` suite, through the same function that makes a score document
(`bench.score.score_document`), not a second copy: a point's cost is exactly 1 over the
score `maryland-bench score` would print for it on that suite. A point the controller's
class refuses (a gain out of its domain) costs inf; a point whose every task fails costs
1 / SCORE_FLOOR = 100, as a score of it would say.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...bench.executors import IN_PROCESS, Workers
from ...bench.registry import ControllerSpec, format_spec
from ...bench.runs import RunConfig, RunRecord, execute_grouped
from ...bench.score import score_document, scored
from ...bench.suite import Suite, load_suite
from .costs import point_costs
from .space import SearchSpace

__all__ = [
    "SCORE_OBJECTIVE",
    "SuiteCost",
    "check_split",
    "loaded_suite",
    "split_cost",
    "suite_seconds",
]

SCORE_OBJECTIVE = "score"
"""The objective's name (`Protocol.cost`, ``tune --objective``)."""


@functools.cache
def loaded_suite(name: str) -> Suite:
    """A shipped suite, loaded once per process (the workers of a pool each load it)."""
    return load_suite(name, check_reachable=False)


def check_split(name: str, split: str) -> Suite:
    """The suite `name`, which must be a ``split`` suite (a tuning never reads a test suite).

    Raises
    ------
    ValueError
        An unknown suite, or one of another split (one line naming both).
    """
    suite = load_suite(name)
    if suite.split != split:
        raise ValueError(
            f"suite {name!r} is a {suite.split} suite; a tuning's "
            f"{'training' if split == 'train' else split} split must be a {split} suite "
            "(the test suite is never read by tuning or training)"
        )
    if not suite.reference_rms_mm:
        raise ValueError(f"suite {name!r} has no frozen reference (maryland-bench suite freeze)")
    return suite


def suite_seconds(suite: str) -> float:
    """Simulated seconds of one evaluation on a suite: the sum of its tasks' run lengths
    (`split_cost` runs no undisturbed twins)."""
    from ...physics.trajectories import get_trajectory

    total = 0.0
    for task in loaded_suite(suite).tasks:
        duration = task.settings.duration or get_trajectory(task.trajectory).duration
        total += duration
    return total


def split_cost(
    suite: str,
    specs: Sequence[str],
    physics: dict[str, Any] | None = None,
    *,
    workers: Workers = IN_PROCESS,
) -> list[dict[str, Any]]:
    """Score documents' essentials of controller specs on a suite, their runs through
    `runs.execute_many` together (in batches where one worker runs them).

    Parameters
    ----------
    suite : str
        A shipped suite's name.
    specs : sequence of str
        Controller specs.
    physics : dict, optional
        Overrides of every task's physics (``dt`` in s, ``integrator``: the physics check).
    workers : executors.Workers
        Where the runs go (default: this process).

    Returns
    -------
    list of dict
        Per spec: ``cost`` (1 / score), ``score``, ``tasks`` (task name → its score) and
        ``failed`` (the failed tasks' names).
    """
    groups = [_split_configs(suite, spec, physics) for spec in specs]
    return [
        _split_summary(suite, records)
        for records in execute_grouped(groups, scored, workers=workers)
    ]


def _split_configs(
    suite: str, spec: str | ControllerSpec, physics: dict[str, Any] | None = None
) -> list[RunConfig]:
    """Every task's run of a spec on a suite, at `physics` (a parsed spec is shared by
    its tasks; a text one that does not build fails each run, which scores 0)."""
    # The score reads the platform's RMS error alone: a disturbed task's undisturbed twin
    # run (for the deviation metrics) changes no score, and costs 3 of a split's 10 runs:
    # the deviation is measured from the start (RunConfig's default), with no twin.
    return [
        RunConfig(spec, task.trajectory, task.settings.replace(**(physics or {})), task.name)
        for task in loaded_suite(suite).tasks
    ]


def _split_summary(suite: str, records: list[RunRecord]) -> dict[str, Any]:
    """`split_cost`'s essentials of one spec's records (`score.scored`) on a suite."""
    doc = score_document(loaded_suite(suite), records[0].config.controller, records)
    return {
        "cost": 1.0 / doc["score"],
        "score": doc["score"],
        "tasks": {t["name"]: t["score"] for t in doc["tasks"]},
        "failed": doc["failed"],
    }


@dataclass(frozen=True)
class SuiteCost:
    """The score objective at a point of a candidate's search space (picklable; a
    `costs.PointCost`): 1 / score on `suite` (module docstring), the point's runs those
    of the suite's tasks."""

    name: str
    fixed: dict[str, Any]
    space: SearchSpace
    suite: str

    def __call__(self, x: np.ndarray) -> float:
        """The cost of one point, its runs in this process (`costs.point_costs`)."""
        return point_costs(self, [x])[0]

    def configs(self, x: np.ndarray) -> list[RunConfig]:
        """The suite's runs at `x`; none for gains the class refuses (no point of the
        space: inf)."""
        try:
            spec = ControllerSpec.parse(self.spec(x))
            spec.check()  # built once here: a refusal costs no run
        except ValueError:
            return []
        return _split_configs(self.suite, spec)

    def value(self, record: RunRecord) -> RunRecord:
        """`score.scored` of a run's record (in the worker that ran it)."""
        return scored(record)

    def point_cost(self, values: list[RunRecord]) -> float:
        """1 / score of one point's records."""
        return _split_summary(self.suite, values)["cost"]

    def spec(self, x: np.ndarray) -> str:
        """The controller spec of a point."""
        return format_spec(self.name, {**self.fixed, **self.space.decode(np.asarray(x))})
