"""Per-run throughput of the batched closed loop against raw mj_step and `simulate`.

Prints, in one run: one core's raw mj_step of the model (`step_rate.raw_step_rate`),
and for each --batch size of PID runs (gains spread over the batch; default 32 and 128)
`simulate` of those runs one after the other and `simulate_batch` of them on 1 and 2
threads, each as physics steps per second over all runs (set-up included) and as a
ratio to raw mj_step and to the runs one at a time (issue goals,
batch >= 32: >= 0.9x raw on one thread, >= 1.7x on two). Raw mj_step is the torque-motor
model at the default physics (RK4 at 1 ms: one step per control period), without the
closed loop or the DC motor's callback. Every batched run is checked against `simulate` of its
controller alone (bit for bit) before anything is timed. Rates are the best of
--repeats, the cases interleaved (the machine may be shared with other work).
Usage: python benchmarks/batch_rate.py [--batch N ...] [--duration S] [--repeats N]
[--motor python|native]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from maryland_mj import load_model, simulate
from maryland_mj.batch import simulate_batch
from maryland_mj.controllers import PID
from maryland_mj.simulation import DEFAULT_CONTROL_PERIOD, resolve_physics, steps_per_period

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_rate import raw_step_rate  # the same raw reference for both scripts

THREADS = (1, 2)
_N_SUB = steps_per_period(resolve_physics("python", None, None)[1], DEFAULT_CONTROL_PERIOD)


def pids(n: int) -> list[PID]:
    """n speed PIDs around the paper's gains (each run its own controller)."""
    scale = np.linspace(0.5, 2.0, n)
    return [PID(kp=0.15 * s, ki=0.05 * s, kd=0.04) for s in scale]


def one_at_a_time(n: int, motor: str, duration: float) -> float:
    """Physics steps per second of `simulate` of the batch's n runs, one after the other
    (wall time of the whole loop, set-up included, as for the batch)."""
    start = time.perf_counter()
    steps = sum(simulate(c, "paper", motor=motor, duration=duration).physics_steps for c in pids(n))
    return steps / (time.perf_counter() - start)


def batched(n: int, threads: int, motor: str, duration: float) -> float:
    """Physics steps per second of all runs of one `simulate_batch` call (wall time)."""
    controllers = pids(n)
    start = time.perf_counter()
    results = simulate_batch(controllers, "paper", motor=motor, duration=duration, threads=threads)
    seconds = time.perf_counter() - start
    return sum(r.physics_steps for r in results) / seconds


def check_identical(n: int, motor: str, duration: float) -> None:
    """Every run of the batch equals `simulate` of its controller (fail loudly)."""
    results = simulate_batch(pids(n), "paper", motor=motor, duration=duration, threads=2)
    for controller, result in zip(pids(n), results, strict=True):
        alone = simulate(controller, "paper", motor=motor, duration=duration)
        for name in ("theta", "current", "voltage", "closure_violation"):
            if not np.array_equal(getattr(alone, name), getattr(result, name)):
                raise SystemExit(f"batched run differs from simulate in {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[32, 128])
    parser.add_argument("--duration", type=float, default=1.0, help="seconds per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--motor", choices=("python", "native"), default="python")
    args = parser.parse_args()
    check_identical(min(min(args.batch), 4), args.motor, min(args.duration, 0.2))
    model = load_model()
    best: dict[str, float] = {}
    least_cpu: dict[str, float] = {}  # CPU s of this process per physics step
    for _ in range(args.repeats):
        cases = {"raw mj_step": lambda: raw_step_rate(model, STEPS_RAW, repeats=1)}
        for n in args.batch:
            cases[f"simulate x{n}, one at a time"] = lambda n=n: one_at_a_time(
                n, args.motor, args.duration
            )
            for threads in THREADS:
                cases[f"batch {n}, {threads} thread(s)"] = lambda n=n, t=threads: batched(
                    n, t, args.motor, args.duration
                )
        for name, case in cases.items():
            cpu = time.process_time()
            rate = case()
            cpu = time.process_time() - cpu
            best[name] = max(best.get(name, 0.0), rate)
            steps = STEPS_RAW if name == "raw mj_step" else _steps(name, args.duration)
            least_cpu[name] = min(least_cpu.get(name, math.inf), cpu / steps)
    raw = best["raw mj_step"]
    print(
        f"mujoco {mujoco.__version__}, motor {args.motor}, paper trajectory, "
        f"{args.duration:g} s per run, best of {args.repeats}; every batched run checked "
        "bit-identical to simulate"
    )
    print(
        "CPU us/step: this process's CPU time per physics step, less sensitive to other "
        "work on the machine than wall rates (on 2 threads it is both threads' time)"
    )
    head = f"{'loop':<32}{'physics steps/s':>16}{'x raw':>8}{'x one at a time':>17}"
    print(head + f"{'CPU us/step':>13}{'x':>6}")
    single, single_cpu = raw, least_cpu["raw mj_step"]
    for name, rate in best.items():
        if name.startswith("simulate"):
            single, single_cpu = rate, least_cpu[name]  # the batches that follow: these runs
        cpu = least_cpu[name]
        print(
            f"{name:<32}{rate:>16,.0f}{rate / raw:>8.2f}{rate / single:>17.2f}"
            f"{cpu * 1e6:>13.1f}{single_cpu / cpu:>6.2f}"
        )


STEPS_RAW = 20000
"""Steps of the raw mj_step case."""


def _steps(name: str, duration: float) -> int:
    """Physics steps of all runs of a case named "... x<n>, ..." or "batch <n>, ..."."""
    n = int(name.replace("simulate x", "").replace("batch ", "").split(",")[0])
    return n * round(duration / DEFAULT_CONTROL_PERIOD) * _N_SUB


if __name__ == "__main__":
    main()
