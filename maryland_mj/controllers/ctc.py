"""Computed-torque control: the closed chain's inverse dynamics, through the motor, plus PD.

At each control instant the commanded joint acceleration is
θ̈_c = θ̈_d + KD (θ̇_d − θ̇) + KP (θ_d − θ), and the voltage is the one that, in steady
electrics, makes the motors produce the torque the manipulator needs for (θ, θ̇, θ̈_c):
V = Ra/Kt · (M(θ) θ̈_c + h(θ, θ̇)) + Kv θ̇, with M and h of the Lagrangian model (load and
rotor). With an exact model the error obeys ë + KD ė + KP e = 0 per joint.

The model is given to the controller as a function (`JointModel`): this package never
imports the plant or MuJoCo, and `maryland_mj.bench.registry` builds the function from the
project's Lagrangian oracle (`maryland_mj.physics.dynamics.joint_space_voltage`) for the
nominal parameters. Evaluating it costs about 1 ms of Python, so it is re-evaluated every
`model_period` (as industrial computed-torque drives update their dynamics slower than
the servo loop); the PD law and θ̈_d act every period.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from .base import Controller, Observation, SearchSpace, check_number

__all__ = ["ComputedTorque", "JointModel"]

JointModel = Callable[
    [NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]
]
"""(θ (rad), θ̇ (rad/s)), shape (3,) each → (inertia (3, 3) in V·s²/rad, bias (3,) in V):
the voltage V = inertia @ θ̈ + bias drives the joint motion θ̈ in steady electrics."""


class ComputedTorque(Controller):
    """Computed-torque control with PD on the joint position error (module docstring).

    Parameters
    ----------
    kp : float
        Stiffness of the error dynamics KP (1/s²): ω_n² of ë + KD ė + KP e = 0.
    kd : float
        Damping of the error dynamics KD (1/s): 2 ζ ω_n.
    model_period : float
        How often the model is re-evaluated (s); rounded to whole control periods, at
        least one.
    model : callable
        The `JointModel` (required; the registry's ``ctc`` preset passes the oracle's).

    Raises
    ------
    ValueError
        A gain that is negative or not finite, a model period <= 0, no model.
    """

    name = "ctc"

    # KP from a 1 rad/s to a 300 rad/s error bandwidth, KD from a tenth of to ten times
    # the critical damping of those.
    # Up to KP 1e7 1/s², KD 1e5 1/s: tuned by the suite score, KD ended at the former bound
    # 1e3 (with KP 6.9e4); the sampled loop bounds them long before these.
    search_space: ClassVar[SearchSpace] = {"kp": ("log", 1.0, 1e7), "kd": ("log", 0.1, 1e5)}

    def __init__(
        self,
        kp: float = 900.0,
        kd: float = 60.0,
        *,
        model_period: float = 0.005,
        model: JointModel | None = None,
    ) -> None:
        self.kp = check_number("ComputedTorque", "kp", kp, low=0.0)
        self.kd = check_number("ComputedTorque", "kd", kd, low=0.0)
        self.model_period = check_number("ComputedTorque", "model_period", model_period)
        if self.model_period <= 0:
            raise ValueError(f"ComputedTorque model_period must be > 0 s, got {model_period!r}")
        if model is None or not callable(model):
            raise ValueError("ComputedTorque needs a model: the `ctc` preset gives the oracle's")
        self.model = model

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        self._every = max(1, round(self.model_period / control_period))
        self._count = 0
        self._inertia = self._bias = None

    def update(self, obs: Observation) -> NDArray[np.float64]:
        if self._count % self._every == 0:
            self._inertia, self._bias = self.model(obs.theta, obs.omega)
        self._count += 1
        alpha = (
            obs.alpha_des
            + self.kd * (obs.omega_des - obs.omega)
            + self.kp * (obs.theta_des - obs.theta)
        )
        return self._inertia @ alpha + self._bias
