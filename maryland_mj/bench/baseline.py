"""The committed metric baseline and the regression check against it.

`benchmarks/baseline.json` holds runs (their full configuration), the metrics they gave
and the engine that made them (`provenance.versions`). `check` reruns exactly those runs
and reports every metric that moved: under the engine that made the file, every stored
metric must come out bit for bit; under another one (another MuJoCo or NumPy release,
architecture or SIMD level) within the cross-engine tolerance, |new − old| <= atol +
rtol·|old| elementwise, measured in docs/metrics.md: the file's own per-metric tolerance
(`TOLERANCES`, else `DEFAULT_TOLERANCE`: rtol 1e-8) with rtol raised to
`QUANTISED_RTOL` for a run through an encoder or a PWM amplifier. A baseline with no
runs is an error.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..documents import read_document
from ..physics.sensors import quantises
from .outputs import write_json
from .provenance import CROSS_ENGINE_RTOL, engine_differences, versions
from .runs import RunConfig, RunRecord, paper_runs

__all__ = [
    "DEFAULT_TOLERANCE",
    "QUANTISED_RTOL",
    "TOLERANCES",
    "baseline_runs",
    "compare",
    "load",
    "make_baseline",
]

_RTOL = CROSS_ENGINE_RTOL["continuous"]

TOLERANCES: dict[str, dict[str, float]] = {
    # Values of 1e-9..1e-6 that engines reproduce to 1e-15 absolute: an absolute bound.
    "max_closure_violation_m": {"rtol": 0.0, "atol": 1e-12},
    "max_tilt_rad": {"rtol": 0.0, "atol": 1e-12},
    # One sample in 15 001 is 6.7e-5: a sample flipping at the limit is no regression.
    "saturation_fraction": {"rtol": 0.0, "atol": 1e-3},
    "platform_error_coverage": {"rtol": 0.0, "atol": 1e-3},
    "samples": {"rtol": 0.0, "atol": 0.0},
    # A threshold crossing on the control grid: moving by one or two samples is no regression.
    "disturbance_recovery_s": {"rtol": 0.0, "atol": 2e-3},
}
"""Metrics with a cross-engine tolerance of their own (written into the baseline file)."""

DEFAULT_TOLERANCE = {"rtol": _RTOL, "atol": 1e-12}
"""The cross-engine tolerance of every other metric: every stored metric is checked."""

QUANTISED_RTOL = CROSS_ENGINE_RTOL["quantised"]
"""The cross-engine rtol of a run through an encoder or a PWM amplifier (at least)."""


def baseline_runs() -> list[RunConfig]:
    """What the committed baseline covers: the paper study, a stiff reference PID (at the
    default, under implicitfast at 0.5 ms and with the native motor), and the rig options
    (a load step and a push seen through an encoder with delay and PWM, measured against
    the undisturbed twin)."""
    rig = {"encoder_counts": 4096, "delay": 0.001, "pwm_bits": 12}
    pushes = [
        {"kind": "motor_torque", "shape": "step", "time": 2.0, "value": [0.2, 0.0, 0.0]},
        {"kind": "platform_force", "shape": "impulse", "time": 3.0, "value": [0.1, 0.0, -0.1]},
    ]
    return [
        *paper_runs(),
        RunConfig.of(controller="stiff_pid", trajectory="paper", plant="mujoco"),
        RunConfig.of(controller="stiff_pid", trajectory="helix", plant="mujoco"),
        # The other integrator path (first order, the native motor's) and the native motor.
        RunConfig.of(
            controller="stiff_pid",
            trajectory="helix",
            integrator="implicitfast",
            dt=0.0005,
            name="helix_stiff_pid_implicitfast",
        ),
        RunConfig.of(
            controller="stiff_pid",
            trajectory="helix",
            motor="native",
            name="helix_stiff_pid_native",
        ),
        RunConfig.of(
            controller="stiff_pid",
            trajectory="hold",
            duration=4.0,
            disturbances=pushes,
            sensors=rig,
            deviation_from="undisturbed",
            name="hold_stiff_pid_rig",
        ),
    ]


def make_baseline(records: list[RunRecord]) -> dict[str, Any]:
    """The baseline document of finished runs: configs, statuses and every metric."""
    return {
        "description": "Regression baseline of maryland-bench; rewrite with "
        "`maryland-bench check --update-baseline`.",
        "versions": versions(),
        "tolerances": TOLERANCES,
        "default_tolerance": DEFAULT_TOLERANCE,
        "quantised_rtol": QUANTISED_RTOL,
        "runs": [
            {
                "name": r.config.name,
                "status": r.status,
                "reason": r.reason,
                "config": r.config.to_dict(),
                "metrics": r.metrics if r.status == "ok" else {},
            }
            for r in records
        ],
    }


def _check_tolerance(path: Path, metric: str, tol: Any) -> None:
    ok = isinstance(tol, dict) and set(tol) == {"rtol", "atol"}
    ok = ok and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
        for v in tol.values()
    )
    if not ok:
        raise ValueError(
            f"baseline file {path}: tolerance of {metric!r} must be "
            f'{{"rtol": >= 0, "atol": >= 0}}, got {tol!r}'
        )


def _check_document(path: Path, doc: dict[str, Any]) -> None:
    runs = doc.get("runs")
    if not isinstance(runs, list) or not runs:
        raise ValueError(f"baseline file {path} has no runs: a check of nothing cannot fail")
    tolerances = doc.get("tolerances", {})
    if not isinstance(tolerances, dict):
        raise ValueError(f"baseline file {path}: 'tolerances' must be a table")
    for metric, tol in tolerances.items():
        _check_tolerance(path, metric, tol)
    _check_tolerance(path, "default_tolerance", doc.get("default_tolerance", DEFAULT_TOLERANCE))
    _check_tolerance(path, "quantised_rtol", {"rtol": doc.get("quantised_rtol", 0), "atol": 0})
    for k, run in enumerate(runs):
        if not isinstance(run, dict):
            raise ValueError(f"baseline file {path}: run {k} is not a table")
        for key, kind in (("name", str), ("status", str), ("config", dict), ("metrics", dict)):
            if not isinstance(run.get(key), kind):
                raise ValueError(f"baseline file {path}: run {k} has no valid {key!r}")
        if run["status"] == "ok" and not run["metrics"]:
            raise ValueError(f"baseline file {path}: run {run['name']!r} is ok but has no metrics")


def load(path: Path, *, to_check: bool = True) -> tuple[list[RunConfig], dict[str, Any]]:
    """The run configs and the document of a baseline file, every config validated.

    `to_check` False reads a baseline only to rerun its configs (``--update-baseline``):
    one whose runs all failed is then no error.

    Raises
    ------
    ValueError
        Missing, unreadable or malformed: no runs, a run without name, status, config or
        metrics, a config that would not start (`RunConfig.validate`), a tolerance that
        is not {"rtol": >= 0, "atol": >= 0}; with `to_check`, no run with status "ok"
        (a check of failures alone compares no number). The message names the file.
    """
    path = Path(path)
    doc = read_document(path, "baseline file", fmt="json")
    _check_document(path, doc)
    configs = []
    for run in doc["runs"]:
        where = f"baseline file {path}: run {run['name']!r}"
        try:
            config = RunConfig.from_dict(run["config"])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: config is malformed: {exc}") from None
        try:
            config.validate()
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        configs.append(config)
    if to_check and not any(run["status"] == "ok" for run in doc["runs"]):
        raise ValueError(
            f"baseline file {path}: no run has status 'ok': a check of failed runs alone "
            "compares no number and cannot fail (rewrite it with --update-baseline)"
        )
    return configs, doc


def _flat(value: Any) -> list:
    if isinstance(value, list | tuple):
        return [x for v in value for x in _flat(v)]
    return [value]


def _metric_problems(name: str, metric: str, before: Any, after: Any, tol: dict) -> list[str]:
    b, a = _flat(before), _flat(after)
    if len(a) != len(b) or any((x is None) != (y is None) for x, y in zip(a, b, strict=False)):
        return [f"{name}: {metric} changed shape from {before!r} to {after!r}"]
    pairs = [(j, x, y) for j, (x, y) in enumerate(zip(b, a, strict=True)) if x is not None]
    if not pairs:
        return []
    idx, old, new = (np.array(v, dtype=float) for v in zip(*pairs, strict=True))
    # |new − old| <= atol + rtol·|old|, elementwise; NaN never agrees.
    agree = np.isclose(new, old, rtol=tol["rtol"], atol=tol["atol"])
    problems = []
    for k in np.flatnonzero(~agree):
        j, x, y = int(idx[k]), float(old[k]), float(new[k])
        limit = tol["atol"] + tol["rtol"] * abs(x)
        where = f"[motor {j % 3 + 1}]" if len(b) > 1 else ""
        rel = abs(y - x) / abs(x) if x else float("inf")
        problems.append(
            f"{name}: {metric}{where} drifted from {x:.6g} to {y:.6g} "
            f"(|Δ| = {abs(y - x):.3g}, relative {rel:.3g}; allowed {limit:.3g})"
        )
    return problems


def _tolerance(doc: dict[str, Any], metric: str, config: dict[str, Any], exact: bool) -> dict:
    if exact:
        return {"rtol": 0.0, "atol": 0.0}
    tol = dict(
        doc.get("tolerances", {}).get(metric, doc.get("default_tolerance", DEFAULT_TOLERANCE))
    )
    if quantises(config.get("sensors")):
        tol["rtol"] = max(tol["rtol"], doc.get("quantised_rtol", QUANTISED_RTOL))
    return tol


def compare(doc: dict[str, Any], records: list[RunRecord]) -> list[str]:
    """One message per drifted metric (or changed status); empty when all agree.

    Every metric stored for a run is checked: bit for bit when this is the engine that
    made the file (`provenance.engine_differences` is empty), else with its tolerance
    from the file or the file's default tolerance (rtol raised to the file's
    ``quantised_rtol`` for a run through an encoder or PWM). A metric the run no longer
    gives, or gives new, is a problem too (rewrite the baseline on purpose).
    """
    problems = []
    exact = not engine_differences(doc.get("versions"))
    for old, new in zip(doc["runs"], records, strict=True):
        name = old["name"]
        if new.status != old["status"]:
            why = f": {new.reason}" if new.reason else ""
            problems.append(f"{name}: status {old['status']!r} became {new.status!r}{why}")
            continue
        if new.status != "ok":
            continue
        for metric in sorted(set(old["metrics"]) ^ set(new.metrics)):
            side = "missing from the run" if metric in old["metrics"] else "not in the baseline"
            problems.append(f"{name}: metric {metric!r} {side} (update the baseline on purpose)")
        for metric in sorted(set(old["metrics"]) & set(new.metrics)):
            tol = _tolerance(doc, metric, old["config"], exact)
            problems += _metric_problems(
                name, metric, old["metrics"][metric], new.metrics[metric], tol
            )
    return problems


def write(path: Path, doc: dict[str, Any]) -> None:
    """Write a baseline document atomically."""
    write_json(path, doc)
