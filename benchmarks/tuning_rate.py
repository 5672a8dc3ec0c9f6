"""Cost evaluations per second of the fair tuning, one run at a time and batched.

One evaluation is one closed-loop run of the training trajectory (`minjerk`, 8 s) and its
metrics, at the protocol's physics (the default: RK4 at 1 ms). The same points (as many
as --evaluations, default 10: one FOPID poll) are evaluated, in one run and interleaved
(best of --repeats), four ways: one run at a time (`TuningCost.__call__`) and batched
(`costs.point_costs`, one `simulate_batch`) in this process, and on a process pool of
all cores one run per task (`point_costs` on `executors.Processes`) and one batch per
worker. `tune` batches in this process and keeps one run per task on a pool (the plan of
`runs.execute_many`), the faster of each pair here; the pool's workers are held for
every map, as `tune` holds them. The costs of the four are checked equal bit for bit
before anything is printed. Then the wall time, budget and evaluation count recorded in
the committed tunings.
Usage: python benchmarks/tuning_rate.py [--evaluations N] [--repeats N] [--duration S]
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import numpy as np

from maryland_mj.bench.executors import Processes, chunks
from maryland_mj.bench.registry import tuned_file
from maryland_mj.controllers.base import ERROR_SIGNALS
from maryland_mj.documents import read_document
from maryland_mj.experiments.tuning import Protocol, TuningCost, candidate
from maryland_mj.experiments.tuning.costs import point_costs
from maryland_mj.simulation import RunSettings


def points(n: int, seed: int = 0, duration: float | None = None):
    """The FOPID's position-error cost and n points scattered around its start point."""
    cand = candidate("fopid", "position")
    rng = np.random.default_rng(seed)
    centre = cand.space.encode(cand.start)
    lo, hi = np.array(cand.space.bounds()).T
    xs = [
        np.clip(centre + 0.05 * (hi - lo) * rng.standard_normal(centre.size), lo, hi)
        for _ in range(n)
    ]
    protocol = Protocol(error="position", cost="torque", settings=RunSettings(duration=duration))
    cost = TuningCost(
        cand.name, cand.fixed, cand.space, protocol.trajectory, protocol.cost, protocol.settings
    )
    return cost, xs


def chunk_per_worker(pool: Processes):
    """One batch of the points per worker of `pool` (what `tune` does not do)."""

    def mapped(cost, xs):
        parts = chunks(list(xs), pool.workers)
        out: list = [None] * len(parts)
        pool.run(functools.partial(point_costs, cost), parts, out.__setitem__)
        return [v for part in out for v in part]

    return mapped


def timed(evaluate, cost, xs) -> tuple[float, float, list[float]]:
    """(evaluations per wall second, per CPU second of this process, the costs) of
    evaluating xs with `evaluate(cost, xs)`; the CPU rate, less sensitive to other work
    on the machine, means something only for the cases run in this process."""
    start, cpu = time.perf_counter(), time.process_time()
    costs = list(evaluate(cost, xs))
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return len(xs) / wall, len(xs) / max(cpu, 1e-9), costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--duration", type=float, default=None, help="s (default: 8, all)")
    args = parser.parse_args()
    cost, xs = points(args.evaluations, duration=args.duration)
    cores = os.cpu_count() or 1
    best: dict[str, float] = {}
    best_cpu: dict[str, float] = {}
    costs: dict[str, list[float]] = {}
    with Processes(cores).held() as pool:  # warm workers for every map, as `tune` has
        point_costs(cost, xs[:cores], pool)  # start the workers
        cases = {
            "one at a time, this process": lambda fun, points: [fun(x) for x in points],
            "batched, this process": point_costs,
            f"one at a time, pool of {pool.workers}": functools.partial(point_costs, workers=pool),
            f"batched, pool of {pool.workers}": chunk_per_worker(pool),
        }
        for _ in range(args.repeats):
            for name, evaluate in cases.items():
                rate, cpu_rate, costs[name] = timed(evaluate, cost, xs)
                best[name] = max(best.get(name, 0.0), rate)
                best_cpu[name] = max(best_cpu.get(name, 0.0), cpu_rate)
    reference = costs["one at a time, this process"]
    for name, got in costs.items():
        if got != reference:
            raise SystemExit(f"{name}: costs differ from one run at a time")
    print(
        f"cost evaluations (minjerk, 8 s, FOPID, {args.evaluations} points, physics "
        f"{cost.settings.integrator} at {cost.settings.dt * 1e3:g} ms), best of "
        f"{args.repeats}; costs equal bit for bit"
    )
    names = list(best)
    for before, after in (names[:2], names[2:]):
        print(f"{before:<32}{best[before]:>8.3f}/s")
        print(f"{after:<32}{best[after]:>8.3f}/s  = {best[after] / best[before]:.2f}x")
    before, after = names[:2]
    print(
        f"in this process per CPU second: {best_cpu[before]:.3f}/s one at a time, "
        f"{best_cpu[after]:.3f}/s batched = {best_cpu[after] / best_cpu[before]:.2f}x"
    )
    print(f"pool against this process, one at a time: {best[names[2]] / best[names[0]]:.2f}x")
    for error in ERROR_SIGNALS:
        try:
            doc = read_document(tuned_file(error), "committed tuning", fmt="json")
        except FileNotFoundError:
            print(f"no committed {error}-error tuning")
            continue
        evaluations = sum(e["evaluations"] for e in doc["controllers"].values())
        protocol = doc["protocol"]
        cases = 1 + len(protocol["heldout"]) + protocol.get("random_heldout", 0)
        # Each case at the protocol's physics and, with a physics check, at the reference.
        held = len(doc["controllers"]) * cases * (2 if "integrator" in protocol else 1)
        print(
            f"committed {error}-error tuning: {doc['wall_time_s'] / 60:.1f} min wall "
            f"({doc['executor']}), {evaluations} cost evaluations + {held} evaluation runs, "
            f"budget {doc['protocol']['budget']} per controller over {doc['protocol']['starts']} "
            "starts"
        )


if __name__ == "__main__":
    main()
