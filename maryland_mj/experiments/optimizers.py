"""Box-bounded derivative-free optimisers with one interface, for tuning controllers.

`OPTIMIZERS` maps a name to a function ``(fun, x0, bounds, *, max_evaluations, map, seed)``
returning a `SearchResult`: "pattern" is the generalised pattern search below (the paper
tuned with it), "de" is SciPy's differential evolution. Both evaluate points through
`map` (a process pool's or a Dask cluster's map runs them in parallel) and never exceed
the evaluation budget.

Generalised pattern search (GPS), the derivative-free optimiser the paper tuned with:

Coordinate search on a mesh, in coordinates scaled to the bounds (u = (x − lo)/(hi − lo)):
each iteration polls the 2n points u ± Δ e_i that lie inside the bounds (points outside
are never evaluated), in a fixed order; if the best polled point improves on the incumbent
the step succeeds, the incumbent moves there and the mesh expands (Δ ← expansion·Δ, capped
at 1); otherwise the mesh contracts (Δ ← contraction·Δ). It stops when Δ < `mesh_tol` or
when the evaluation budget is spent (a mesh with no poll point inside the bounds
contracts). The points of one poll go through `map` together (a process pool's map runs
them in parallel); the result does not depend on the map (complete polls, ties broken by
poll order). Repeated points are looked up, not re-evaluated.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "OPTIMIZERS",
    "PatternSearchResult",
    "SearchResult",
    "differential_evolution",
    "pattern_search",
]

Map = Callable[[Callable, Iterable], Iterable]


@dataclass
class SearchResult:
    """The outcome of an optimiser in `OPTIMIZERS`."""

    x: NDArray[np.float64]
    """Best point found."""
    fun: float
    """Its cost."""
    evaluations: int
    """Cost evaluations made."""
    reason: str
    """Why the search stopped."""
    converged: bool
    """It stopped on its own criterion (mesh or population tolerance), not the budget."""
    history: list[tuple[NDArray[np.float64], float]] = field(default_factory=list)
    """Every evaluated (x, cost), in evaluation order."""


@dataclass
class PatternSearchResult:
    """The outcome of `pattern_search`."""

    x: NDArray[np.float64]
    """Best point found."""
    fun: float
    """Its cost."""
    evaluations: int
    """Cost evaluations made."""
    iterations: int
    """Polls made."""
    mesh: float
    """Final mesh size Δ (scaled coordinates)."""
    reason: str
    """Why the search stopped."""
    history: list[tuple[NDArray[np.float64], float]] = field(default_factory=list)
    """Every evaluated (x, cost), in evaluation order."""


def _finite(value: float) -> float:
    value = float(value)
    return value if math.isfinite(value) else math.inf


class _Evaluations:
    """Costs of scaled points, each point evaluated once, within the budget, in order."""

    def __init__(self, fun, lo: NDArray, span: NDArray, budget: int, map_: Map) -> None:
        self.fun, self.lo, self.span, self.budget, self.map = fun, lo, span, budget, map_
        self.cache: dict[tuple, float] = {}
        self.history: list[tuple[NDArray, float]] = []

    def to_x(self, u: NDArray) -> NDArray:
        return self.lo + u * self.span

    @property
    def spent(self) -> bool:
        return len(self.history) >= self.budget

    def __call__(self, points: list[NDArray]) -> list[float]:
        keys = [tuple(np.round(p, 12)) for p in points]
        todo = [i for i, k in enumerate(keys) if k not in self.cache]
        todo = todo[: max(0, self.budget - len(self.history))]
        xs = [self.to_x(points[i]) for i in todo]
        # Through the map even for one point: the map decides where user code runs
        # (a worker process, when the tuning isolates it).
        values = list(self.map(self.fun, xs)) if xs else []
        for i, x, v in zip(todo, xs, values, strict=True):
            self.cache[keys[i]] = _finite(v)
            self.history.append((x, self.cache[keys[i]]))
        return [self.cache.get(k, math.inf) for k in keys]


def _poll(u: NDArray, delta: float) -> list[NDArray]:
    """The points u ± Δ e_i that lie in the unit box, in a fixed order."""
    points = []
    for i in range(u.size):
        for sign in (1.0, -1.0):
            p = u.copy()
            p[i] += sign * delta
            if -1e-12 <= p[i] <= 1 + 1e-12:
                p[i] = min(max(p[i], 0.0), 1.0)
                points.append(p)
    return points


def _check_arguments(x0, lo, hi, contraction, expansion, max_evaluations) -> None:
    if x0.shape != lo.shape:
        raise ValueError(f"x0 has shape {x0.shape}, bounds describe {lo.size} variables")
    if not np.all(hi > lo):
        raise ValueError(f"every bound needs lo < hi, got {list(zip(lo, hi, strict=True))}")
    if np.any(x0 < lo) or np.any(x0 > hi):
        raise ValueError(f"x0={x0.tolist()} lies outside the bounds")
    if not (0 < contraction < 1 <= expansion):
        raise ValueError("need 0 < contraction < 1 <= expansion")
    if max_evaluations < 1:
        raise ValueError("max_evaluations must be >= 1")


def pattern_search(
    fun: Callable[[NDArray[np.float64]], float],
    x0: ArrayLike,
    bounds: Sequence[tuple[float, float]],
    *,
    mesh: float = 0.25,
    mesh_tol: float = 1e-3,
    expansion: float = 2.0,
    contraction: float = 0.5,
    max_evaluations: int = 200,
    map: Map = map,
    callback: Callable[[int, NDArray[np.float64], float], None] | None = None,
) -> PatternSearchResult:
    """Minimise a cost over a box by generalised pattern search (see module docstring).

    Parameters
    ----------
    fun : callable
        Cost of a point x (shape (n,)); a non-finite cost counts as +inf (e.g. a
        diverged simulation). Must be picklable when `map` runs in other processes.
    x0 : array_like, shape (n,)
        Start point, inside the bounds.
    bounds : sequence of (lo, hi)
        One pair per variable, lo < hi.
    mesh, mesh_tol : float
        Initial and final mesh size, as fractions of each bound's width.
    expansion, contraction : float
        Mesh factors after a successful and a failed poll (contraction < 1 <= expansion).
    max_evaluations : int
        Budget of cost evaluations.
    map : callable
        ``map(fun, points)`` evaluating one poll's points, e.g. a process pool's `map`.
    callback : callable, optional
        Called as ``callback(iteration, best_x, best_cost)`` after every poll.

    Returns
    -------
    PatternSearchResult

    Raises
    ------
    ValueError
        Inconsistent x0, bounds, mesh factors or budget.
    """
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    x0 = np.asarray(x0, dtype=float)
    _check_arguments(x0, lo, hi, contraction, expansion, max_evaluations)
    evaluate = _Evaluations(fun, lo, hi - lo, max_evaluations, map)
    u = (x0 - lo) / (hi - lo)
    (f,) = evaluate([u])
    delta, iterations = float(mesh), 0
    while True:
        if delta < mesh_tol:
            reason = f"mesh size {delta:.3g} below tolerance {mesh_tol}"
            break
        if evaluate.spent:
            reason = f"evaluation budget of {max_evaluations} spent"
            break
        points = _poll(u, delta)
        if not points:  # the mesh outgrew the box: refine it
            delta *= contraction
            continue
        values = evaluate(points)
        iterations += 1
        best = int(np.argmin(values))
        if values[best] < f:
            u, f = points[best], values[best]
            delta = min(1.0, delta * expansion)
        else:
            delta *= contraction
        if callback is not None:
            callback(iterations, evaluate.to_x(u), f)
    return PatternSearchResult(
        evaluate.to_x(u), f, len(evaluate.history), iterations, delta, reason, evaluate.history
    )


def _pattern(fun, x0, bounds, *, max_evaluations: int, map: Map, seed: int) -> SearchResult:
    """`pattern_search` behind the common interface (it is deterministic: no seed)."""
    res = pattern_search(fun, x0, bounds, max_evaluations=max_evaluations, map=map)
    return SearchResult(
        res.x, res.fun, res.evaluations, res.reason, res.reason.startswith("mesh"), res.history
    )


DE_POPULATION = 5
"""Population size of `differential_evolution`, per dimension (SciPy's `popsize`)."""


def differential_evolution(
    fun: Callable[[NDArray[np.float64]], float],
    x0: ArrayLike,
    bounds: Sequence[tuple[float, float]],
    *,
    max_evaluations: int,
    map: Map = map,
    seed: int = 0,
) -> SearchResult:
    """SciPy's differential evolution within an evaluation budget, from a start point.

    The population (`DE_POPULATION` × n members, Halton-initialised, `x0` one of them)
    is evaluated generation by generation through `map` (SciPy's ``workers``, with
    deferred updating); the number of generations is what the budget allows. No
    polishing step: every evaluation counts against the budget.

    Parameters
    ----------
    fun : callable
        Cost of a point x (shape (n,)); non-finite costs count as +inf.
    x0 : array_like, shape (n,)
        A start point inside the bounds; it is a member of the first generation.
    bounds : sequence of (lo, hi)
        One pair per variable.
    max_evaluations : int
        Budget; at least one generation (`DE_POPULATION` × n evaluations).
    map : callable
        ``map(fun, points)`` for one generation.
    seed : int
        Seed of the initial population and of the mutations.

    Returns
    -------
    SearchResult

    Raises
    ------
    ValueError
        The budget does not allow one generation, or inconsistent bounds or x0.
    """
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    x0 = np.asarray(x0, dtype=float)
    _check_arguments(x0, lo, hi, 0.5, 2.0, max_evaluations)
    generation = DE_POPULATION * lo.size
    if max_evaluations < generation:
        raise ValueError(
            f"differential evolution needs at least {generation} evaluations "
            f"({DE_POPULATION} x {lo.size} parameters) per start, got {max_evaluations}"
        )
    history: list[tuple[NDArray, float]] = []

    def recording_map(f, points):
        # `f` is SciPy's wrapper of `fun` with no extra arguments: `fun` itself goes to
        # `map`, so that a map that evaluates a cost's points together (a tuning's
        # `costs.cost_map`) sees it; the values are the same.
        points = [np.array(p, dtype=float) for p in points]
        values = [_finite(v) for v in map(fun, points)]
        history.extend(zip(points, values, strict=True))
        return values

    import scipy.optimize  # loaded when DE runs (1 s at the command line's start)

    res = scipy.optimize.differential_evolution(
        fun,
        list(zip(lo, hi, strict=True)),
        x0=x0,
        maxiter=max_evaluations // generation - 1,
        popsize=DE_POPULATION,
        init="halton",
        polish=False,
        updating="deferred",
        workers=recording_map,
        rng=seed,
    )
    converged = bool(res.success) and "maximum number of iterations" not in res.message
    return SearchResult(
        np.asarray(res.x, dtype=float),
        _finite(res.fun),
        len(history),
        res.message,
        converged,
        history,
    )


OPTIMIZERS: dict[str, Callable[..., SearchResult]] = {
    "pattern": _pattern,
    "de": differential_evolution,
}
"""Optimisers by name: "pattern" (generalised pattern search), "de" (differential evolution)."""
