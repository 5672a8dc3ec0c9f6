"""Generalised pattern search (GPS), the derivative-free optimiser the paper tuned with.

Coordinate search on a mesh, in coordinates scaled to the bounds (u = (x − lo)/(hi − lo)):
each iteration polls the 2n points u ± Δ e_i that lie inside the bounds (points outside
are never evaluated), in a fixed order; if the best polled point improves on the incumbent
the step succeeds, the incumbent moves there and the mesh expands (Δ ← expansion·Δ, capped
at 1); otherwise the mesh contracts (Δ ← contraction·Δ). It stops when Δ < `mesh_tol`, when
the evaluation budget is spent (a mesh with no poll point inside the bounds contracts). The
points of one poll are evaluated in parallel processes when `jobs` > 1; the result does
not depend on `jobs` (complete polls, ties broken by poll order). Repeated points are
looked up, not re-evaluated.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PatternSearchResult", "pattern_search"]


@dataclass
class PatternSearchResult:
    """x: best point; fun: its cost; evaluations: cost calls made; iterations; mesh: final Δ;
    reason: why it stopped; history: every evaluated (x, f) in evaluation order."""

    x: NDArray[np.float64]
    fun: float
    evaluations: int
    iterations: int
    mesh: float
    reason: str
    history: list[tuple[NDArray[np.float64], float]] = field(default_factory=list)


def _finite(value: float) -> float:
    value = float(value)
    return value if math.isfinite(value) else math.inf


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
    jobs: int = 1,
    callback: Callable[[int, NDArray[np.float64], float], None] | None = None,
) -> PatternSearchResult:
    """Minimise `fun` over the box `bounds` from `x0` (see module docstring).

    `fun` must be picklable (a module-level function or callable object) when jobs > 1;
    a non-finite cost counts as +inf (e.g. a diverged simulation).
    """
    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    x0 = np.asarray(x0, dtype=float)
    n = lo.size
    if x0.shape != (n,):
        raise ValueError(f"x0 has shape {x0.shape}, bounds describe {n} variables")
    if not np.all(hi > lo):
        raise ValueError(f"every bound needs lo < hi, got {list(zip(lo, hi, strict=True))}")
    if np.any(x0 < lo) or np.any(x0 > hi):
        raise ValueError(f"x0={x0.tolist()} lies outside the bounds")
    if not (0 < contraction < 1 <= expansion):
        raise ValueError("need 0 < contraction < 1 <= expansion")
    if max_evaluations < 1:
        raise ValueError("max_evaluations must be >= 1")
    span = hi - lo
    to_x = lambda u: lo + u * span  # noqa: E731
    cache: dict[tuple, float] = {}
    history: list[tuple[NDArray, float]] = []

    pool = None
    if jobs > 1:
        ctx = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
        pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)

    def evaluate(points: list[NDArray]) -> list[float]:
        keys = [tuple(np.round(p, 12)) for p in points]
        todo = [i for i, k in enumerate(keys) if k not in cache]
        todo = todo[: max(0, max_evaluations - len(history))]
        xs = [to_x(points[i]) for i in todo]
        values = list(pool.map(fun, xs)) if (pool and len(xs) > 1) else [fun(x) for x in xs]
        for i, x, v in zip(todo, xs, values, strict=True):
            cache[keys[i]] = _finite(v)
            history.append((x, cache[keys[i]]))
        return [cache.get(k, math.inf) for k in keys]

    try:
        u = (x0 - lo) / span
        (f,) = evaluate([u])
        delta, iterations, reason = float(mesh), 0, ""
        while True:
            if delta < mesh_tol:
                reason = f"mesh size {delta:.3g} below tolerance {mesh_tol}"
                break
            if len(history) >= max_evaluations:
                reason = f"evaluation budget of {max_evaluations} spent"
                break
            poll = []
            for i in range(n):
                for sign in (1.0, -1.0):
                    p = u.copy()
                    p[i] += sign * delta
                    if -1e-12 <= p[i] <= 1 + 1e-12:
                        p[i] = min(max(p[i], 0.0), 1.0)
                        poll.append(p)
            if not poll:  # the mesh outgrew the box: refine it
                delta *= contraction
                continue
            values = evaluate(poll)
            iterations += 1
            best = int(np.argmin(values))
            if values[best] < f:
                u, f = poll[best], values[best]
                delta = min(1.0, delta * expansion)
            else:
                delta *= contraction
            if callback is not None:
                callback(iterations, to_x(u), f)
    finally:
        if pool is not None:
            pool.shutdown()
    return PatternSearchResult(to_x(u), f, len(history), iterations, delta, reason, history)
