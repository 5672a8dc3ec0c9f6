"""The convergence study: which physics setting meets the accuracy criterion, and at what cost.

Every controller (default: every built-in and committed-tuning preset) on every built-in
trajectory, at each candidate setting (`CONVERGENCE_SETTINGS`: integrator, physics step),
at the reference (`CONVERGENCE_REFERENCE`, RK4 at 1/8 of the default step) and at twice
the reference step (`REFERENCE_CHECK`, which tells whether the reference is converged).
Each run is held against the same controller and trajectory at the reference with
`bench.accuracy.accuracy_problems`; the findings name the settings that meet the criterion
on every case whose reference is converged, the cheapest of them, and whether it is the
default (`physics.model.default_physics`). docs/accuracy.md has the measured table.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bench import accuracy
from ..bench.registry import spec_label
from ..bench.report import summary_rows
from ..bench.runs import PAPER_CONTROLLERS, RunConfig
from ..physics.model import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP
from ..physics.trajectories import TRAJECTORIES
from .study import TUNED, Study
from .sweep import Case

__all__ = [
    "CONVERGENCE_CONTROLLERS",
    "CONVERGENCE_REFERENCE",
    "CONVERGENCE_SETTINGS",
    "REFERENCE_CHECK",
    "ConvergenceStudy",
    "convergence_study",
]

CONVERGENCE_CONTROLLERS = (
    *PAPER_CONTROLLERS,
    "stiff_pid",
    "model_based",
    "pid_ff",
    "fopid_ff",
    *TUNED,
)
"""Every built-in and committed-tuning preset."""

CONVERGENCE_SETTINGS = (
    ("RK4", 0.001),
    ("RK4", 0.0005),
    ("implicitfast", 0.0005),
    ("implicitfast", 0.00025),
)
"""Candidate (integrator, physics step in s), each a divisor of the 1 ms control period."""

CONVERGENCE_REFERENCE = ("RK4", DEFAULT_TIMESTEP / accuracy.REFERENCE_REFINEMENT)
"""The converged run: RK4 at 1/8 of the default step."""

REFERENCE_CHECK = ("RK4", 2 * CONVERGENCE_REFERENCE[1])
"""RK4 at twice the reference step: whether the reference is converged."""

_BOOKKEEPING = {"name", "status", "reason", "wall_time_s"}


def _setting(row: dict[str, Any]) -> tuple[str, float]:
    return row["integrator"], row["dt_ms"]


@dataclass(frozen=True)
class ConvergenceStudy(Study):
    """Metrics against the physics setting, each run against its reference run."""

    reference: tuple[str, float] = CONVERGENCE_REFERENCE
    """(integrator, dt in s) of the converged run."""
    default: tuple[str, float] = (DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP)
    """(integrator, dt in s) of every other run of the benchmark."""

    def rows(self, entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Summary rows with, per row, ``rel_<metric>`` to its reference run, the closure,
        ``converged_reference`` (its reference is converged: `accuracy.reference_converged`),
        ``meets`` (the criterion; None where it does not apply), ``problems`` and the wall
        time relative to the default setting."""
        rows = summary_rows(entries)
        metrics = {e["name"]: e.get("metrics") or {} for e in entries}
        for row in rows:
            closure = metrics[row["name"]].get("max_closure_violation_m")
            row["max_closure_m"] = closure if row["status"] == "ok" else None
        columns = [
            k
            for k in rows[0]
            if k not in _BOOKKEEPING and k not in self.cases[0].labels and k != "max_closure_m"
        ]
        key = {(r["controller"], r["trajectory"], *_setting(r)): r for r in rows}
        ref_setting = (self.reference[0], self.reference[1] * 1e3)
        check_setting = (REFERENCE_CHECK[0], REFERENCE_CHECK[1] * 1e3)
        default_setting = (self.default[0], self.default[1] * 1e3)
        for row in rows:
            case = (row["controller"], row["trajectory"])
            ref, base = key.get((*case, *ref_setting)), key.get((*case, *default_setting))
            check = key.get((*case, *check_setting))
            for column in columns:
                row[f"rel_{column}"] = _relative(row.get(column), ref and ref.get(column))
            ok = row["status"] == "ok" and base is not None and base["status"] == "ok"
            row["cost_vs_default"] = row["wall_time_s"] / base["wall_time_s"] if ok else None
            usable = all(r is not None and r["status"] == "ok" for r in (row, ref, check))
            row["converged_reference"] = usable and accuracy.reference_converged(
                metrics[check["name"]], metrics[ref["name"]]
            )
            row["problems"] = (
                accuracy.accuracy_problems(metrics[row["name"]], metrics[ref["name"]])
                if usable
                else ["the run, its reference or the reference check failed"]
            )
            row["meets"] = (not row["problems"]) if row["converged_reference"] else None
        return rows

    def table(self, rows: list[dict[str, Any]]) -> str:
        lines = [
            "controller            trajectory  setting            worst rel.  closure (m)  meets",
            "-" * 84,
        ]
        for r in rows:
            rel = [v for k, v in r.items() if k.startswith("rel_") and v is not None]
            worst = f"{max(rel):.2e}" if rel else "—"
            closure = f"{r['max_closure_m']:.2g}" if r["max_closure_m"] is not None else "—"
            meets = {True: "yes", False: "NO", None: "n/a (reference not converged)"}[r["meets"]]
            setting = f"{r['integrator']} {r['dt_ms']:g} ms"
            lines.append(
                f"{r['controller']:<22}{r['trajectory']:<12}{setting:<19}{worst:>10}  "
                f"{closure:>11}  {meets}" + (f"  ({r['reason']})" if r["status"] != "ok" else "")
            )
        lines += ["", *self.findings(rows)["lines"]]
        return "\n".join(lines)

    def findings(self, rows: list[dict[str, Any]]) -> dict[str, Any]:
        """Per setting: the cases whose reference is converged, those that meet the
        criterion, the failures, the largest closure and the median wall time relative to
        the default; the settings that meet the criterion everywhere, the cheapest of
        them, and whether the default is among them."""
        ref = (self.reference[0], self.reference[1] * 1e3)
        check = (REFERENCE_CHECK[0], REFERENCE_CHECK[1] * 1e3)
        settings = {
            f"{setting[0]} {setting[1]:g} ms": _setting_summary(
                setting, [r for r in rows if _setting(r) == setting]
            )
            for setting in dict.fromkeys(_setting(r) for r in rows)
            if setting not in (ref, check)
        }
        meeting = {k: v for k, v in settings.items() if v["meets"]}
        cheapest = min(meeting, key=lambda k: meeting[k]["cost_vs_default"] or np.inf, default=None)
        default = f"{self.default[0]} {self.default[1] * 1e3:g} ms"
        chaotic = sorted(
            {(r["controller"], r["trajectory"]) for r in rows if not r["converged_reference"]}
        )
        return {
            "criterion": {
                "reference": {"integrator": ref[0], "dt_s": ref[1] / 1e3},
                "reference_check": {"integrator": check[0], "dt_s": check[1] / 1e3},
                "reference_check_rtol": accuracy.REFERENCE_CHECK_RTOL,
                "rtol": accuracy.RTOL,
                "metrics": accuracy.CRITERION_METRICS,
                "saturation_atol": accuracy.SATURATION_ATOL,
                "closure_limit_m": accuracy.CLOSURE_LIMIT_M,
            },
            "settings": settings,
            "chaotic": [list(c) for c in chaotic],
            "cheapest": cheapest,
            "default": default,
            "default_meets": settings.get(default, {}).get("meets"),
            "lines": _finding_lines(ref, check, settings, chaotic, cheapest, default),
        }

    def plot(self, rows: list[dict[str, Any]], path: Path) -> Path:
        held = [r for r in rows if r["converged_reference"]] or rows
        from ..bench.plots import plot_convergence_study  # matplotlib: only to plot

        return plot_convergence_study(held, f"{self.name}: {self.description}", path)


def _relative(value: Any, reference: Any) -> float | None:
    """|value − reference|/|reference|; 0 when both are 0; None when either is missing."""
    if value is None or reference is None or isinstance(value, bool):
        return None
    if not isinstance(value, int | float) or not isinstance(reference, int | float):
        return None
    if reference == 0:
        return 0.0 if value == 0 else None
    return abs(value - reference) / abs(reference)


def convergence_study(
    duration: float | None = None,
    controllers: list[str] | tuple[str, ...] | None = None,
    trajectories: list[str] | tuple[str, ...] | None = None,
    settings: tuple[tuple[str, float], ...] = CONVERGENCE_SETTINGS,
) -> ConvergenceStudy:
    """Each controller on each trajectory at every setting and at the reference.

    Parameters
    ----------
    duration : float, optional
        Run length (s); default each trajectory's.
    controllers : sequence of str, optional
        Controller specs; default `CONVERGENCE_CONTROLLERS`.
    trajectories : sequence of str, optional
        Trajectory names; default every built-in one.
    settings : tuple of (str, float)
        Candidate (integrator, physics step in s); the reference and its check are added.
    """
    controllers = list(CONVERGENCE_CONTROLLERS if controllers is None else controllers)
    trajectories = list(TRAJECTORIES if trajectories is None else trajectories)
    cases = []
    for ctrl in controllers:
        label = spec_label(ctrl)
        for trajectory in trajectories:
            for integrator, dt in dict.fromkeys(
                (*settings, REFERENCE_CHECK, CONVERGENCE_REFERENCE)
            ):
                config = RunConfig.of(
                    ctrl,
                    trajectory=trajectory,
                    duration=duration,
                    dt=dt,
                    integrator=integrator,
                    name=f"convergence_{label}_{trajectory}_{integrator}_dt{dt * 1e3:g}ms",
                )
                labels = {
                    "controller": ctrl,
                    "trajectory": trajectory,
                    "dt_ms": dt * 1e3,
                    "integrator": integrator,
                }
                cases.append(Case(config, labels))
    return ConvergenceStudy(
        "convergence",
        "physics settings against the converged run (RK4 at 1/8 of the default step)",
        cases,
        "dt_ms",
    )


def _setting_summary(setting: tuple[str, float], mine: list[dict[str, Any]]) -> dict[str, Any]:
    """One integrator setting's rows summarised (`ConvergenceStudy.findings`)."""
    held = [r for r in mine if r["converged_reference"]]
    failing = [r for r in held if not r["meets"]]
    costs = [r["cost_vs_default"] for r in mine if r["cost_vs_default"] is not None]
    closures = [r["max_closure_m"] for r in held if r["max_closure_m"] is not None]
    return {
        "integrator": setting[0],
        "dt_s": setting[1] / 1e3,
        "runs": len(mine),
        "held": len(held),
        "meeting": len(held) - len(failing),
        "meets": bool(held) and not failing,
        "failing": [
            f"{r['controller']} on {r['trajectory']}: {'; '.join(r['problems'])}" for r in failing
        ],
        "max_closure_m": max(closures) if closures else None,
        "cost_vs_default": float(np.median(costs)) if costs else None,
    }


def _finding_lines(
    ref: tuple[str, float],
    check: tuple[str, float],
    settings: dict[str, dict[str, Any]],
    chaotic: list[tuple[str, str]],
    cheapest: str | None,
    default: str,
) -> list[str]:
    """The findings in words: the criterion, each setting's verdict, the cheapest."""
    lines = [
        f"criterion, against {ref[0]} at {ref[1]:g} ms, on every case whose reference is "
        f"converged ({check[0]} at {check[1]:g} ms within {accuracy.REFERENCE_CHECK_RTOL:g} "
        f"of it): each of {', '.join(accuracy.CRITERION_METRICS)} within "
        f"{accuracy.RTOL:g} relative, the saturated share within "
        f"{100 * accuracy.SATURATION_ATOL:g} percentage points, the loop closure <= "
        f"{accuracy.CLOSURE_LIMIT_M:g} m (or the converged run's own, where larger)"
    ]
    for name, s in settings.items():
        cost = (
            f"{s['cost_vs_default']:.2f}x the default's wall time" if s["cost_vs_default"] else ""
        )
        closure = f"closure <= {s['max_closure_m']:.2g} m" if s["max_closure_m"] is not None else ""
        verdict = "MEETS" if s["meets"] else f"fails on {len(s['failing'])} case(s)"
        lines.append(f"  {name}: {verdict} ({s['meeting']}/{s['held']} cases; {closure}; {cost})")
        lines += [f"      {f}" for f in s["failing"][:3]]
    if chaotic:
        lines.append(
            "outside the criterion (reference not converged: chaotic runs): "
            + ", ".join(f"{c} on {t}" for c, t in chaotic)
        )
    if cheapest is None:
        lines.append("no setting meets the criterion")
    else:
        is_default = "it is the default" if cheapest == default else f"the default is {default}"
        lines.append(f"cheapest setting that meets the criterion: {cheapest} ({is_default})")
    return lines
