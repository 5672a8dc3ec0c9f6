"""The PID/FOPID verdict of a tuning with its range over seeded random held-out cases.

Runs a tuning file's special-case and general controllers (PID and FOPID) on the tuning
protocol's random held-out set — `experiments.tuning.random_heldout`: seeded random smooth
trajectories, the platform mass scaled by a factor drawn per case from 0.5..1.5 — at the
default physics, and prints the ratio of the training cost (Σ torque MSE) and of the angle
SSE as median, 5–95 % range and extremes. `tune` records the same for every new tuning;
this script gives it for a tuning file made before (or at another physics):

    python benchmarks/verdict_range.py --gains maryland_mj/tuned/tuned_position.json
"""

from __future__ import annotations

import argparse

import numpy as np

from maryland_mj.bench.runs import RunConfig, run_all
from maryland_mj.experiments import tuning


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", required=True, help="a tuning file (maryland-bench tune)")
    parser.add_argument("--cases", type=int, default=tuning.RANDOM_HELDOUT, help="random cases")
    parser.add_argument("--jobs", type=int, default=None, help="processes (default: all cores)")
    parser.add_argument("--duration", type=float, default=None, help="s per run (default all)")
    args = parser.parse_args()
    doc = tuning.load(args.gains)
    protocol = tuning.Protocol.from_dict(doc["protocol"])
    cases = tuning.random_heldout(args.cases)
    for pair in doc["comparisons"]:
        labels = (pair["special_case"], pair["general"])
        configs = [
            RunConfig(
                doc["controllers"][label]["controller"],
                case["trajectory"],
                # The tuning's plant, physics and rig.
                protocol.case_settings(case).replace(duration=args.duration),
                name=f"{label}|{name}",
            )
            for label in labels
            for name, case in cases.items()
        ]
        records = {r.config.name: r for r in run_all(configs, jobs=args.jobs, progress=False)}
        for metric, what in (("mse_torque", "training cost"), ("sse_angle", "angle SSE")):
            ratios = []
            for case in cases:
                a, b = (records[f"{label}|{case}"] for label in labels)
                if a.status == b.status == "ok":
                    ratios.append(sum(a.metrics[metric]) / sum(b.metrics[metric]))
            p5, median, p95 = np.percentile(ratios, [5, 50, 95])
            print(
                f"{args.gains}: {what} {labels[0]}/{labels[1]} over {len(ratios)} of "
                f"{len(cases)} random cases: median {median:.3f}, 5-95 % {p5:.3f}-{p95:.3f}, "
                f"extremes {min(ratios):.3f}-{max(ratios):.3f}"
            )


if __name__ == "__main__":
    main()
