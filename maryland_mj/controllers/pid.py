"""Discrete PID (paper eq. 20): V = KP e + KI ∫e dt + KD de/dt, three joints at once."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from .base import SearchSpace, check_flag, check_number
from .linear import LinearController

__all__ = ["PID"]


class PID(LinearController):
    """Discrete PID (eq. 20) on the speed or position error, per joint, output in volts.

    Integral: backward Euler, I_k = I_{k−1} + KI Ts e_k. Derivative: backward
    difference, optionally low-passed: D_k = (Tf D_{k−1} + KD (e_k − e_{k−1}))/(Tf + Ts).
    Memories start at zero. All three joints share the gains.

    Parameters
    ----------
    kp : float
        Proportional gain (V per unit error: V·s/rad for the speed error, V/rad for
        the position error).
    ki : float
        Integral gain (V per unit error·s).
    kd : float
        Derivative gain (V per unit error/s).
    error : {"speed", "position"}
        e = θ̇_d − θ̇ (the paper's) or e = θ_d − θ.
    derivative_filter : float
        Time constant Tf of the derivative's low-pass (s); 0 for none.
    anti_windup : bool
        Clamping: while the output is beyond ±v_max and the error pushes it further,
        the integral holds.
    feedforward : bool
        Add the model-based voltage ``obs.voltage_ff`` (not in the paper).

    Raises
    ------
    ValueError
        A non-finite gain, a negative filter time constant, an unknown error signal, a
        flag that is not True or False.
    """

    name = "pid"

    # Wide enough not to bind for this plant: gains per unit error (rad/s or rad). The
    # position ki reaches 1e7: tuned by the suite score it went to 1e5 (the old bound).
    search_space: ClassVar[dict[str, SearchSpace]] = {
        "speed": {"kp": ("log", 1e-3, 1e3), "ki": ("log", 1e-3, 1e5), "kd": ("log", 1e-4, 1e2)},
        "position": {"kp": ("log", 1e-2, 1e5), "ki": ("log", 1e-2, 1e7), "kd": ("log", 1e-3, 1e3)},
    }

    def __init__(
        self,
        kp: float = 0.0,
        ki: float = 0.0,
        kd: float = 0.0,
        *,
        error: str = "speed",
        derivative_filter: float = 0.0,
        anti_windup: bool = True,
        feedforward: bool = False,
    ) -> None:
        super().__init__(error=error)
        self.kp, self.ki, self.kd = (
            check_number("PID", k, v) for k, v in zip("kp ki kd".split(), (kp, ki, kd), strict=True)
        )
        self.derivative_filter = check_number(
            "PID", "derivative_filter", derivative_filter, low=0.0
        )
        self.anti_windup = check_flag("PID", "anti_windup", anti_windup)
        self.feedforward = check_flag("PID", "feedforward", feedforward)

    def realisation(self, control_period: float) -> tuple[NDArray, NDArray, NDArray, float, int]:
        # State z_k = (I_{k−1}, e_{k−1}, D_{k−1}).
        ts, tf = control_period, self.derivative_filter
        keep, g, ki_ts = tf / (tf + ts), self.kd / (tf + ts), self.ki * ts
        a = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -g, keep]])
        b = np.array([ki_ts, 1.0, g])
        c = np.array([1.0, -g, keep])
        return a, b, c, self.kp + ki_ts + g, 0
