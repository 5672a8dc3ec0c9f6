"""A tuning's costs of points, made of runs: the runs of all the points asked at once (a
pattern-search poll, a DE generation) go through `bench.runs.execute_many` together.

A point cost (`PointCost`: `search.TuningCost`, `objective.SuiteCost`) says which runs a
point is made of (`configs`), what to keep of each run where it ran (`value`, the seam's
`runs.RecordReducer`) and the point's cost from those (`point_cost`). So the seam plans the
batches (one worker: a poll in one `simulate_batch`; several: one run per task, which
the pool balances, docs/batching.md) and isolates the processes, as for every other set
of runs; a point cost only says what a point is.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

import numpy as np

from ...bench.executors import IN_PROCESS, Workers
from ...bench.runs import RunConfig, RunRecord, execute_grouped

__all__ = ["PointCost", "cost_map", "point_costs"]


class PointCost(Protocol):
    """A cost of points of a search space, made of runs (picklable: its `value` crosses
    the process boundary)."""

    def configs(self, x: np.ndarray) -> list[RunConfig]:
        """The runs the cost of `x` reads; none for a point the controller's class
        refuses (it costs inf, with no run)."""

    def value(self, record: RunRecord) -> Any:
        """What is kept of one run's record, in the process that ran it (may raise
        `search.TuningFailed`: a run that failed by a bug is no cost)."""

    def point_cost(self, values: list) -> float:
        """The point's cost from the values of its runs, in `configs`' order."""


def point_costs(
    fun: PointCost, xs: Sequence[np.ndarray], workers: Workers = IN_PROCESS
) -> list[float]:
    """The costs of points, all their runs through one `execute_many` on `workers`.

    Each cost equals the point's alone bit for bit (a batch's result is `simulate`'s).

    Parameters
    ----------
    fun : PointCost
        The cost (`search.TuningCost`, `objective.SuiteCost`).
    xs : sequence of ndarray
        Points in the search space's coordinates (`space.SearchSpace.encode`).
    workers : executors.Workers
        Where the runs go (default: this process).

    Returns
    -------
    list of float
        The cost of each point, in order; inf for a point whose controller's class
        refuses it (no run).

    Raises
    ------
    search.TuningFailed
        A run raised other than by its gains, or its worker process died.
    """
    groups = [fun.configs(np.asarray(x)) for x in xs]
    values = execute_grouped(groups, fun.value, workers=workers)
    return [fun.point_cost(v) if v else math.inf for v in values]


def cost_map(workers: Workers = IN_PROCESS) -> Callable[[PointCost, Iterable], list[float]]:
    """The optimisers' ``map(fun, points)`` (`optimizers.OPTIMIZERS`) for point costs on
    `workers`: the points of one map, a poll or a generation, go to the seam together."""

    def mapped(fun: PointCost, points: Iterable) -> list[float]:
        return point_costs(fun, list(points), workers)

    return mapped
