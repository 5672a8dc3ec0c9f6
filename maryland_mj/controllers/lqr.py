"""Discrete-time LQR tracking: error-state feedback, feed-forward voltage, integral action.

The controller is given a linear joint-space model of the plant as two matrices,
ẋ = A x + B V with x = (θ, θ̇) (rad, rad/s; limbs 1, 2, 3) and V the three motor
voltages (V) — `maryland_mj.bench.registry` builds it from the project's oracle; this
package never imports the plant or MuJoCo. At `reset` the model is sampled with a
zero-order hold at the control period Ts (python-control's `sample_system`) and
augmented with the integral of the angle error, q⁺ = q + Ts (θ_d − θ) (rad·s);
python-control's `dlqr` (its ``integral_action``) returns the gain K (3 × 9) minimising

    J = Σ_k  q_angle |θ̃_k|² + q_speed |θ̃̇_k|² + q_integral |q_k|² + r |δV_k|²

for the deviations θ̃ = θ_d − θ, θ̃̇ = θ̇_d − θ̇ from the reference and δV = V − V_ff from
its feed-forward voltage. The law is

    V = V_ff + K (θ_d − θ, θ̇_d − θ̇, q),

clipped to ±v_max. The reference's voltage V_ff (`Observation.voltage_ff`) carries the
nonlinear dynamics of the desired motion; the feedback corrects the deviations about it
with the model linearised at one pose, and the integral removes the steady error a
constant load leaves (what the model or the feed-forward misses). Anti-windup: while any
voltage is clipped, the integrals hold their values (conditional integration).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .base import Controller, Observation, SearchSpace, check_number

if TYPE_CHECKING:  # python-control loads when first used (it imports SciPy's signal)
    import control

__all__ = ["LQR", "lqr_gain"]

_NX = 6  # (θ, θ̇) of three joints
_NU = 3  # three voltages


def _model_matrices(a: ArrayLike, b: ArrayLike) -> tuple[NDArray, NDArray]:
    """(A, B) as float arrays of shapes (6, 6), (6, 3), finite; ValueError otherwise."""
    try:
        a = np.array(a, dtype=float)
        b = np.array(b, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("LQR model must be two numeric matrices (A, B)") from None
    if a.shape != (_NX, _NX) or b.shape != (_NX, _NU):
        raise ValueError(
            f"LQR model must be A (6, 6) and B (6, 3) on x = (θ, θ̇), got {a.shape}, {b.shape}"
        )
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("LQR model matrices must be finite")
    return a, b


def lqr_gain(
    a: ArrayLike,
    b: ArrayLike,
    period: float,
    q_angle: float,
    q_speed: float,
    q_integral: float,
    r: float = 1.0,
) -> tuple[NDArray, NDArray, NDArray, control.StateSpace]:
    """The discrete LQR gain with integral action of a continuous joint model (module docstring).

    Parameters
    ----------
    a : array_like, shape (6, 6)
        State matrix A of ẋ = A x + B V, x = (θ (rad), θ̇ (rad/s)) (1/s, 1/s²).
    b : array_like, shape (6, 3)
        Input matrix B (rad/s² per V in its lower rows).
    period : float
        Sample period Ts (s): the model is sampled with a zero-order hold of V.
    q_angle : float
        Weight of the angle deviation (V²/rad²), the same for every joint.
    q_speed : float
        Weight of the speed deviation (V²·s²/rad²).
    q_integral : float
        Weight of the angle error's integral (V²/(rad·s)²).
    r : float
        Weight of the voltage deviation (1, on V²).

    Returns
    -------
    gain : ndarray, shape (3, 9)
        K: V = V_ff + K (θ_d − θ, θ̇_d − θ̇, q); columns in V/rad, V·s/rad, V/(rad·s).
    riccati : ndarray, shape (9, 9)
        S, the solution of the discrete algebraic Riccati equation.
    poles : ndarray, shape (9,)
        Eigenvalues of the closed loop's state matrix (discrete, |z| < 1 when stable).
    plant : control.StateSpace
        The sampled model (Φ, Γ) at Ts, states x, the augmentation not included.

    Raises
    ------
    ValueError
        Matrices of the wrong shape or not finite, a weight that is negative (r, q_angle
        and q_integral must be > 0), a period <= 0, or a model the LQR cannot stabilise.
    """
    a, b = _model_matrices(a, b)
    period = check_number("LQR", "period", period)
    if period <= 0:
        raise ValueError(f"LQR period must be > 0 s, got {period!r}")
    import control

    plant = control.sample_system(control.ss(a, b, np.eye(_NX), np.zeros((_NX, _NU))), period)
    q = np.diag(np.repeat([q_angle, q_speed, q_integral], 3))
    # The integrators' input: Ts·θ̃ (rad·s per period), the rows of θ in x.
    integral = period * np.eye(3, _NX)
    try:
        gain, riccati, poles = control.dlqr(plant, q, r * np.eye(_NU), integral_action=integral)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise ValueError(
            f"LQR: no stabilising gain for this model and these weights: {exc}"
        ) from None
    return np.asarray(gain), np.asarray(riccati), np.asarray(poles), plant


class LQR(Controller):
    """Discrete LQR tracking with integral action on a linear joint model (module docstring).

    Parameters
    ----------
    q_angle : float
        Weight of the angle deviation θ_d − θ (V²/rad², per joint); > 0.
    q_speed : float
        Weight of the speed deviation θ̇_d − θ̇ (V²·s²/rad²); >= 0.
    q_integral : float
        Weight of the integral of the angle error (V²/(rad·s)²); > 0.
    r : float
        Weight of the voltage deviation from the feed-forward (on V², so 1 reads the
        other weights as "volts worth" of their deviations); > 0. Scaling every weight
        by one factor leaves the gain unchanged: the search space fixes r and varies
        the other three.
    model : tuple of array_like
        (A (6, 6), B (6, 3)), or {"a": A, "b": B} as `describe` records it: the
        continuous model ẋ = A x + B V on x = (θ, θ̇) (required;
        the registry's ``lqr`` preset passes the oracle's, linearised at home).

    Raises
    ------
    ValueError
        A weight out of range or not finite, no model or a malformed one; at `reset`, a
        model the LQR cannot stabilise at that control period.
    """

    name = "lqr"

    # r stays 1 (a common factor of all weights leaves K unchanged). Each gain is of the
    # order of its weight's square root until the sampled loop's limit (about 1e5 V/rad at
    # 1 ms, reached near the upper bounds); the defaults (3e5, 30, 1e7) sit at least 1.5
    # decades from every bound. The upper bounds are 4 decades above what the torque cost
    # needed: tuned by the suite score all three weights ended at the former ones (1e7,
    # 1e4, 1e9).
    search_space: ClassVar[SearchSpace] = {
        "q_angle": ("log", 10.0, 1e11),
        "q_speed": ("log", 0.01, 1e8),
        "q_integral": ("log", 10.0, 1e13),
    }

    def __init__(
        self,
        q_angle: float = 3e5,
        q_speed: float = 30.0,
        q_integral: float = 1e7,
        r: float = 1.0,
        *,
        model: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> None:
        weights = {"q_angle": q_angle, "q_speed": q_speed, "q_integral": q_integral, "r": r}
        for key, value in weights.items():
            weights[key] = check_number("LQR", key, value, low=0.0)
        for key in ("q_angle", "q_integral", "r"):  # q_speed may be 0
            if weights[key] <= 0:
                raise ValueError(f"LQR {key} must be > 0, got {weights[key]!r}")
        self.q_angle, self.q_speed = weights["q_angle"], weights["q_speed"]
        self.q_integral, self.r = weights["q_integral"], weights["r"]
        if model is None:
            raise ValueError("LQR needs a model (A, B): the `lqr` preset gives the oracle's")
        if isinstance(model, Mapping) and set(model) == {"a", "b"}:
            model = (model["a"], model["b"])  # as `describe` records it
        try:
            a, b = model
        except (TypeError, ValueError):
            raise ValueError("LQR model must be a pair (A, B) of matrices") from None
        self._a, self._b = _model_matrices(a, b)

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        self._gain, self._riccati, self._poles, _ = lqr_gain(
            self._a,
            self._b,
            control_period,
            self.q_angle,
            self.q_speed,
            self.q_integral,
            self.r,
        )
        self._xi = np.zeros(9)  # (θ_d − θ, θ̇_d − θ̇, q)

    @property
    def gain(self) -> NDArray[np.float64]:
        """K (3, 9) of the last `reset`: V = V_ff + K (θ_d − θ, θ̇_d − θ̇, q)."""
        return self._gain.copy()

    @property
    def poles(self) -> NDArray[np.complex128]:
        """The closed loop's discrete eigenvalues on the model, as `control.dlqr` gave them."""
        return self._poles.copy()

    @property
    def integral(self) -> NDArray[np.float64]:
        """q: the integral of θ_d − θ per joint (rad·s)."""
        return self._xi[6:].copy()

    def describe(self) -> dict:
        out = super().describe()
        out["model"] = {"a": self._a.tolist(), "b": self._b.tolist()}
        return out

    def update(self, obs: Observation) -> NDArray[np.float64]:
        xi = self._xi
        e = obs.theta_des - obs.theta
        xi[:3] = e
        xi[3:6] = obs.omega_des - obs.omega
        u = obs.voltage_ff + self._gain @ xi
        vmax = self.v_max
        if np.abs(u).max() <= vmax:  # integrate only while nothing is clipped
            xi[6:] += self.control_period * e
        return np.clip(u, -vmax, vmax)
