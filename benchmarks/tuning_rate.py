"""Cost evaluations per second of the fair tuning, and the wall time of the committed ones.

One evaluation is one closed-loop run of the training trajectory (`minjerk`, 8 s) and its
metrics. Prints evaluations/s in this process (per core) and through a process pool on
all cores (their ratio is the parallel efficiency), then the wall time, budget and
evaluation count recorded in the committed tunings (benchmarks/tuned/).
Usage: python benchmarks/tuning_rate.py [--evaluations N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from controllers.base import ERROR_SIGNALS
from maryland_mj.bench.executors import open_map
from maryland_mj.bench.registry import tuned_file
from maryland_mj.documents import read_document
from maryland_mj.experiments.tuning import Protocol, TuningCost, candidate


def points(n: int, seed: int = 0):
    """The FOPID's position-error cost and n points scattered around its start point."""
    cand = candidate("fopid", "position")
    rng = np.random.default_rng(seed)
    centre = cand.space.encode(cand.start)
    lo, hi = np.array(cand.space.bounds()).T
    xs = [
        np.clip(centre + 0.05 * (hi - lo) * rng.standard_normal(centre.size), lo, hi)
        for _ in range(n)
    ]
    protocol = Protocol(error="position")
    cost = TuningCost(cand.name, cand.fixed, cand.space, protocol.trajectory, protocol.cost)
    return cost, xs


def rate(cost, xs, executor: str) -> float:
    with open_map(executor) as pool_map:
        pool_map(cost, xs[:1])  # warm the workers
        start = time.perf_counter()
        pool_map(cost, xs)
        return len(xs) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=8)
    args = parser.parse_args()
    cost, xs = points(args.evaluations)
    cores = os.cpu_count() or 1
    one = rate(cost, xs, "sequential")
    pool = rate(cost, xs, "process")
    print(f"cost evaluations (minjerk, 8 s, FOPID): {one:.2f}/s in one process (per core)")
    print(
        f"process pool on {cores} cores: {pool:.2f}/s = {pool / cores:.2f}/s per core "
        f"({pool / (one * cores):.0%} parallel efficiency)"
    )
    for error in ERROR_SIGNALS:
        try:
            doc = read_document(tuned_file(error), "committed tuning", fmt="json")
        except FileNotFoundError:
            print(f"no committed {error}-error tuning")
            continue
        evaluations = sum(e["evaluations"] for e in doc["controllers"].values())
        held = len(doc["controllers"]) * (1 + len(doc["protocol"]["heldout"]))
        print(
            f"committed {error}-error tuning: {doc['wall_time_s'] / 60:.1f} min wall "
            f"({doc['executor']}), {evaluations} cost evaluations + {held} evaluation runs, "
            f"budget {doc['protocol']['budget']} per controller over {doc['protocol']['starts']} "
            "starts"
        )


if __name__ == "__main__":
    main()
