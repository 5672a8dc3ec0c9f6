"""Raw `mj_step` rate of the manipulator model (steps per second of wall time).

Holds the model at home with the oracle's torques and steps it in a tight loop,
best of several repeats. Usage: python benchmarks/step_rate.py [--steps N] [--variant V]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from maryland_mj import load_model
from maryland_mj.physics.dynamics import inverse_dynamics
from maryland_mj.physics.layout import model_params
from maryland_mj.physics.model import VARIANTS


def raw_step_rate(model: mujoco.MjModel, steps: int = 20000, repeats: int = 3) -> float:
    """Best-of-`repeats` rate of `steps` bare mj_step calls (steps/s)."""
    data = mujoco.MjData(model)
    params = model_params(model)
    best = float("inf")
    for _ in range(repeats):
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        data.ctrl[:] = inverse_dynamics(np.array(params.home), np.zeros(3), np.zeros(3), params)
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - start)
    return steps / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--variant", choices=sorted(VARIANTS), default="lumped")
    args = parser.parse_args()
    model = load_model(variant=args.variant)
    rate = raw_step_rate(model, args.steps)
    print(f"mujoco {mujoco.__version__}, variant {args.variant}, nv={model.nv}, neq={model.neq}")
    print(f"raw mj_step: {rate:,.0f} steps/s ({rate * model.opt.timestep:.1f}x real time)")


if __name__ == "__main__":
    main()
