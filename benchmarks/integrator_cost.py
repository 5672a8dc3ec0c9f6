"""What each MuJoCo integrator costs the closed loop, measured in one run.

`simulate` with the stiff position PID on the paper trajectory (15 s, 1 ms control
period) at each physics step and each integrator of `maryland_mj.simulation.INTEGRATORS`,
the cases interleaved (the machine may be shared with other work); prints the best
closed-loop wall time of --repeats for each, its ratio to implicitfast (the default) and
to Euler at the same step, and the largest loop-closure violation of the run.
Usage: python benchmarks/integrator_cost.py [--repeats N] [--duration S] [--dt S ...]
"""

from __future__ import annotations

import argparse

from maryland_mj import simulate
from maryland_mj.bench.registry import build_controller
from maryland_mj.physics.model import DEFAULT_INTEGRATOR
from maryland_mj.physics.motor_callbacks import load_compiled_motor
from maryland_mj.simulation import INTEGRATORS


def measure(steps, repeats: int, duration: float | None) -> dict[tuple[float, str], tuple]:
    """(dt, integrator) → (best closed-loop wall time in s, largest closure violation in m)."""
    load_compiled_motor()  # not in the first run's time
    best: dict[tuple[float, str], tuple[float, float]] = {}
    for _ in range(repeats):
        for dt in steps:
            for integrator in INTEGRATORS:
                run = simulate(
                    build_controller("stiff_pid"),
                    "paper",
                    dt=dt,
                    duration=duration,
                    integrator=integrator,
                )
                wall = min(run.wall_time_s, best.get((dt, integrator), (float("inf"),))[0])
                best[(dt, integrator)] = (wall, float(run.closure_violation.max()))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=None, help="s (default: 15)")
    parser.add_argument("--dt", type=float, nargs="+", default=[0.0005], help="physics steps (s)")
    args = parser.parse_args()
    best = measure(args.dt, args.repeats, args.duration)
    print(f"stiff_pid on the paper trajectory, best of {args.repeats} (interleaved):")
    for dt in args.dt:
        default, euler = best[(dt, DEFAULT_INTEGRATOR)][0], best[(dt, "Euler")][0]
        for integrator in INTEGRATORS:
            wall, closure = best[(dt, integrator)]
            print(
                f"  dt {dt * 1e3:g} ms {integrator:>12}: {wall:6.3f} s, "
                f"{wall / default:4.2f}x {DEFAULT_INTEGRATOR}, {wall / euler:4.2f}x Euler, "
                f"max closure {closure:.2g} m"
            )


if __name__ == "__main__":
    main()
