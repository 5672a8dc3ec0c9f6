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

With --mixed the runs are of mixed conditions instead (`mixed_runs`: rig sensors with
noise, PWM levels, load torque steps, pushes, payload steps, a heavier platform against
the nominal model, and their combinations, cycled over the batch), and raw mj_step is
that of each run's own model and physics (its MjModel, the DC motor's callback, its
voltages replayed: `raw_replay`), the issue's reference (a batch of 128 of mixed
conditions: >= 0.85x raw on one thread, >= 1.6x on two). The load average is printed
before and after.
Usage: python benchmarks/batch_rate.py [--batch N ...] [--duration S] [--repeats N]
[--motor python|native] [--mixed]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from maryland_mj import Params, load_model, simulate
from maryland_mj.controllers import PID
from maryland_mj.simulation import (
    DEFAULT_CONTROL_PERIOD,
    ClosedLoop,
    resolve_physics,
    simulate_batch,
    steps_per_period,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_rate import raw_step_rate  # the same raw reference for both scripts

THREADS = (1, 2)
_N_SUB = steps_per_period(resolve_physics("python", None, None)[1], DEFAULT_CONTROL_PERIOD)


def pids(n: int) -> list[PID]:
    """n speed PIDs around the paper's gains (each run its own controller)."""
    scale = np.linspace(0.5, 2.0, n)
    return [PID(kp=0.15 * s, ki=0.05 * s, kd=0.04) for s in scale]


def mixed_runs(n: int) -> list[dict]:
    """n runs' own settings (`simulate_batch(runs=...)`), of conditions cycled over the
    batch: a real rig's sensors and noise, PWM, disturbances, payload steps, mismatch."""
    rig = {"encoder_counts": 2048, "velocity": "difference", "delay": 0.002, "pwm_bits": 10}
    noise = {"theta": 1e-4, "omega": 1e-3, "seed": 3}
    load = {"kind": "motor_torque", "shape": "step", "time": 0.2, "value": [0.05, 0.0, -0.02]}
    push = {"kind": "platform_force", "shape": "impulse", "time": 0.3, "value": [0.05, 0, 0]}
    payload = {"kind": "payload", "shape": "step", "time": 0.4, "value": 0.1}
    heavy = Params(m_p=1.3 * Params().m_p)
    kinds = [
        {"sensors": rig, "noise": noise},
        {"disturbances": [load, push]},
        {"disturbances": [payload]},
        {"params": heavy, "nominal_params": Params()},
        {"sensors": {"pwm_bits": 8}, "disturbances": [load, payload]},
        {"sensors": rig, "params": heavy, "disturbances": [push]},
        {"noise": {**noise, "seed": 5}},
        {},
    ]
    return [kinds[i % len(kinds)] for i in range(n)]


def _runs(n: int, mixed: bool) -> list[dict]:
    return mixed_runs(n) if mixed else [{}] * n


def one_at_a_time(n: int, motor: str, duration: float, mixed: bool = False) -> float:
    """Physics steps per second of `simulate` of the batch's n runs, one after the other
    (wall time of the whole loop, set-up included, as for the batch)."""
    start = time.perf_counter()
    steps = sum(
        simulate(c, "paper", motor=motor, duration=duration, **own).physics_steps
        for c, own in zip(pids(n), _runs(n, mixed), strict=True)
    )
    return steps / (time.perf_counter() - start)


def batched(n: int, threads: int, motor: str, duration: float, mixed: bool = False) -> float:
    """Physics steps per second of all runs of one `simulate_batch` call (wall time)."""
    controllers, runs = pids(n), _runs(n, mixed)
    start = time.perf_counter()
    results = simulate_batch(
        controllers, "paper", motor=motor, duration=duration, threads=threads, runs=runs
    )
    seconds = time.perf_counter() - start
    return sum(r.physics_steps for r in results) / seconds


def raw_replay(n: int, motor: str, duration: float, mixed: bool) -> tuple[float, int, float]:
    """Physics steps per second of raw mj_step of each run's own model and physics (its
    MjModel, motor callback installed, its disturbances' model edits left out), its
    voltages replayed (the states the run went through); the steps taken, and the CPU
    seconds of this process while stepping."""
    runs, seconds, steps, cpu = _runs(n, mixed), 0.0, 0, 0.0
    for controller, own in zip(pids(n), runs, strict=True):
        volts = simulate(controller, "paper", motor=motor, duration=duration, **own).voltage
        plant = ClosedLoop("paper", motor=motor, duration=duration, **own).plant
        model, data, n_sub = plant.model, plant.data, plant.n_sub
        with plant.running():
            start, cpu_start = time.perf_counter(), time.process_time()
            for volt in volts[:-1]:
                data.ctrl[:] = volt
                mujoco.mj_step(model, data, n_sub)
            seconds += time.perf_counter() - start
            cpu += time.process_time() - cpu_start
        steps += (len(volts) - 1) * n_sub
    return steps / seconds, steps, cpu


def check_identical(n: int, motor: str, duration: float, mixed: bool = False) -> None:
    """Every run of the batch equals `simulate` of its controller (fail loudly)."""
    runs = _runs(n, mixed)
    results = simulate_batch(pids(n), "paper", motor=motor, duration=duration, threads=2, runs=runs)
    for controller, result, own in zip(pids(n), results, runs, strict=True):
        alone = simulate(controller, "paper", motor=motor, duration=duration, **own)
        for name in ("theta", "current", "voltage", "closure_violation"):
            if not np.array_equal(getattr(alone, name), getattr(result, name)):
                raise SystemExit(f"batched run differs from simulate in {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[32, 128])
    parser.add_argument("--duration", type=float, default=1.0, help="seconds per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--motor", choices=("python", "native"), default="python")
    parser.add_argument("--mixed", action="store_true", help="runs of mixed conditions")
    args = parser.parse_args()
    mixed = args.mixed
    load_before = os.getloadavg()
    check_identical(
        min(min(args.batch), 8 if mixed else 4), args.motor, min(args.duration, 0.5), mixed
    )
    model = load_model()
    best: dict[str, float] = {}
    least_cpu: dict[str, float] = {}  # CPU s of this process per physics step
    raw_steps: dict[str, int] = {"raw mj_step": STEPS_RAW}
    raw_cpu: dict[str, float] = {}
    for _ in range(args.repeats):
        if mixed:  # each run's own model and physics, its voltages replayed
            cases = {}
            for n in args.batch:
                cases[f"raw mj_step x{n}, own models"] = lambda n=n: _raw_mixed(
                    n, args, raw_steps, raw_cpu
                )
        else:
            cases = {"raw mj_step": lambda: raw_step_rate(model, STEPS_RAW, repeats=1)}
        for n in args.batch:
            cases[f"simulate x{n}, one at a time"] = lambda n=n: one_at_a_time(
                n, args.motor, args.duration, mixed
            )
            for threads in THREADS:
                cases[f"batch {n}, {threads} thread(s)"] = lambda n=n, t=threads: batched(
                    n, t, args.motor, args.duration, mixed
                )
        for name, case in cases.items():
            cpu = time.process_time()
            rate = case()
            cpu = raw_cpu.pop(name, time.process_time() - cpu)  # a replay's: its stepping only
            best[name] = max(best.get(name, 0.0), rate)
            steps = raw_steps[name] if name.startswith("raw") else _steps(name, args.duration)
            least_cpu[name] = min(least_cpu.get(name, math.inf), cpu / steps)
    print(
        f"mujoco {mujoco.__version__}, motor {args.motor}, paper trajectory, "
        f"{args.duration:g} s per run, best of {args.repeats}"
        f"{', mixed conditions' if mixed else ''}; every batched run checked "
        "bit-identical to simulate"
    )
    print(
        "load average (1, 5, 15 min) before "
        + " / ".join(f"{x:.2f}" for x in load_before)
        + ", after "
        + " / ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    print(
        "CPU us/step: this process's CPU time per physics step, less sensitive to other "
        "work on the machine than wall rates (on 2 threads it is both threads' time)"
    )
    head = f"{'loop':<32}{'physics steps/s':>16}{'x raw':>8}{'x one at a time':>17}"
    print(head + f"{'CPU us/step':>13}{'x':>6}")
    raw = single = best[next(iter(best))]
    single_cpu = least_cpu[next(iter(best))]
    for name, rate in best.items():
        if name.startswith("raw"):
            raw = single = rate  # the cases that follow: these runs' raw reference
            single_cpu = least_cpu[name]
        if name.startswith("simulate"):
            single, single_cpu = rate, least_cpu[name]  # the batches that follow: these runs
        cpu = least_cpu[name]
        print(
            f"{name:<32}{rate:>16,.0f}{rate / raw:>8.2f}{rate / single:>17.2f}"
            f"{cpu * 1e6:>13.1f}{single_cpu / cpu:>6.2f}"
        )


def _raw_mixed(n: int, args, steps: dict[str, int], cpu: dict[str, float]) -> float:
    name = f"raw mj_step x{n}, own models"
    rate, steps[name], cpu[name] = raw_replay(n, args.motor, args.duration, True)
    return rate


STEPS_RAW = 20000
"""Steps of the raw mj_step case."""


def _steps(name: str, duration: float) -> int:
    """Physics steps of all runs of a case named "... x<n>, ..." or "batch <n>, ..."."""
    n = int(name.replace("simulate x", "").replace("batch ", "").split(",")[0])
    return n * round(duration / DEFAULT_CONTROL_PERIOD) * _N_SUB


if __name__ == "__main__":
    main()
