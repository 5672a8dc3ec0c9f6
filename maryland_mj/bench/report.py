"""Plain-text tables of run metrics for the terminal (Table II style)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .runs import RunRecord

__all__ = ["TABLE_COLUMNS", "paper_table", "runs_table", "summary_rows", "summary_table"]


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def paper_table(records: Sequence[RunRecord], plant: str, a: str = "pid", b: str = "fopid") -> str:
    """Table II for one plant: per motor SSE and MSE of torque and angle error, and A/B."""
    by_ctrl = {r.config.controller: r for r in records if r.config.settings.plant == plant}
    ra, rb = by_ctrl.get(a), by_ctrl.get(b)
    lines = [f"Table II — plant '{plant}' ({a.upper()} vs {b.upper()}; torque N²·m², angle rad²)"]
    for name, r in ((a, ra), (b, rb)):
        if r is None or r.status != "ok":
            reason = "missing" if r is None else r.reason
            lines.append(f"  {name}: FAILED — {reason}")
    if not (ra and rb and ra.status == rb.status == "ok"):
        return "\n".join(lines)
    head = (
        f"  {'motor':>5} | {'SSE τ ' + a:>12} {'SSE τ ' + b:>12} {'ratio':>7} |"
        f" {'MSE τ ' + a:>12} {'MSE τ ' + b:>12} | {'SSE θ ' + a:>12} {'SSE θ ' + b:>12}"
        f" {'ratio':>7} | {'MSE θ ' + a:>12} {'MSE θ ' + b:>12}"
    )
    lines += [head, "  " + "-" * (len(head) - 2)]
    ma, mb = ra.metrics, rb.metrics
    for j in range(3):
        rt = ma["sse_torque"][j] / mb["sse_torque"][j] if mb["sse_torque"][j] else float("inf")
        rq = ma["sse_angle"][j] / mb["sse_angle"][j] if mb["sse_angle"][j] else float("inf")
        lines.append(
            f"  {j + 1:>5} | {_fmt(ma['sse_torque'][j]):>12} {_fmt(mb['sse_torque'][j]):>12}"
            f" {rt:>7.3f} | {_fmt(ma['mse_torque'][j]):>12} {_fmt(mb['mse_torque'][j]):>12} |"
            f" {_fmt(ma['sse_angle'][j]):>12} {_fmt(mb['sse_angle'][j]):>12} {rq:>7.3f} |"
            f" {_fmt(ma['mse_angle'][j]):>12} {_fmt(mb['mse_angle'][j]):>12}"
        )
    return "\n".join(lines)


PAPER_CAVEAT = (
    "The paper's Table I (geometry, masses) is lost: the model's numbers are ours "
    "(docs/model.md), so compare its ratios, not its absolute values, with the paper's."
)
"""The one line a reader of the paper's numbers needs first."""


def paper_verdict(
    records: Sequence[RunRecord], plant: str, a: str = "pid", b: str = "fopid"
) -> str:
    """Under Table II: each controller's platform RMS error (mm), the measure a reader of a
    tracking study cares about, and the paper's claim against the torque-SSE ratio."""
    by_ctrl = {r.config.controller: r for r in records if r.config.settings.plant == plant}
    ra, rb = by_ctrl.get(a), by_ctrl.get(b)
    if not (ra and rb and ra.status == rb.status == "ok"):
        return ""

    def rms(r: RunRecord) -> str:
        value = r.metrics.get("platform_rms_error_m")
        return "no platform pose" if value is None else f"{1e3 * value:.4g} mm"

    ratio = sum(ra.metrics["sse_torque"]) / sum(rb.metrics["sse_torque"])
    verdict = "holds" if ratio > 2 else "does not hold"
    errors = [r.metrics.get("platform_rms_error_m") for r in (ra, rb)]
    lost = all(e is None or e > NO_TRACKING_M for e in errors)
    return (
        f"  platform RMS error: {a} {rms(ra)}, {b} {rms(rb)}; torque SSE {a}/{b} summed over "
        f"the motors {ratio:.3g}: the paper's 'more than two' {verdict} on this plant"
        + (f" (neither tracks: both over {1e3 * NO_TRACKING_M:g} mm)" if lost else "")
    )


NO_TRACKING_M = 0.01
"""A platform RMS error (m) above which `paper_verdict` says a controller does not track."""


def runs_table(records: Sequence[RunRecord]) -> str:
    """One line per run and motor: SSE/MSE of torque and angle error, peak errors, saturation;
    on each run's first line its platform RMS error (mm), the suite's primary measure."""
    head = (
        f"{'run':<34} {'motor':>5} {'SSE τ':>11} {'MSE τ':>11} {'SSE θ':>11} {'MSE θ':>11}"
        f" {'max|eτ|':>9} {'max|eθ|°':>9} {'sat':>6} {'RMS|e_p| mm':>12}"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        if r.status != "ok":
            lines.append(f"{r.config.name:<34} FAILED — {r.reason}")
            continue
        m = r.metrics
        rms = m.get("platform_rms_error_m")
        platform = "-" if rms is None else f"{1e3 * rms:.4g}"
        peak_tau = m["max_abs_torque_error"] or [None] * 3  # None: shorter than the start-up
        for j in range(3):
            tau = "-" if peak_tau[j] is None else f"{peak_tau[j]:.3f}"
            lines.append(
                f"{r.config.name if j == 0 else '':<34} {j + 1:>5} {_fmt(m['sse_torque'][j]):>11}"
                f" {_fmt(m['mse_torque'][j]):>11} {_fmt(m['sse_angle'][j]):>11}"
                f" {_fmt(m['mse_angle'][j]):>11} {tau:>9}"
                f" {np.degrees(m['max_abs_angle_error'][j]):>9.2f}"
                f" {m['saturation_fraction'][j]:>6.1%}" + (f" {platform:>12}" if j == 0 else "")
            )
    return "\n".join(lines)


# --------------------------------------------------------------------------- studies


def summary_rows(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per case: its labels, status, Σ over motors of the torque and angle SSE and MSE, max
    overshoot (deg), platform RMS error (mm), saturation (max over motors), Σ IAE (rad·s)
    and ITAE (rad·s²) of the angle, Σ electrical energy (J), peak current (A, max over
    motors), and for its disturbances the peak deviation (mrad, max over disturbances and
    motors), Σ IAE of the deviation (mrad·s), whether all recovered and the longest
    recovery time (s; None if one did not recover, or there were none), wall time (s).

    SSE sums samples taken at the control period, so it scales with the number of samples:
    compare runs with different control periods by MSE."""
    rows = []
    for e in entries:
        m = e.get("metrics") or {}
        ok = e["status"] == "ok"
        over = [v for switch in m.get("overshoot_rad", []) for v in switch] if ok else []
        rms = m.get("platform_rms_error_m") if ok else None
        peaks = [v for d in m.get("disturbance_peak_deviation_rad", []) for v in d] if ok else []
        recovery = [v for d in m.get("disturbance_recovery_s", []) for v in d] if ok else []
        recovered = None if not recovery else all(v is not None for v in recovery)
        deviation_iae = m.get("disturbance_iae_rad_s", []) if ok else []
        rows.append(
            {
                **e["labels"],
                "name": e["name"],
                "status": e["status"],
                "reason": e.get("reason", ""),
                "sse_torque": sum(m["sse_torque"]) if ok else None,
                "sse_angle": sum(m["sse_angle"]) if ok else None,
                "mse_torque": sum(m["mse_torque"]) if ok else None,
                "mse_angle": sum(m["mse_angle"]) if ok else None,
                "max_overshoot_deg": math.degrees(max(over)) if over else (0.0 if ok else None),
                "platform_rms_error_mm": None if rms is None else rms * 1e3,
                "saturation": max(m["saturation_fraction"]) if ok else None,
                "iae_angle": sum(m["iae_angle"]) if ok and "iae_angle" in m else None,
                "itae_angle": sum(m["itae_angle"]) if ok and "itae_angle" in m else None,
                "energy_j": sum(m["electrical_energy_j"]) if ok else None,
                "peak_current_a": max(m["peak_current_a"])
                if ok and "peak_current_a" in m
                else None,
                "peak_deviation_mrad": 1e3 * max(peaks) if peaks else None,
                "deviation_iae_mrad_s": (
                    1e3 * sum(sum(d) for d in deviation_iae) if deviation_iae else None
                ),
                "recovered": recovered,
                "recovery_s": max(recovery) if recovered else None,
                "wall_time_s": e.get("wall_time_s", 0.0),
            }
        )
    return rows


TABLE_COLUMNS = (
    "sse_torque",
    "mse_torque",
    "sse_angle",
    "mse_angle",
    "max_overshoot_deg",
    "platform_rms_error_mm",
    "saturation",
)
"""The summary columns a study's table shows unless it names its own (`Study.columns`)."""


def summary_table(
    rows: list[dict[str, Any]], label_keys: list[str], columns: tuple[str, ...] = ()
) -> str:
    """The summary rows as an aligned text table, failed cases with their reason.

    `columns`: the metric columns to show (default `TABLE_COLUMNS`); a recovery time of a
    case whose deviation did not come back is shown as "never"."""

    def fmt(v: Any, col: str, row: dict[str, Any]) -> str:
        if v is None:
            return "never" if col == "recovery_s" and row.get("recovered") is False else "—"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    cols = [*label_keys, *(columns or TABLE_COLUMNS), "wall_time_s", "status"]
    table = [[fmt(r.get(c), c, r) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in table)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(cols, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    for row, r in zip(table, rows, strict=True):
        line = "  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True))
        if r["status"] != "ok":
            line += f"  ({r['reason']})"
        lines.append(line)
    return "\n".join(lines)
