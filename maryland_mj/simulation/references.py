"""The desired motion and what it asks of the motors, at the control instants."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..physics.dynamics import lagrangian
from ..physics.params import Params
from ..physics.trajectories import Trajectory

__all__ = ["Reference", "reference"]


@dataclass(frozen=True)
class Reference:
    """The desired motion and what it asks of the motors, at the control instants."""

    t: NDArray[np.float64]
    p: NDArray[np.float64]
    theta: NDArray[np.float64]
    omega: NDArray[np.float64]
    alpha: NDArray[np.float64]
    torque_des: NDArray[np.float64]
    voltage_ff: NDArray[np.float64]


def reference(traj: Trajectory, t: NDArray, params: Params) -> Reference:
    """The trajectory at the instants `t` (s): platform path, the oracle's joint motion,
    the desired motor torque (N·m) and feed-forward voltage (V) for the parameters `params`."""
    p, v, a = traj(t)
    oracle = lagrangian(p, v, a, params)  # the joint motion comes with it
    motor = params.motor
    torque_des = oracle.torque + motor.jm * oracle.theta_ddot + motor.bm * oracle.theta_dot
    voltage_ff = motor.ra * torque_des / motor.kt + motor.kv * oracle.theta_dot
    return Reference(
        t, p, oracle.theta, oracle.theta_dot, oracle.theta_ddot, torque_des, voltage_ff
    )
