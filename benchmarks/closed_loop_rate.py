"""Closed-loop runner speed against raw mj_step of the same runs, in one process.

Prints, in one run: `simulate` on the paper trajectory with PID, FOPID (Oustaloup
n = 11) and FOPID (Grünwald–Letnikov, L = 1000) for the native <dcmotor>, the compiled
Python motor and the interpreted one, at each motor's default physics (the compiled and
interpreted motors: RK4 at 1 ms, one step per control period; the native one
implicitfast at 0.5 ms), as physics steps/s and as a ratio to raw mj_step replaying the
same run (the same model, physics, states and voltages, the same motor, no controller,
no logs: what the runner itself costs; goals, compiled motor: >= 0.80 PID, >= 0.75 FOPID
Oustaloup, >= 0.65 FOPID GL). Then where a control period's time goes inside
`simulate`, the share of each run's time spent inside mj_step (the runner's efficiency
measured within the run, the figure least disturbed by other work), the cost of a 60 s
run against a 15 s one (goal: <= 4.2x) and what the compiled motor costs a new process
(numba import, first compile, load from numba's cache).
Rates are the best of --repeats, ratios the median of --repeats paired measurements, the
cases interleaved (the machine may be shared with other work);
--clock cpu reads this process's CPU time instead of the wall clock everywhere (the time
it waits while other programs run then drops out; sharing a core still slows it).
Usage: python benchmarks/closed_loop_rate.py [--repeats N] [--clock wall|cpu] [--duration S]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np

from maryland_mj import simulate
from maryland_mj import simulation as sim
from maryland_mj.controllers import FOPID, PID, paper_fopid
from maryland_mj.physics.trajectories import Helix
from maryland_mj.simulation import lockstep

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paper_timing import replay  # the same replay for both scripts

CONTROLLERS = {
    "PID": lambda: PID(kp=0.15, ki=0.05, kd=0.04),
    "FOPID (Oustaloup n=11)": paper_fopid,
    "FOPID (GL L=1000)": lambda: FOPID(0.125, 0.8114, 0.0502, 0.5, 0.5, method="gl"),
}
LOOP_MOTORS = ("native", "python", "python_interpreted")


DURATION = None
"""Seconds of each paper-trajectory run (None: the whole trajectory, 15 s; --duration)."""


def closed_loop(controller: str, motor: str, trajectory="paper", duration=None):
    """One `simulate` run: (its closed-loop seconds, wall_time_s; the result)."""
    duration = DURATION if duration is None else duration
    run = simulate(CONTROLLERS[controller](), trajectory, motor=motor, duration=duration)
    return run.wall_time_s, run


def measure(repeats: int) -> dict[str, dict[str, float]]:
    """Per case: best seconds, physics steps, and the median over repeats of the ratio
    to the replay of the same run (taken within one back-to-back pair, so that load
    from other programs, which changes over seconds, mostly cancels; the cases are
    interleaved within each repeat)."""
    samples: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for _ in range(repeats):
        for motor in LOOP_MOTORS:
            for ctrl in CONTROLLERS:
                seconds, run = closed_loop(ctrl, motor)
                case = samples[f"{motor} motor ({run.integrator}, {run.dt * 1e3:g} ms), {ctrl}"]
                case["seconds"].append(seconds)
                case["steps"].append(run.physics_steps)
                case["÷ raw replay"].append(replay(run, 1) / seconds)
    return {
        label: {
            what: min(values) if what == "seconds" else float(np.median(values))
            for what, values in case.items()
        }
        for label, case in samples.items()
    }


class PhaseTimer:
    """Wraps the runner's per-period calls to add up their time (ns), restoring them after."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = defaultdict(int)
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner, name: str, phase: str) -> None:
        original = getattr(owner, name)
        clock, totals = time.perf_counter_ns, self.ns

        def timed(*args, **kwargs):
            start = clock()
            try:
                return original(*args, **kwargs)
            finally:
                totals[phase] += clock() - start

        self._undo.append((owner, name, original))
        setattr(owner, name, timed)

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)


def breakdown(controller: str) -> dict[str, float]:
    """µs per control period of each part of one `simulate` run (compiled motor, paper):
    the loop of one run (`simulation.lockstep`) on its own MjData (`StepPhysics`)."""
    ctrl = CONTROLLERS[controller]()
    timer = PhaseTimer()
    timer.wrap(mujoco, "mj_step", PHYSICS)
    timer.wrap(sim.MujocoPlant, "closure_residual", RESIDUAL)
    timer.wrap(lockstep.StepPhysics, "step", ADVANCE)  # mj_step, the residual after it
    timer.wrap(sim.MujocoPlant, "check", CHECKS)
    timer.wrap(lockstep._Vectorised, "_fill", "observation: references, measured state")
    timer.wrap(ctrl, "update", UPDATE)
    try:
        run = simulate(ctrl, "paper", duration=DURATION)
    finally:
        timer.restore()
    periods = run.t.size
    us = {phase: ns / 1e3 / periods for phase, ns in timer.ns.items()}
    # Nested calls: report each part once, exclusive of what it calls.
    us[ADVANCE] -= us[PHYSICS] + us[RESIDUAL]
    total = run.wall_time_s * 1e6 / periods
    us["rest: logs, voltage check, loop, set-up, results, timers"] = total - sum(us.values())
    us["total"] = total
    return us


PHYSICS = "physics: mj_step, motor callback included"
ADVANCE = "advance: the physics call"
RESIDUAL = "loop-closure residual at the state reached"
CHECKS = "divergence checks"
UPDATE = "controller update"


def compile_costs() -> dict[str, float]:
    """Seconds a fresh process spends on the compiled motor: numba import, compile, load."""
    code = (
        "import time, maryland_mj.simulation; from maryland_mj.physics import motor_callbacks\n"
        "t0 = time.perf_counter(); import numba; t1 = time.perf_counter()\n"
        "motor_callbacks._compiled_callback(); t2 = time.perf_counter()\n"
        "print(t1 - t0, t2 - t1)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [
            subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
            for _ in range(2)
        ]
    (imp, first), (_, cached) = (map(float, r.stdout.split()) for r in runs)
    return {"import numba": imp, "first compile": first, "load from numba's cache": cached}


def print_rates(cases: dict[str, dict[str, float]]) -> None:
    print("steps/s: the best run; ratio: the median of the paired ratios")
    print(f"{'case':64s} {'steps/s':>9s} {'÷ raw replay of the run':>24s}")
    for label, case in cases.items():
        rate = case["steps"] / case["seconds"]
        print(f"{label:64s} {rate:9,.0f} {case['÷ raw replay']:24.2f}")


def print_breakdown(repeats: int) -> None:
    tables = {}
    for ctrl in CONTROLLERS:  # each part: its best over the repeats
        runs = [breakdown(ctrl) for _ in range(repeats)]
        tables[ctrl] = {part: min(r[part] for r in runs) for part in runs[0]}
    print("\nper control period inside simulate (compiled motor, paper trajectory), µs:")
    print(f"{'part':52s}" + "".join(f"{c:>24s}" for c in tables))
    for part in next(iter(tables.values())):
        print(f"{part:52s}" + "".join(f"{t[part]:24.2f}" for t in tables.values()))
    print("(each part timed by a wrapper around its call; the wrappers' cost is in 'rest')")
    run = closed_loop("PID", "python")[1]  # its voltages, replayed with each callback
    extra = [
        replay(run, 1, "python_interpreted") - replay(run, 1, "python") for _ in range(repeats)
    ]
    print(
        "of the physics, the interpreted callback against the compiled one (replaying the "
        f"PID run with each, {run.integrator} at {run.dt * 1e3:g} ms, median of pairs): "
        f"{np.median(extra) * 1e6 / run.t.size:.2f} µs per period"
    )


def physics_share(controller: str, motor: str) -> float:
    """Time inside mj_step ÷ simulate's closed-loop time, within one run.

    The same run's physics against everything else, measured at the same moments: the
    figure least disturbed by other programs (one wrapper call per period biases it low).
    """
    timer = PhaseTimer()
    timer.wrap(mujoco, "mj_step", PHYSICS)
    try:
        run = simulate(CONTROLLERS[controller](), "paper", motor=motor, duration=DURATION)
    finally:
        timer.restore()
    return timer.ns[PHYSICS] / 1e9 / run.wall_time_s


def print_physics_share(repeats: int) -> None:
    print("\ntime inside mj_step ÷ closed-loop time, within each run (median of the repeats):")
    print(f"{'motor':20s}" + "".join(f"{c:>24s}" for c in CONTROLLERS))
    for motor in LOOP_MOTORS:
        shares = [np.median([physics_share(c, motor) for _ in range(repeats)]) for c in CONTROLLERS]
        print(f"{motor:20s}" + "".join(f"{x:24.2f}" for x in shares))


def print_length_scaling(repeats: int) -> None:
    short = 15.0 if DURATION is None else DURATION
    helix = Helix(duration=4 * short)
    for ctrl in ("PID", "FOPID (GL L=1000)"):
        ratios = [  # back-to-back pairs, as for the rates
            closed_loop(ctrl, "python", helix, 4 * short)[0]
            / closed_loop(ctrl, "python", helix, short)[0]
            for _ in range(repeats)
        ]
        print(
            f"{ctrl}: a {4 * short:g} s run costs {np.median(ratios):.2f} x a {short:g} s run "
            "(median; goal <= 4.2)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument("--duration", type=float, default=None, help="s per run (default 15)")
    args = parser.parse_args()
    global DURATION
    DURATION = args.duration
    if args.clock == "cpu":  # simulate's own wall_time_s included
        time.perf_counter, time.perf_counter_ns = time.process_time, time.process_time_ns
    print(f"clock: {args.clock}")
    costs = compile_costs()
    simulate(PID(), "hold", duration=0.01)  # this process compiles (or loads) the motor now
    print_rates(measure(args.repeats))
    print_breakdown(args.repeats)
    print_physics_share(args.repeats)
    print()
    print_length_scaling(args.repeats)
    print(
        "compiled motor in a new process: "
        + ", ".join(f"{what} {seconds:.2f} s" for what, seconds in costs.items())
    )


if __name__ == "__main__":
    main()
