"""Plain-text tables of run metrics for the terminal (Table II style)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .metrics import aggregate, recovery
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


SUMMARY_AGGREGATES = (
    *("sse_torque", "sse_angle", "mse_torque", "mse_angle", "max_overshoot_deg"),
    *("platform_rms_error_mm", "voltage_saturation_fraction", "iae_angle", "itae_angle"),
    *("electrical_energy_j", "peak_current_a", "disturbance_peak_deviation_rad"),
    "disturbance_iae_rad_s",
)
"""The aggregates (`metrics.AGGREGATES`) in a study's or sweep's summary rows."""


def summary_rows(entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per case: its labels, name, status and reason, the `SUMMARY_AGGREGATES` of its
    metrics (by the names and in the units of `metrics.AGGREGATES`: the same as a score's
    summary), whether every motor recovered from every disturbance
    (``disturbance_recovered``, None without disturbances) and the slowest recovery
    (``disturbance_recovery_s``, s; None when one did not come back), and its wall time
    (s). A failed case has None for each.

    SSE sums samples taken at the control period, so it scales with the number of samples:
    compare runs with different control periods by MSE."""
    rows = []
    for e in entries:
        ok = e["status"] == "ok"
        m = (e.get("metrics") or {}) if ok else {}
        recovered, slowest = recovery(m)
        rows.append(
            {
                **e["labels"],
                "name": e["name"],
                "status": e["status"],
                "reason": e.get("reason", ""),
                **{name: aggregate(name, m) for name in SUMMARY_AGGREGATES},  # None if failed
                "disturbance_recovered": recovered,
                "disturbance_recovery_s": slowest,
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
    "voltage_saturation_fraction",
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
            not_back = col == "disturbance_recovery_s" and row.get("disturbance_recovered") is False
            return "never" if not_back else "—"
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
