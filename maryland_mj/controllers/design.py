"""Model-based design of the paper's PI^λD^μ (Section IV-B, eqs. 22–28).

- `motor_transfer_function` — θ(s)/V(s) of the PMDC motor, eq. (22), or eq. (23)
  without the armature inductance, as a python-control `TransferFunction`;
- `first_order_motor` — (K_M, τ) of eq. (23), read off that transfer function;
- `bode_ideal_loop` — C(s) = k1 (k2 s + 1)/s^δ with k1 = 1/K_M, k2 = τ (eq. 26), so that
  C·G = 1/s^(1+δ) has the constant phase margin π − (1+δ)π/2 (eq. 27); expanded,
  C = k1 k2 s^(1−δ) + k1 s^(−δ): KD = τ/K_M, μ = 1 − δ, KI = 1/K_M, λ = δ;
- `fopid_frequency_response` / `loop_margins` — the exact fractional frequency response
  (jω)^α of a PI^λD^μ and the loop's margins via python-control's `frd` and
  `stability_margins`.

The motor constants come in as an argument (any object with ``ra, la, kt, kv, jm, bm``,
such as ``maryland_mj.MotorParams``): this package never imports the physics.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # python-control loads when first used (it imports SciPy's signal)
    import control

__all__ = [
    "bode_ideal_loop",
    "first_order_motor",
    "fopid_frequency_response",
    "loop_margins",
    "motor_transfer_function",
]


def motor_transfer_function(motor, inductance: bool = True) -> control.TransferFunction:
    """θ(s)/V(s) of the PMDC motor, eq. (22), or eq. (23) without the inductance.

    Built as python-control's feedback of the electrical part Kt/(La s + Ra) and the
    rotor 1/(Jm s + Bm) through the back-EMF Kv, then integrated:
    (22) Kt/(s[(La s + Ra)(Jm s + Bm) + Kv Kt]).

    Parameters
    ----------
    motor : object
        The motor constants as attributes ``ra`` (Ω), ``la`` (H), ``kt`` (N·m/A),
        ``kv`` (V·s/rad), ``jm`` (kg·m²), ``bm`` (N·m·s/rad), e.g. a
        ``maryland_mj.MotorParams``.
    inductance : bool
        False drops La (eq. 23).

    Returns
    -------
    control.TransferFunction
        rad/(V·s) in continuous time.
    """
    import control

    electrical = control.tf([motor.kt], [motor.la if inductance else 0.0, motor.ra])
    rotor = control.tf([1.0], [motor.jm, motor.bm])
    speed = control.feedback(electrical * rotor, motor.kv)
    return speed * control.tf([1.0], [1.0, 0.0])


def first_order_motor(motor) -> tuple[float, float]:
    """(K_M, τ) of eq. (23): K_M/(s(τ s + 1)) = Kt/(s(Ra Jm s + Ra Bm + Kv Kt)).

    Parameters
    ----------
    motor : object
        The motor constants, as for `motor_transfer_function`.

    Returns
    -------
    k_m : float
        Velocity gain (rad/(V·s)).
    tau : float
        Mechanical time constant (s).
    """
    g23 = motor_transfer_function(motor, inductance=False)
    num, den = np.ravel(g23.num[0][0]), np.ravel(g23.den[0][0])  # [Kt], [Ra Jm, Ra Bm + Kv Kt, 0]
    return float(num[-1] / den[-2]), float(den[-3] / den[-2])


def bode_ideal_loop(k_m: float, tau: float, phase_margin_deg: float = 45.0) -> dict[str, float]:
    """Gains of eqs. (25)–(28) for G = K_M/(s(τs + 1)) and the requested phase margin.

    Parameters
    ----------
    k_m : float
        Motor velocity gain K_M (rad/(V·s)).
    tau : float
        Motor time constant τ (s).
    phase_margin_deg : float
        Φm in (0°, 90°).

    Returns
    -------
    dict
        {"ki", "kd", "lam", "mu", "delta"}: δ = 1 − 2Φm/π, KI = 1/K_M (V/rad per s^λ),
        KD = τ/K_M, λ = δ, μ = 1 − δ.

    Raises
    ------
    ValueError
        K_M or τ not positive, or Φm outside (0°, 90°).
    """
    if not (k_m > 0 and tau > 0):
        raise ValueError(f"K_M and tau must be > 0, got K_M={k_m!r}, tau={tau!r}")
    if not 0.0 < phase_margin_deg < 90.0:
        raise ValueError(f"phase margin must lie in (0, 90) degrees, got {phase_margin_deg!r}")
    delta = 1.0 - 2.0 * math.radians(phase_margin_deg) / math.pi
    return {"ki": 1.0 / k_m, "kd": tau / k_m, "lam": delta, "mu": 1.0 - delta, "delta": delta}


def fopid_frequency_response(
    w: ArrayLike, kp: float, ki: float, kd: float, lam: float, mu: float
) -> NDArray[np.complex128]:
    """The exact frequency response of a PI^λD^μ, C(jω) = KP + KI (jω)^(−λ) + KD (jω)^μ.

    Parameters
    ----------
    w : array_like
        Angular frequencies ω (rad/s).
    kp, ki, kd : float
        Gains (V per unit error, per unit error·s^λ, per unit error/s^μ).
    lam, mu : float
        Orders λ, μ (principal branch of (jω)^α).

    Returns
    -------
    ndarray of complex
    """
    jw = 1j * np.asarray(w, dtype=float)
    return kp + ki * jw ** (-lam) + kd * jw**mu


def loop_margins(
    gains: dict[str, float],
    plant,
    w: ArrayLike | None = None,
) -> dict[str, float]:
    """Gain and phase margins of C·G from the exact fractional response of C.

    Parameters
    ----------
    gains : dict
        "kp", "ki", "kd", "lam", "mu" (missing gains 0, missing orders 1).
    plant : control.LTI
        Continuous or discrete (a discrete one is evaluated at e^{jωTs}).
    w : array_like, optional
        Frequency grid (rad/s); default 1e-3…1e4, 4000 points.

    Returns
    -------
    dict
        {"gain_margin", "phase_margin_deg", "stability_margin", "crossover_rad_s",
        "phase_crossover_rad_s"} from python-control's `stability_margins`.
    """
    if w is None:
        w = np.logspace(-3, 4, 4000)
    w = np.asarray(w, dtype=float)
    if plant.dt:
        w = w[w < np.pi / plant.dt]
    c = fopid_frequency_response(
        w,
        gains.get("kp", 0.0),
        gains.get("ki", 0.0),
        gains.get("kd", 0.0),
        gains.get("lam", 1.0),
        gains.get("mu", 1.0),
    )
    import control

    g = control.frequency_response(plant, w).complex
    g = np.asarray(g).reshape(-1)
    loop = control.frd(c * g, w)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(loop)
    return {
        "gain_margin": float(gm),
        "phase_margin_deg": float(pm),
        "stability_margin": float(sm),
        "crossover_rad_s": float(wgc),
        "phase_crossover_rad_s": float(wpc),
    }
