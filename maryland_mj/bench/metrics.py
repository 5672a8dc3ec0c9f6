"""Tracking metrics of a run (paper Table II, docs/metrics.md). Pure functions of a result.

Definitions (see docs/metrics.md). Every series is sampled at the control period
Tc, over the whole run t = 0…T including both end points; per-joint metrics are
lists of three numbers in limb order.

- Torque error e_τ = Tm_des − Tm (N·m), Tm = Kt·i, Tm_des = τ_oracle + Jm θ̈_d + Bm θ̇_d;
  angle error e_θ = θ_d − θ (rad).
- sse_* = Σ_k e_k² and mse_* = sse_*/N (N samples): Table II's SSE and MSE.
- max_abs_torque_error: the largest |e_τ,k| after the start-up, t ≥ `STARTUP_S` (None in a
  shorter run): at t = 0 the motor carries no current whatever the controller, so
  |e_τ(0)| = |Tm_des(0)| is the task's initial condition, and the take-up of the load from
  rest that follows would otherwise be the peak of every controller that tracks;
  startup_max_abs_torque_error: the largest |e_τ,k| over 0 < t < `STARTUP_S`, that take-up
  (t = 0 excluded), its own number. max_abs_angle_error: the largest |e_θ,k| over the run
  (a run starts on its reference, e_θ(0) = 0).
- overshoot after each trajectory switch s (the desired pose jumps): with the step
  Δ = θ_d(s⁺) − θ(s) per joint, the overshoot is the largest excursion of θ beyond θ_d
  in the direction of Δ, max(0, max_t sign(Δ)(θ − θ_d)), over the window from s to
  the next switch (or the end); also as a percentage of |Δ|.
- platform error |p − p_d| (m): RMS and peak, over the samples where the platform
  position exists (in the decoupled plant, FK(θ) has no solution once the links wander
  off; `platform_error_coverage` gives the share of samples used).
- saturation fraction: the share of samples with |V| ≥ V_max (1e-9 relative margin).
- electrical energy: Σ_k V_k i_k Tc (J), the energy drawn from the supply (regenerated
  energy counts negative); also Σ |V_k i_k| Tc.
- max loop-closure violation (m) and max platform tilt (rad) over the run.
- IAE = Σ_k |e_θ,k| Tc (rad·s) and ITAE = Σ_k t_k |e_θ,k| Tc (rad·s²) of the angle error;
  peak current max_k |i_k| (A).
- per disturbance (in the order given), over its window from its first sample s to the
  next disturbance's first sample (or the end): the deviation d_k = |e_θ,k − e_θ,s| from
  the error it found, or, given the same run without the disturbances (`undisturbed`),
  d_k = |e_θ,k − e^u_θ,k| from that run's error at the same instant; its peak (rad), its
  integral Σ d_k Tc over the window (rad·s), and the recovery time (s): from t_s to the
  first sample after which d stays within max(`RECOVERY_FRACTION` × peak,
  `RECOVERY_FLOOR_RAD`) to the window's end (None: not back within the tolerance by
  then). Measured from the error at t_s, the deviation is the disturbance's effect where
  the loop has settled before it strikes (a hold, or slow motion); where the error still
  drifts (a slow start-up, fast tracking) the drift adds to it, and only the undisturbed
  twin separates the two (`DEVIATION_REFERENCES`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..simulation import SimulationResult

__all__ = [
    "AGGREGATES",
    "CSV_METRICS",
    "DEVIATION_REFERENCES",
    "METRIC_UNITS",
    "RECOVERY_FLOOR_RAD",
    "RECOVERY_FRACTION",
    "STARTUP_S",
    "Aggregate",
    "aggregate",
    "compute_metrics",
    "disturbance_response",
    "overshoot",
]

DEVIATION_REFERENCES = {
    "start": "the angle error at the disturbance's first sample",
    "undisturbed": "the same run without the disturbances, at the same instant (runs it too)",
}
"""What the disturbance metrics measure the deviation from (`RunConfig.deviation_from`)."""

RECOVERY_FRACTION = 0.05
"""A disturbance is recovered once the deviation stays within this share of its peak..."""
RECOVERY_FLOOR_RAD = 5e-4
"""...or within this many radians, whichever is larger (encoder-level deviations count as
recovered)."""

STARTUP_S = 0.5
"""End of the start-up (s): the peak torque error is taken from here on. The load is taken
up from rest well before it: on the circle task the error of the tuned PID, CTC and ADRC
has fallen from 0.51 N·m at t = 0 to 0.002 N·m or less at 0.5 s (docs/metrics.md)."""

METRIC_UNITS = {
    "sse_torque": "N²·m²",
    "mse_torque": "N²·m²",
    "sse_angle": "rad²",
    "mse_angle": "rad²",
    "max_abs_torque_error": "N·m",
    "startup_max_abs_torque_error": "N·m",
    "max_abs_angle_error": "rad",
    "overshoot_rad": "rad",
    "overshoot_pct": "%",
    "platform_rms_error_m": "m",
    "platform_peak_error_m": "m",
    "platform_error_coverage": "1",
    "saturation_fraction": "1",
    "electrical_energy_j": "J",
    "electrical_energy_abs_j": "J",
    "max_closure_violation_m": "m",
    "max_tilt_rad": "rad",
    "iae_angle": "rad·s",
    "itae_angle": "rad·s²",
    "peak_current_a": "A",
    "disturbance_peak_deviation_rad": "rad",
    "disturbance_recovery_s": "s",
    "disturbance_iae_rad_s": "rad·s",
}
"""Units of every metric `compute_metrics` returns."""

CSV_METRICS = (
    "sse_torque",
    "mse_torque",
    "sse_angle",
    "mse_angle",
    "max_abs_torque_error",
    "startup_max_abs_torque_error",
    "max_abs_angle_error",
    "saturation_fraction",
    "electrical_energy_j",
    "iae_angle",
    "itae_angle",
    "peak_current_a",
)
"""The per-motor metrics written to metrics.csv, in column order."""


@dataclass(frozen=True)
class Aggregate:
    """One number of a run from one of its metrics: its values over the motors (and
    switches, disturbances) reduced by `over`, times `scale`."""

    metric: str
    """The metric it reduces (a `METRIC_UNITS` key, or one a caller adds: the score's
    ``peak_voltage_v`` and ``current_saturation_fraction``)."""
    over: Callable[[list[float]], float]
    """`sum` or `max` of the flattened values, in their order."""
    unit: str
    description: str
    scale: float = 1.0
    """From the metric's unit to `unit`."""
    empty: float | None = None
    """The value of a metric with no values (no switch, no disturbance)."""


AGGREGATES = {
    "platform_rms_error_mm": Aggregate(
        "platform_rms_error_m", max, "mm", "RMS of |p − p_d| over the run", scale=1e3
    ),
    "platform_peak_error_mm": Aggregate(
        "platform_peak_error_m", max, "mm", "max |p − p_d| over the run", scale=1e3
    ),
    "sse_torque": Aggregate("sse_torque", sum, "N²·m²", "Σ over the motors of sse_torque"),
    "mse_torque": Aggregate("mse_torque", sum, "N²·m²", "Σ over the motors of mse_torque"),
    "sse_angle": Aggregate("sse_angle", sum, "rad²", "Σ over the motors of sse_angle"),
    "mse_angle": Aggregate("mse_angle", sum, "rad²", "Σ over the motors of mse_angle"),
    "iae_angle": Aggregate("iae_angle", sum, "rad·s", "Σ over the motors of Σ_k |θ_d − θ| Tc"),
    "itae_angle": Aggregate("itae_angle", sum, "rad·s²", "Σ over the motors of the ITAE"),
    "max_overshoot_deg": Aggregate(
        "overshoot_rad",
        max,
        "deg",
        "largest overshoot over the switches and motors",
        scale=180 / math.pi,
        empty=0.0,
    ),
    "peak_voltage_v": Aggregate("peak_voltage_v", max, "V", "max over motors and samples of |V|"),
    "voltage_saturation_fraction": Aggregate(
        "saturation_fraction", max, "1", "largest share over the motors of samples at |V| = V_max"
    ),
    "peak_current_a": Aggregate("peak_current_a", max, "A", "max over motors and samples of |i|"),
    "current_saturation_fraction": Aggregate(
        "current_saturation_fraction",
        max,
        "1",
        "largest share over the motors of samples at |i| >= V_max/Ra",
    ),
    "electrical_energy_j": Aggregate(
        "electrical_energy_j", sum, "J", "Σ over the motors of Σ_k V_k i_k Tc"
    ),
    "disturbance_peak_deviation_rad": Aggregate(
        "disturbance_peak_deviation_rad", max, "rad", "largest deviation over the disturbances"
    ),
    "disturbance_iae_rad_s": Aggregate(
        "disturbance_iae_rad_s", sum, "rad·s", "Σ over disturbances and motors of its IAE"
    ),
}
"""Every aggregate of a run, declared once: the score's per-task summary
(`bench.score.SCORE_SUMMARY`) and a study's or sweep's summary rows
(`bench.report.summary_rows`) take theirs from here, by these names. The recovery time
(`disturbance_recovery_s`, the slowest motor's; None when one is not back) is computed
by `recovery` beside them: it is no plain reduction."""


def aggregate(name: str, metrics: dict[str, Any]) -> float | None:
    """The aggregate `name` (`AGGREGATES`) of one run's metrics; None where the metric is
    missing or None (no platform error in a decoupled run that left the workspace)."""
    spec = AGGREGATES[name]
    value = metrics.get(spec.metric)
    if value is None:
        return None
    values = _flattened(value)
    if not values:
        return spec.empty
    reduced = spec.over(values)
    return reduced if spec.scale == 1.0 else spec.scale * reduced


def recovery(metrics: dict[str, Any]) -> tuple[bool | None, float | None]:
    """(whether every motor came back after every disturbance, the slowest recovery (s)):
    (None, None) without disturbances, (False, None) when one did not come back."""
    times = _flattened(metrics.get("disturbance_recovery_s") or [])
    if not times:
        return None, None
    if any(t is None for t in times):
        return False, None
    return True, max(times)


def _flattened(value: Any) -> list:
    if isinstance(value, list | tuple):
        return [x for v in value for x in _flattened(v)]
    return [value]


def _per_joint(x: NDArray) -> list[float]:
    return [float(v) for v in x]


def overshoot(
    t: NDArray, theta: NDArray, theta_des: NDArray, switch_times: tuple[float, ...]
) -> tuple[list[list[float]], list[list[float]]]:
    """Overshoot (rad, and % of the step) per switch and joint; see the module docstring."""
    rad, pct = [], []
    bounds = [*switch_times, np.inf]
    for s, end in zip(switch_times, bounds[1:], strict=True):
        after = np.flatnonzero(t > s)
        if after.size == 0:
            continue
        before = max(int(after[0]) - 1, 0)
        window = (t > s) & (t < end)
        step = theta_des[after[0]] - theta[before]
        excursion = np.sign(step) * (theta[window] - theta_des[window])
        over = np.maximum(0.0, excursion.max(axis=0)) if window.any() else np.zeros(3)
        rad.append(_per_joint(over))
        with np.errstate(divide="ignore", invalid="ignore"):
            pct.append(_per_joint(np.where(np.abs(step) > 0, 100.0 * over / np.abs(step), 0.0)))
    return rad, pct


def disturbance_response(
    t: NDArray, error: NDArray, starts: tuple[int, ...], reference: NDArray | None = None
) -> tuple[list[list[float]], list[list[float | None]], list[list[float]]]:
    """Peak deviation (rad), recovery time (s) and integral of the deviation (rad·s) per
    disturbance and joint (module docstring).

    Parameters
    ----------
    t : ndarray
        Sample times (s), shape (N,).
    error : ndarray
        Angle error θ_d − θ (rad), shape (N, 3).
    starts : tuple of int
        Per disturbance, the sample where it starts acting.
    reference : ndarray, optional
        The undisturbed run's angle error (rad), shape (N, 3): the deviation is measured
        from it, sample by sample; None: from `error` at each disturbance's first sample.

    Returns
    -------
    peaks, recovery, iae : list of lists
        Per disturbance, three values; a recovery time is None when the deviation is not
        back within the tolerance by the end of its window.
    """
    peaks, recovery, iae = [], [], []
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    bounds = sorted(set(starts))
    for s in starts:
        end = next((b for b in bounds if b > s), t.size)
        if s >= t.size:
            peaks.append([0.0] * 3)
            recovery.append([0.0] * 3)
            iae.append([0.0] * 3)
            continue
        base = error[s] if reference is None else reference[s:end]
        deviation = np.abs(error[s:end] - base)
        peak = deviation.max(axis=0)
        peaks.append(_per_joint(peak))
        iae.append(_per_joint(deviation.sum(axis=0) * dt))
        tol = np.maximum(RECOVERY_FRACTION * peak, RECOVERY_FLOOR_RAD)
        times: list[float | None] = []
        for j in range(3):
            outside = np.flatnonzero(deviation[:, j] > tol[j])
            if outside.size == 0:
                times.append(0.0)
            elif s + outside[-1] + 1 >= end:
                times.append(None)  # still outside at the window's end
            else:
                times.append(float(t[s + outside[-1] + 1] - t[s]))
        recovery.append(times)
    return peaks, recovery, iae


def _peaks_of_torque_error(
    abs_e_tau: NDArray, control_period: float
) -> tuple[list[float] | None, list[float] | None]:
    """Per joint, the largest |e_τ| after the start-up and within it (t = 0 excluded), or
    None for a window with no samples (module docstring)."""
    first = round(STARTUP_S / control_period)
    after, during = abs_e_tau[first:], abs_e_tau[1:first]
    return (
        _per_joint(after.max(axis=0)) if after.size else None,
        _per_joint(during.max(axis=0)) if during.size else None,
    )


def compute_metrics(
    result: SimulationResult, undisturbed: SimulationResult | None = None
) -> dict[str, Any]:
    """Every metric of docs/metrics.md for one run, as JSON-ready numbers.

    Parameters
    ----------
    result : SimulationResult
    undisturbed : SimulationResult, optional
        The same run without its disturbances: the disturbance metrics then measure the
        deviation from its angle error (module docstring).

    Returns
    -------
    dict
        Metric name → value; per-joint metrics are lists of three floats, limbs
        1, 2, 3; units in `METRIC_UNITS`; ``"samples"`` is N.
    """
    r = result
    e_tau = r.torque_des - r.torque
    e_theta = r.theta_des - r.theta
    n = r.t.size
    sse_tau = np.sum(e_tau**2, axis=0)
    sse_theta = np.sum(e_theta**2, axis=0)
    cart = np.linalg.norm(r.platform - r.platform_des, axis=1)
    cart = cart[np.isfinite(cart)]  # FK has no solution where decoupled links wander off
    v_max = r.params.motor.v_max
    saturated = np.abs(r.voltage) >= v_max * (1 - 1e-9)
    power = r.voltage * r.current
    over_rad, over_pct = overshoot(r.t, r.theta, r.theta_des, r.switch_times)
    abs_theta = np.abs(e_theta)
    peak_tau, startup_tau = _peaks_of_torque_error(np.abs(e_tau), r.control_period)
    if undisturbed is not None and undisturbed.t.shape != r.t.shape:
        raise ValueError("the undisturbed run must have the same samples as the run")
    reference = None if undisturbed is None else undisturbed.theta_des - undisturbed.theta
    peaks, recovery, deviation_iae = disturbance_response(
        r.t, e_theta, r.disturbance_starts, reference
    )
    return {
        "sse_torque": _per_joint(sse_tau),
        "mse_torque": _per_joint(sse_tau / n),
        "sse_angle": _per_joint(sse_theta),
        "mse_angle": _per_joint(sse_theta / n),
        "max_abs_torque_error": peak_tau,
        "startup_max_abs_torque_error": startup_tau,
        "max_abs_angle_error": _per_joint(np.abs(e_theta).max(axis=0)),
        "overshoot_rad": over_rad,
        "overshoot_pct": over_pct,
        "platform_rms_error_m": float(np.sqrt(np.mean(cart**2))) if cart.size else None,
        "platform_peak_error_m": float(cart.max()) if cart.size else None,
        "platform_error_coverage": float(cart.size / n),
        "saturation_fraction": _per_joint(saturated.mean(axis=0)),
        "electrical_energy_j": _per_joint(power.sum(axis=0) * r.control_period),
        "electrical_energy_abs_j": _per_joint(np.abs(power).sum(axis=0) * r.control_period),
        "max_closure_violation_m": float(r.closure_violation.max()),
        "max_tilt_rad": float(r.tilt.max()),
        "iae_angle": _per_joint(abs_theta.sum(axis=0) * r.control_period),
        "itae_angle": _per_joint((r.t[:, None] * abs_theta).sum(axis=0) * r.control_period),
        "peak_current_a": _per_joint(np.abs(r.current).max(axis=0)),
        "disturbance_peak_deviation_rad": peaks,
        "disturbance_recovery_s": recovery,
        "disturbance_iae_rad_s": deviation_iae,
        "samples": int(n),
    }
