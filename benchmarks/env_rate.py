"""Gymnasium environment steps per second against `simulate`'s control periods per second.

Both drive the same `ClosedLoop` with the same stiff position PID on the paper trajectory;
the environment additionally builds the observation vector, the reward, the info and the
Gymnasium checks of each step, and installs its motor callback per step (so that several
environments can be stepped in turn). Goal: the environment within 1.5x of `simulate`
per control period. Usage: python benchmarks/env_rate.py [--repeats N] [--duration S]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium

import maryland_mj.env as menv
from maryland_mj import simulate
from maryland_mj.controllers import PID

STIFF = {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"}


def env_rate(duration: float) -> float:
    """Environment steps per second over one episode (time in `step` only)."""
    env = gymnasium.make(menv.ENV_ID, trajectory="paper", duration=duration)
    u = env.unwrapped
    env.reset(seed=0)
    pid = PID(**STIFF)
    pid.reset(u.settings["control_period"], u.v_max)
    steps, spent = 0, 0.0
    while True:
        action = pid.update(u.observation)
        start = time.perf_counter()
        *_, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - start
        steps += 1
        if terminated or truncated:
            return steps / spent


def simulate_rate(duration: float) -> float:
    """Control periods per second of `simulate` (its own wall time)."""
    result = simulate(PID(**STIFF), "paper", duration=duration)
    return result.t.size / result.wall_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=5.0)
    args = parser.parse_args()
    # Alternate the two, so that a change of the machine's load hits both alike.
    pairs = [(simulate_rate(args.duration), env_rate(args.duration)) for _ in range(args.repeats)]
    sim, env = (max(rates) for rates in zip(*pairs, strict=True))
    ratio = statistics.median(s / e for s, e in pairs)
    print(f"simulate: {sim:,.0f} control periods/s (stiff PID, paper trajectory; best run)")
    print(f"environment: {env:,.0f} steps/s, the controller's update outside the timing")
    print(
        f"simulate / environment per control period: {ratio:.2f} x "
        f"(median of {args.repeats} back-to-back pairs; goal <= 1.5)"
    )


if __name__ == "__main__":
    main()
