"""Scoring a controller on a frozen suite: per-task metrics, a normalised score, its check.

`score_suite` runs every task of a suite (`bench.suite`) for one controller through
`runs.run_all` (worker processes on all cores, progress; with one job, runs that can
share a batch in one; `scored` is what it keeps of each run) and returns the score
document (`SCHEMA`, docs/metrics.md "Scores"): the controller's spec and fingerprint,
the suite's name, version and digest, the engine and package versions, per task its
status and metrics, and the normalised score against the suite's frozen reference:

- per task t, the score s_t = e_ref,t / e_t, the reference's platform RMS tracking error
  over the controller's (1: as good as the reference, 2: half its error); a failed task
  (diverged, a non-finite metric, no platform position) scores 0;
- the overall score is the geometric mean over all tasks of max(s_t, `SCORE_FLOOR`): one
  failed task costs as much as an error 100 times the reference's, and no single task can
  carry the mean (a ratio, so the units and scale of the tasks drop out).

`check_score` reruns a stored score and lists what does not reproduce: bit for bit under
the engine that made it, else within the cross-engine tolerance (`baseline.compare`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from maryland_mj.controllers.base import Controller

from ..physics.sensors import quantises
from .baseline import DEFAULT_TOLERANCE, QUANTISED_RTOL, TOLERANCES, compare
from .metrics import aggregate, recovery
from .provenance import case_fingerprint, engine_differences, reproduction_rtol, versions
from .registry import ControllerSpec, controller_spec
from .runs import RunConfig, RunRecord, execute, run_all
from .suite import DEFAULT_SUITE, Suite, available_suites, load_suite

__all__ = [
    "PRIMARY",
    "SCHEMA",
    "SCORE_FLOOR",
    "SCORE_SUMMARY",
    "check_score",
    "load_score",
    "overall_score",
    "score_controller",
    "score_document",
    "score_suite",
    "scored",
    "task_score",
]

SCHEMA = {"name": "maryland-score", "version": 1}
"""The layout of score.json (docs/metrics.md "Scores"); a changed layout is a new version."""

SCORE_FLOOR = 0.01
"""The per-task score a failed (or 100× worse) task enters the geometric mean with."""

PRIMARY = "platform_rms_error_mm"
"""The primary measure: the RMS of |p − p_d| over the run (mm)."""

SCORE_SUMMARY = (
    *("platform_rms_error_mm", "platform_peak_error_mm", "sse_torque", "mse_torque"),
    *("iae_angle", "peak_voltage_v", "voltage_saturation_fraction", "peak_current_a"),
    *("current_saturation_fraction", "electrical_energy_j", "disturbance_peak_deviation_rad"),
    "disturbance_recovery_s",
)
"""The per-task summary in score.json, in its order (all metrics of the run are kept
beside it): aggregates of `metrics.AGGREGATES` (their meaning and unit there) and the
slowest recovery (`metrics.recovery`); the disturbance ones only for a disturbed task."""


def scored(record: RunRecord) -> RunRecord:
    """A run's record with the score's metrics of the sampled run, without the samples
    (the `runs.RecordReducer` of a score, applied in the worker that ran it).

    Adds ``peak_voltage_v`` (V) and ``current_saturation_fraction`` (per motor, of the
    control periods at the stall current v_max / Ra) to the metrics and drops the
    result, so that a suite's arrays never cross back from the worker processes.
    """
    if record.status == "ok" and record.result is not None:
        r = record.result
        stall = r.params.motor.v_max / r.params.motor.ra  # the most a stalled winding draws
        record.metrics["peak_voltage_v"] = [float(v) for v in np.abs(r.voltage).max(axis=0)]
        record.metrics["current_saturation_fraction"] = [
            float(v) for v in (np.abs(r.current) >= stall * (1 - 1e-9)).mean(axis=0)
        ]
    record.result = None
    return record


def _summary(metrics: dict[str, Any]) -> dict[str, Any]:
    """The `SCORE_SUMMARY` of one run's metrics (None where the run has no platform error)."""
    recovered, slowest = recovery(metrics)
    out = {}
    for name in SCORE_SUMMARY:
        if name.startswith("disturbance_") and recovered is None:
            continue  # an undisturbed task
        out[name] = slowest if name == "disturbance_recovery_s" else aggregate(name, metrics)
    return out


def task_score(reference_mm: float | None, error_mm: float | None) -> float | None:
    """s_t = reference / controller RMS error; 0 for a failed task; None: no reference."""
    if reference_mm is None:
        return None
    if error_mm is None or not math.isfinite(error_mm):
        return 0.0
    return reference_mm / max(error_mm, 1e-300)


def overall_score(scores: Sequence[float | None]) -> float | None:
    """Geometric mean of max(s_t, `SCORE_FLOOR`); None if a task has no reference."""
    if not scores or any(s is None for s in scores):
        return None
    return float(math.exp(sum(math.log(max(s, SCORE_FLOOR)) for s in scores) / len(scores)))


def score_document(
    suite: Suite,
    controller: str,
    records: Sequence[RunRecord],
    entry: dict[str, Any] | None = None,
    fingerprint: str | None = None,
) -> dict:
    """The score.json document of a suite's finished runs (module docstring, `SCHEMA`);
    `entry` says what the controller is where it came from a tuning file
    (`experiments.tuning.tuned_entry`); `fingerprint` replaces the spec's
    (`provenance.case_fingerprint`) for a controller object."""
    tasks = []
    for task, record in zip(suite.tasks, records, strict=True):
        ok = record.status == "ok"
        summary = _summary(record.metrics) if ok else {}
        error = summary.get(PRIMARY)
        score = task_score(suite.reference_rms_mm.get(task.name), error if ok else None)
        reason = record.reason
        if ok and error is None:
            reason = "no platform position (the links left the workspace)"
        tasks.append(
            {
                "name": task.name,
                "trajectory": task.trajectory,
                "condition": task.condition,
                "status": record.status if error is not None else "failed",
                "reason": reason,
                "score": score,
                "summary": summary,
                "metrics": record.metrics if ok else {},
                "config": record.config.to_dict(),
                "wall_time_s": round(record.wall_time_s, 3),
            }
        )
    by_condition = {
        c: overall_score([t["score"] for t in tasks if t["condition"] == c])
        for c in suite.conditions
    }
    return {
        "schema": SCHEMA,
        "controller": controller,
        **({"entry": entry} if entry else {}),
        "fingerprint": fingerprint or case_fingerprint(controller),
        "suite": {"name": suite.name, "version": suite.version, "digest": suite.digest},
        "reference": {
            "controller": suite.reference_controller,
            "measure": PRIMARY,
            "score_floor": SCORE_FLOOR,
        },
        "versions": versions(),
        "score": overall_score([t["score"] for t in tasks]),
        "score_by_condition": by_condition,
        "failed": [t["name"] for t in tasks if t["status"] != "ok"],
        "tasks": tasks,
    }


def score_suite(
    controller: str | ControllerSpec,
    suite: Suite | str = DEFAULT_SUITE,
    *,
    jobs: int | None = None,
    progress: bool = True,
    tasks: Sequence[str] | None = None,
    entry: dict[str, Any] | None = None,
) -> dict:
    """Run a suite for one controller spec and return its score document.

    Parameters
    ----------
    controller : str or ControllerSpec
        A controller spec (`registry.build_controller`), or one parsed already (its
        tasks share it: it is parsed and checked once).
    suite : Suite or str
        A loaded suite, or a shipped suite's name or a file.
    jobs : int, optional
        Worker processes (default: all cores).
    progress : bool
        Show a progress line on stderr.
    tasks : sequence of str, optional
        Only these task names (for tests and debugging; the overall score then covers
        only them and is no suite score).
    entry : dict, optional
        What the controller is, kept in the document (a tuning file's entry,
        `experiments.tuning.tuned_entry`).

    Raises
    ------
    ValueError
        A bad controller spec or suite, an unknown task name (before any run).
    """
    suite = _chosen(suite, tasks)
    spec = controller_spec(controller)
    records = run_all(suite.configs(spec), jobs=jobs, progress=progress, reduce=scored)
    return score_document(suite, spec.text, records, entry)


def score_controller(
    controller: Controller,
    suite: Suite | str = DEFAULT_SUITE,
    *,
    name: str | None = None,
    progress: bool = True,
    tasks: Sequence[str] | None = None,
) -> dict:
    """Score a controller object on a suite, in this process: no spec or file needed.

    For a notebook's controller or a learned policy (`controllers.PolicyController`):
    every task runs a copy of `controller` (``copy.deepcopy``; `simulate` resets it), one
    after another. The document is `score_suite`'s, with ``controller`` naming the class
    (``object:module.Class``) and ``entry`` its label; `check_score` cannot rerun it (it
    has no spec to build): score the object again to check it.

    Parameters
    ----------
    controller : Controller
        The controller to score.
    suite : Suite or str
        A loaded suite, or a shipped suite's name or a file.
    name : str, optional
        The entry's label (default: the controller's ``name``).
    progress : bool
        Show a progress line on stderr.
    tasks : sequence of str, optional
        Only these task names (no suite score).

    Raises
    ------
    ValueError
        Not a `Controller`, a bad suite or an unknown task name (before any run).
    """
    from .progress import Progress

    if not isinstance(controller, Controller):
        raise ValueError(
            f"score_controller needs a maryland_mj.controllers.Controller, got "
            f"{type(controller).__name__}"
        )
    suite = _chosen(suite, tasks)
    cls = type(controller)
    spec = f"object:{cls.__module__}.{cls.__qualname__}"
    label = name or getattr(controller, "name", cls.__name__)
    bar = Progress(len(suite.tasks), enabled=progress)
    records = []
    for config in suite.configs(spec):
        records.append(scored(execute(config, controller)))
        bar.step(config.name, records[-1].status, records[-1].wall_time_s)
    entry = {"label": label, "track": "benchmark", "objective": None, "object": spec}
    return score_document(suite, spec, records, entry, _object_fingerprint(cls))


def _object_fingerprint(cls: type) -> str:
    """The package's code fingerprint and the source file of a controller object's class
    (where it has one: not a class typed into an interactive session)."""
    import hashlib
    import inspect
    from pathlib import Path

    from .provenance import code_fingerprint

    digest = hashlib.sha256(code_fingerprint().encode())
    try:
        source = Path(inspect.getsourcefile(cls) or "")
    except TypeError:  # a built-in or interactively defined class
        source = Path()
    if source.is_file():
        digest.update(str(source).encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def _close(a: Any, b: Any, rtol: float) -> bool:
    """Equal, numbers within `rtol` (exactly when it is 0), through dicts and lists."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rtol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, rtol) for x, y in zip(a, b, strict=True))
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        return a == b or math.isclose(a, b, rel_tol=rtol, abs_tol=0.0)
    return a == b


def _derived_problems(stored: dict, new: dict, rtol: float) -> list[str]:
    """What a stored score shows that its rerun does not: every field derived from the
    runs (per task its score, summary, status, trajectory, condition and configuration;
    the per-condition scores, the failed tasks, the reference) — so that an edited file
    cannot pass as reproduced."""
    problems = []
    for key in ("reference", "failed", "suite"):
        if stored.get(key) != new.get(key):
            problems.append(
                f"{key} {stored.get(key)!r} is not what the runs give: {new.get(key)!r}"
            )
    if not _close(stored.get("score_by_condition"), new["score_by_condition"], rtol):
        problems.append("score_by_condition is not what the runs give")
    if [t["name"] for t in stored["tasks"]] != [t["name"] for t in new["tasks"]]:
        return [*problems, "its tasks are not in the suite's order"]
    for old, task in zip(stored["tasks"], new["tasks"], strict=True):
        for key in ("trajectory", "condition", "status"):
            if old.get(key) != task[key]:
                problems.append(f"task {task['name']}: its {key} is not what was run")
        try:  # the same run, whatever layout of a configuration the file was written in
            same = RunConfig.from_dict(old["config"]).to_dict() == task["config"]
        except (TypeError, ValueError):
            same = False
        if not same:
            problems.append(f"task {task['name']}: its config is not what was run")
        for key in ("score", "summary"):
            if not _close(old.get(key), task[key], rtol):
                problems.append(f"task {task['name']}: its {key} is not what the run gives")
    return problems


def _chosen(suite: Suite | str, tasks: Sequence[str] | None) -> Suite:
    """The suite (loaded by name or file) cut to `tasks` (None: all); ValueError names
    an unknown task."""
    suite = load_suite(suite) if not isinstance(suite, Suite) else suite
    if tasks is None:
        return suite
    unknown = sorted(set(tasks) - {t.name for t in suite.tasks})
    if unknown:
        raise ValueError(f"unknown task(s) {unknown} in suite {suite.name}")
    return _subset(suite, tasks)


def _subset(suite: Suite, names: Sequence[str]) -> Suite:
    from dataclasses import replace

    keep = tuple(t for t in suite.tasks if t.name in set(names))
    rms = {k: v for k, v in suite.reference_rms_mm.items() if k in set(names)}
    return replace(suite, tasks=keep, reference_rms_mm=rms)


def _check_document(doc: Any) -> None:
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ValueError(f"not a score file of schema {SCHEMA} (got {doc.get('schema')!r})")
    for key, kind in (("controller", str), ("suite", dict), ("tasks", list), ("versions", dict)):
        if not isinstance(doc.get(key), kind):
            raise ValueError(f"has no valid {key!r}")
    if not doc["tasks"]:
        raise ValueError("scores no task (a check of nothing proves nothing)")
    from .provenance import ENGINE_KEYS

    missing = [k for k in ENGINE_KEYS if not doc["versions"].get(k)]
    if missing:  # the file would choose its own tolerance (cross-engine) by leaving them out
        raise ValueError(f"its versions do not name the engine that made it: no {missing}")
    names = [t.get("name") for t in doc["tasks"] if isinstance(t, dict)]
    if len(set(names)) != len(names):
        raise ValueError("names a task twice")
    for k, task in enumerate(doc["tasks"]):
        if not isinstance(task, dict):
            raise ValueError(f"task {k} is not a table")
        for key, kind in (("name", str), ("status", str), ("config", dict), ("metrics", dict)):
            if not isinstance(task.get(key), kind):
                raise ValueError(f"task {k} has no valid {key!r}")


def load_score(path) -> tuple[dict, Suite]:
    """A score file and the suite it names (validated; ValueError with one line)."""
    from pathlib import Path

    from ..documents import read_document

    path = Path(path)
    doc = read_document(path, "score file", fmt="json")
    try:
        _check_document(doc)
    except ValueError as exc:
        raise ValueError(f"score file {path}: {exc}") from None
    name = doc["suite"].get("name")
    if not isinstance(name, str) or name not in available_suites():
        raise ValueError(
            f"score file {path}: suite {name!r} is not one this package ships "
            f"({', '.join(available_suites())}); a score is checked on a shipped suite only"
        )
    suite = load_suite(name)
    if suite.version != doc["suite"].get("version") or suite.digest != doc["suite"].get("digest"):
        raise ValueError(
            f"score file {path}: made on {doc['suite']} which this package does not ship "
            f"as such (it has {suite.name} version {suite.version}, digest {suite.digest})"
        )
    names = [t["name"] for t in doc["tasks"]]
    known = {t.name for t in suite.tasks}
    if set(names) - known:
        raise ValueError(f"score file {path}: unknown task(s) {sorted(set(names) - known)}")
    return doc, suite


def check_score(
    doc: dict, suite: Suite, *, jobs: int | None = None, progress: bool = True
) -> tuple[list[str], bool, list[str]]:
    """Rerun a stored score's tasks; (problems, exact, notes) — no problems: it reproduces.

    Exact (bit for bit) under the engine that made it, else within the cross-engine
    tolerance of the regression check (`baseline.compare`: rtol 1e-8, 5e-3 through an
    encoder or PWM, the per-metric tolerances), and the overall score. A changed
    fingerprint of the code (the package, its models and suites, or a user's controller
    file that changed after scoring) is a note: the numbers are what is checked.
    """
    if doc["controller"].startswith("object:"):
        raise ValueError(
            f"the score of {doc['controller']} was made from a Python object "
            "(score_controller): it has no spec to rerun; score the object again to check it"
        )
    names = [t["name"] for t in doc["tasks"]]
    subset = _subset(suite, names) if len(names) != len(suite.tasks) else suite
    new = score_suite(
        doc["controller"], subset, jobs=jobs, progress=progress, entry=doc.get("entry")
    )
    problems, notes = [], []
    if new["fingerprint"] != doc.get("fingerprint"):
        notes.append(
            f"the code changed since scoring: fingerprint {doc.get('fingerprint')} → "
            f"{new['fingerprint']} (the package, its models and suites, or the controller's "
            "own files)"
        )
    baseline_like = {
        "versions": doc["versions"],
        "tolerances": TOLERANCES,
        "default_tolerance": DEFAULT_TOLERANCE,
        "quantised_rtol": QUANTISED_RTOL,
        "runs": [
            {
                "name": t["name"],
                "status": t["status"],
                "config": t["config"],
                "metrics": t["metrics"],
            }
            for t in doc["tasks"]
        ],
    }
    records = [
        RunRecord(RunConfig.from_dict(t["config"]), t["status"], t["reason"], metrics=t["metrics"])
        for t in new["tasks"]
    ]
    problems += compare(baseline_like, records)
    exact = not engine_differences(doc["versions"])
    quantised = any(quantises(t["config"].get("sensors")) for t in doc["tasks"])
    problems += _derived_problems(doc, new, reproduction_rtol(doc["versions"], quantised=quantised))
    old_score, new_score = doc.get("score"), new["score"]
    if (old_score is None) != (new_score is None):
        problems.append(f"overall score {old_score!r} became {new_score!r}")
    elif old_score is not None:
        rtol = reproduction_rtol(doc["versions"], quantised=quantised)
        if not math.isclose(new_score, old_score, rel_tol=rtol, abs_tol=0.0):
            problems.append(f"overall score drifted from {old_score!r} to {new_score!r}")
    return problems, exact, notes
