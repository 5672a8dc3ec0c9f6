"""Gymnasium environment steps per second against `simulate`'s control periods per second,
and the native vector environment against Gymnasium's SyncVectorEnv of single ones.

Both run the same loop (`simulate` to the end, the environment one `Episode` period at a
time) with the same stiff position PID on the paper trajectory;
the environment additionally builds the observation vector, the reward, the info and the
Gymnasium checks of each step, and installs its motor callback per step (so that several
environments can be stepped in turn). Goal: the environment within 1.5x of `simulate`
per control period. Then member steps per second of `MarylandTrackingVectorEnv` (one
batch for the physics, on 1 and 2 threads) against `SyncVectorEnv` over as many single
environments, each member driven by its own PID, in alternation within one run.
Usage: python benchmarks/env_rate.py [--repeats N] [--duration S] [--members N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import numpy as np

import maryland_mj.env as menv
from maryland_mj import simulate
from maryland_mj.controllers import PID
from maryland_mj.vector_env import MarylandTrackingVectorEnv

STIFF = {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"}


def env_rate(duration: float) -> float:
    """Environment steps per second over one episode (time in `step` only)."""
    env = gymnasium.make(menv.ENV_ID, trajectory="paper", duration=duration)
    u = env.unwrapped
    env.reset(seed=0)
    pid = PID(**STIFF)
    pid.reset(u.settings.control_period, u.v_max)
    steps, spent = 0, 0.0
    while True:
        action = pid.update(u.observation)
        start = time.perf_counter()
        *_, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - start
        steps += 1
        if terminated or truncated:
            return steps / spent


def vector_rate(make, duration: float, members: int) -> float:
    """Member steps per second of a vector environment over one episode of each member
    (time in `step` only; every member's episode has the same length)."""
    vec = make(duration, members)
    singles = [e.unwrapped for e in vec.envs]
    vec.reset(seed=0)
    pids = [PID(**STIFF) for _ in singles]
    for pid, u in zip(pids, singles, strict=True):
        pid.reset(u.settings.control_period, u.v_max)
    steps, spent = 0, 0.0
    while True:
        actions = np.stack([p.update(u.observation) for p, u in zip(pids, singles, strict=True)])
        start = time.perf_counter()
        *_, terminated, truncated, _ = vec.step(actions)
        spent += time.perf_counter() - start
        steps += members
        if (terminated | truncated).any():
            vec.close()
            return steps / spent


VECTORS = {
    "SyncVectorEnv of single environments": lambda d, n: gymnasium.make_vec(
        menv.ENV_ID, num_envs=n, vectorization_mode="sync", trajectory="paper", duration=d
    ),
    "MarylandTrackingVectorEnv, 1 thread": lambda d, n: MarylandTrackingVectorEnv(
        n, "paper", duration=d, threads=1
    ),
    "MarylandTrackingVectorEnv, 2 threads": lambda d, n: MarylandTrackingVectorEnv(
        n, "paper", duration=d, threads=2
    ),
}


def simulate_rate(duration: float) -> float:
    """Control periods per second of `simulate` (its own wall time)."""
    result = simulate(PID(**STIFF), "paper", duration=duration)
    return result.t.size / result.wall_time_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--members", type=int, default=32, help="vector environment size")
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
    duration = min(args.duration, 1.0)  # per member: the vector runs N episodes at once
    rounds = [
        {name: vector_rate(make, duration, args.members) for name, make in VECTORS.items()}
        for _ in range(args.repeats)
    ]
    sync = "SyncVectorEnv of single environments"
    print(f"vector environments, {args.members} members, {duration:g} s episodes:")
    for name in VECTORS:
        best = max(r[name] for r in rounds)
        ratio = statistics.median(r[name] / r[sync] for r in rounds)
        print(f"  {name}: {best:,.0f} member steps/s (best), {ratio:.2f} x SyncVectorEnv (median)")


if __name__ == "__main__":
    main()
