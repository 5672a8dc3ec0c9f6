"""Model-based design of the paper's PI^λD^μ (Section IV-B, eqs. 22–28).

- `motor_transfer_function` — θ(s)/V(s) of the PMDC motor, eq. (22), or eq. (23)
  without the armature inductance, as a python-control `TransferFunction`;
- `first_order_motor` — (K_M, τ) of eq. (23) from the motor constants;
- `bode_ideal_loop` — C(s) = k1 (k2 s + 1)/s^δ with k1 = 1/K_M, k2 = τ (eq. 26), so that
  C·G = 1/s^(1+δ) has the constant phase margin π − (1+δ)π/2 (eq. 27); expanded,
  C = k1 k2 s^(1−δ) + k1 s^(−δ): KD = τ/K_M, μ = 1 − δ, KI = 1/K_M, λ = δ;
- `fopid_frequency_response` / `loop_margins` — the exact fractional frequency response
  (jω)^α of a PI^λD^μ and the loop's margins via python-control's `frd` and
  `stability_margins`.
"""

from __future__ import annotations

import math

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "bode_ideal_loop",
    "first_order_motor",
    "fopid_frequency_response",
    "loop_margins",
    "motor_transfer_function",
]


def _motor(motor):
    if motor is None:
        from maryland_mj.params import MotorParams  # plain constants, no MuJoCo

        return MotorParams()
    return motor


def motor_transfer_function(motor=None, inductance: bool = True) -> control.TransferFunction:
    """θ(s)/V(s) in rad/(V·s): eq. (22) Kt/(s[(La s + Ra)(Jm s + Bm) + Kv Kt]), or (23)."""
    m = _motor(motor)
    if inductance:
        den = [m.la * m.jm, m.la * m.bm + m.ra * m.jm, m.ra * m.bm + m.kv * m.kt, 0.0]
    else:
        den = [m.ra * m.jm, m.ra * m.bm + m.kv * m.kt, 0.0]
    return control.tf([m.kt], den)


def first_order_motor(motor=None) -> tuple[float, float]:
    """(K_M in rad/(V·s), τ in s) of eq. (23).

    K_M = Kt/(Ra Bm + Kv Kt), τ = Ra Jm/(Ra Bm + Kv Kt).
    """
    m = _motor(motor)
    den = m.ra * m.bm + m.kv * m.kt
    return m.kt / den, m.ra * m.jm / den


def bode_ideal_loop(k_m: float, tau: float, phase_margin_deg: float = 45.0) -> dict[str, float]:
    """Gains of eqs. (25)–(28) for G = K_M/(s(τs + 1)) and the requested phase margin.

    Returns {"ki", "kd", "lam", "mu", "delta"}: δ = 1 − 2Φm/π (0 < δ < 1 needs
    0° < Φm < 90°), KI = 1/K_M, KD = τ/K_M, λ = δ, μ = 1 − δ.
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
    """C(jω) = KP + KI (jω)^(−λ) + KD (jω)^μ, exactly (principal branch), ω in rad/s."""
    jw = 1j * np.asarray(w, dtype=float)
    return kp + ki * jw ** (-lam) + kd * jw**mu


def loop_margins(
    gains: dict[str, float],
    plant,
    w: ArrayLike | None = None,
) -> dict[str, float]:
    """Gain/phase margins of C·G from the exact fractional response of C.

    `plant` is a python-control LTI system (continuous or discrete; a discrete one is
    evaluated at e^{jωTs}). Returns {"gain_margin", "phase_margin_deg",
    "stability_margin", "crossover_rad_s", "phase_crossover_rad_s"}.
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
