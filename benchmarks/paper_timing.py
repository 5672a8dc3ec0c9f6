"""Wall time of `maryland-bench paper` against raw mj_step of the same runs.

Runs the command in-process (its own timing split is printed), then replays each
MuJoCo run's recorded voltages through bare `mj_step` — the same model, the same
states, the run's (compiled) Python motor callback installed (it is the plant), no
controller, no recording — and reports the command's total against that raw stepping
time. Goal: the whole command (figures included) at most 2x the raw stepping time.
Usage: python benchmarks/paper_timing.py [--duration S]
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time

import mujoco
import numpy as np

from maryland_mj import cli, load_model
from maryland_mj.bench.runs import paper_runs, run_all
from maryland_mj.physics.actuator import CALLBACK_MOTORS
from maryland_mj.physics.layout import state_from_platform
from maryland_mj.physics.motor_callbacks import python_motor_callbacks
from maryland_mj.simulation import RunSettings


def replay(result, repeats: int = 3, motor: str | None = None) -> float:
    """Seconds of bare mj_step replaying a MuJoCo run's voltages (best of `repeats`).

    The same model, physics, initial state and controls as the run: the same states, step
    by step, with the run's motor (or `motor`, one of `simulation.MOTORS`).
    """
    motor = result.motor if motor is None else motor
    # The run's integrator, but for a <dcmotor> asked to replay an RK4 run (it refuses
    # RK4: its own default then, at the run's step).
    integrator = None if motor == "native" and result.integrator == "RK4" else result.integrator
    model = load_model(result.params, motor=motor, timestep=result.dt, integrator=integrator)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # as the runner
    data = mujoco.MjData(model)
    n_sub = round(result.control_period / result.dt)
    qpos, _, _ = state_from_platform(model, result.platform_des[0])
    best = np.inf
    volts = list(result.voltage[:-1])
    hook = contextlib.nullcontext()
    if motor in CALLBACK_MOTORS:
        compiled = CALLBACK_MOTORS[motor]
        hook = python_motor_callbacks(model, data, result.params.motor, compiled=compiled)
    with hook:
        for _ in range(repeats):
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            start = time.perf_counter()
            for v in volts:
                data.ctrl[:] = v
                mujoco.mj_step(model, data, n_sub)
            best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="s per run (default 15)")
    args = parser.parse_args()
    shorter = [] if args.duration is None else ["--duration", str(args.duration)]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        cli.main(["paper", "--out", out, "--quiet", *shorter])
        total = time.perf_counter() - start
    runs = paper_runs(RunSettings(duration=args.duration))
    records = run_all([c for c in runs if c.settings.mujoco], jobs=1, progress=False)
    raw = sum(replay(r.result) for r in records)
    steps = sum(r.result.physics_steps for r in records)
    sim = sum(r.wall_time_s for r in records)
    print(f"raw mj_step replay of the {len(records)} MuJoCo runs: {raw:.2f} s ({steps:,} steps)")
    print(
        f"the same runs in the closed-loop runner, one process: {sim:.2f} s ({sim / raw:.2f} x raw)"
    )
    print(
        f"maryland-bench paper, whole command in-process: {total:.2f} s = {total / raw:.2f} x raw "
        "(goal <= 2)"
    )


if __name__ == "__main__":
    main()
