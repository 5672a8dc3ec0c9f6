"""Linear active disturbance rejection control (ADRC): an extended state observer and PD.

Each motor is taken as θ̈ = b0 V + f, where f — gravity, the other limbs' coupling, back
EMF, friction, a load — is the "total disturbance". A third-order extended state observer
(ESO) estimates z = (θ, θ̇, f) from the measured angle and the applied voltage:
ż = A z + B b0 V + L (θ − z1), A the chain of integrators, L = (3ω_o, 3ω_o², ω_o³) (all
observer poles at −ω_o, Gao's bandwidth parametrisation). The control law cancels f and
places the tracking error's poles at −ω_c:
V = (θ̈_d + 2ω_c (θ̇_d − z2) + ω_c² (θ_d − z1) − z3) / b0. The observer is discretised
exactly (zero-order hold of V and θ over a control period, SciPy's `cont2discrete`); the
voltage it is fed is the one the amplifier applies (clipped to ±v_max).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from .base import Controller, Observation, SearchSpace, check_number

__all__ = ["ADRC", "eso_matrices"]


def eso_matrices(omega_o: float, b0: float, period: float) -> tuple[NDArray, NDArray]:
    """The discrete ESO z⁺ = Φ z + Γ (V, θ) of one motor (module docstring).

    Parameters
    ----------
    omega_o : float
        Observer bandwidth ω_o (rad/s): the triple pole at −ω_o.
    b0 : float
        Input gain b0 (rad/s² per V).
    period : float
        Sample period (s).

    Returns
    -------
    phi : ndarray, shape (3, 3)
    gamma : ndarray, shape (3, 2)
        Columns: the applied voltage (V), the measured angle (rad).
    """
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    gain = np.array([3 * omega_o, 3 * omega_o**2, omega_o**3])
    a_obs = a - np.outer(gain, [1.0, 0.0, 0.0])
    b_obs = np.column_stack([[0.0, b0, 0.0], gain])
    import scipy.signal  # loaded when first used: 2 s at the command line's start

    phi, gamma, *_ = scipy.signal.cont2discrete(
        (a_obs, b_obs, np.eye(3), np.zeros((3, 2))), period, method="zoh"
    )
    return phi, gamma


class ADRC(Controller):
    """Linear ADRC per motor: a 3rd-order ESO and PD with disturbance cancellation.

    Parameters
    ----------
    omega_c : float
        Closed-loop (controller) bandwidth ω_c (rad/s).
    omega_o : float
        Observer bandwidth ω_o (rad/s), usually 3–10 ω_c.
    b0 : float
        The model's input gain (rad/s² per V). Default 8: Kt/(Ra J) with J the rotor
        and the input link alone (8.8 for the nominal plant); with the whole mechanism's
        joint-space inertia at home (the oracle's, platform and legs included:
        ``maryland-bench plant`` prints it) it is 3.13 on every joint, so the default
        overestimates the gain 2.6×, which a linear ADRC tolerates (the observer takes
        the rest as disturbance). `search_space` tunes it.

    Raises
    ------
    ValueError
        A bandwidth or gain that is not a finite number > 0.
    """

    name = "adrc"

    search_space: ClassVar[SearchSpace] = {
        "omega_c": ("log", 1.0, 1e3),
        "omega_o": ("log", 1.0, 1e4),
        "b0": ("log", 0.5, 100.0),
    }

    def __init__(self, omega_c: float = 40.0, omega_o: float = 200.0, b0: float = 8.0) -> None:
        for key, value in (("omega_c", omega_c), ("omega_o", omega_o), ("b0", b0)):
            if check_number("ADRC", key, value) <= 0:
                raise ValueError(f"ADRC {key} must be > 0, got {value!r}")
        self.omega_c, self.omega_o, self.b0 = float(omega_c), float(omega_o), float(b0)

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        self._phi, self._gamma = eso_matrices(self.omega_o, self.b0, control_period)
        self._z = None  # started at the first measurement, at rest
        self._applied = np.zeros(3)

    @property
    def state(self) -> NDArray[np.float64]:
        """The observer's estimate (θ, θ̇, f) per motor, shape (3, 3): rows are motors."""
        return np.zeros((3, 3)) if self._z is None else self._z.copy()

    def update(self, obs: Observation) -> NDArray[np.float64]:
        if self._z is None:
            self._z = np.column_stack([obs.theta, np.zeros(3), np.zeros(3)])
        else:  # the estimate moves on with last period's voltage and this measurement
            inputs = np.column_stack([self._applied, obs.theta])
            self._z = self._z @ self._phi.T + inputs @ self._gamma.T
        z1, z2, z3 = self._z.T
        wc = self.omega_c
        u = obs.alpha_des + 2 * wc * (obs.omega_des - z2) + wc**2 * (obs.theta_des - z1) - z3
        u = u / self.b0
        self._applied = np.clip(u, -self.v_max, self.v_max)
        return u
