"""What one evaluation of the benchmark's objective costs: 1/score on the training split.

One evaluation runs every task of the training split (`maryland-train-v1`: 7 runs of 3 s,
21 simulated seconds) for one point of the PID's search space and makes its score
(`experiments.tuning.objective.SuiteCost`). The same points (--points, default 6: one
PID poll) are evaluated one at a time (`SuiteCost.__call__`) and together
(`costs.point_costs`, the runs that can share a batch in one `simulate_batch`),
interleaved, best of --repeats; the costs of both are checked equal bit for bit before
anything is printed. Prints CPU seconds per evaluation and per simulated second, and the
ratio of the two ways.
Usage: python benchmarks/objective_rate.py [--points N] [--repeats N] [--tasks N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from maryland_mj.experiments.tuning import TRAIN_SPLIT, SuiteCost, candidate
from maryland_mj.experiments.tuning import objective as objective_module
from maryland_mj.experiments.tuning.costs import point_costs


def points(n: int, seed: int = 0) -> tuple[SuiteCost, list[np.ndarray]]:
    """The PID's score objective and n points scattered around its hand-set start."""
    cand = candidate("stiff_pid", "position")
    rng = np.random.default_rng(seed)
    centre = cand.space.encode(cand.start)
    lo, hi = np.array(cand.space.bounds()).T
    xs = [
        np.clip(centre + 0.05 * (hi - lo) * rng.standard_normal(centre.size), lo, hi)
        for _ in range(n)
    ]
    return SuiteCost(cand.name, cand.fixed, cand.space, TRAIN_SPLIT), xs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--tasks", type=int, default=None, help="the split's first N (tests)")
    args = parser.parse_args()
    if args.tasks is not None:  # a tiny workload: the first N tasks of the split
        from dataclasses import replace

        suite = objective_module.loaded_suite(TRAIN_SPLIT)
        keep = suite.tasks[: args.tasks]
        rms = {t.name: suite.reference_rms_mm[t.name] for t in keep}
        objective_module.loaded_suite.cache_clear()
        small = replace(suite, tasks=keep, reference_rms_mm=rms)
        objective_module.loaded_suite = lambda name: small
    cost, xs = points(args.points)
    seconds = objective_module.suite_seconds(TRAIN_SPLIT)
    alone = batched = np.inf
    for _ in range(args.repeats):
        t0 = time.process_time()
        one = [cost(x) for x in xs]
        alone = min(alone, time.process_time() - t0)
        t0 = time.process_time()
        many = point_costs(cost, xs)
        batched = min(batched, time.process_time() - t0)
        if one != many:
            raise SystemExit(f"one at a time and batched differ: {one} vs {many}")
    n = len(xs)
    print(f"training split {TRAIN_SPLIT}: {seconds:g} simulated s per evaluation")
    print(
        f"one at a time: {alone / n:.3f} s CPU per evaluation "
        f"({alone / n / seconds:.4f} s CPU per simulated s)"
    )
    print(f"batched ({n} points): {batched / n:.3f} s CPU per evaluation")
    print(f"batched / one at a time: {alone / batched:.2f}x the evaluations per CPU second")


if __name__ == "__main__":
    main()
