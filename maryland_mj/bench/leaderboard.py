"""The leaderboard: every stored score of one test suite version, ranked with its interval.

A score file (`score.json`, `bench.score`) is ranked only next to scores of the same
suite name, version and digest that cover every task of it: a score of another version
measured other tasks, one of a few tasks (``score --tasks``) is no suite score. Those are
listed apart, named; a file that is no score document is bad input.

What a row shows (docs/metrics.md, "The leaderboard"):

- the score with a 95 % confidence interval over the tasks: a stratified bootstrap
  (`scipy.stats.bootstrap`, one sample per condition, each resampled on its own, so every
  resample keeps the suite's mix of conditions), percentile method, seeded;
- the score per condition and the failed tasks (a failed task enters the score at
  `score.SCORE_FLOOR`, as an error 100 times the reference's); entries are ranked by
  their failed tasks first (fewest first), then by score: a run that diverged is no
  error of 100 times the reference's that a good score elsewhere makes up for, so an
  entry with a failure never outranks one without;
- effort next to error: the electrical energy per task (J, mean over the tasks) and the
  share of samples at the voltage limit (mean over the tasks of the worst motor's);
- for a tuned entry, how it was tuned and what that cost (evaluations, simulated hours,
  CPU time) and the spread of its family's scores over tuning seeds.

Entries are in two tracks: the benchmark track (hand-set entries and entries tuned by the
benchmark's own objective on the training split) and the paper track (entries tuned by
the paper's torque criterion); a table per track, never ranked against each other.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..documents import read_document
from .score import SCHEMA, SCORE_FLOOR
from .suite import Suite

__all__ = [
    "CONFIDENCE",
    "TRACKS",
    "entry_of",
    "leaderboard",
    "probability_of_improvement",
    "read_scores",
    "score_interval",
    "track_of",
]

CONFIDENCE = 0.95
"""The level of every interval on the leaderboard."""

RESAMPLES = 10_000
"""Bootstrap resamples per interval (seeded: the same table on every machine)."""

TRACKS = {
    "benchmark": "hand-set entries and entries tuned by the benchmark's objective (score on "
    "the training split)",
    "paper": "entries tuned by the paper's criterion (torque-error MSE on one trajectory): "
    "the paper study, not tuned for what the suite ranks",
}
"""The leaderboard's tracks, in the order they are printed."""


def track_of(objective: str | None) -> str:
    """The track of an entry tuned by `objective` (None: hand-set): the paper's criteria
    are the paper track, the benchmark's score and hand-set gains the benchmark track."""
    return "benchmark" if objective in (None, "score") else "paper"


def read_scores(folder: str | Path) -> list[tuple[Path, dict[str, Any]]]:
    """Every score document in `folder` (`*.json`, sorted by name; not hidden files, such
    as the record of what a command wrote there, `outputs.MANIFEST`).

    Raises
    ------
    ValueError
        The folder does not exist or holds no score; a file that is not a score document
        of this schema (named).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"scores folder {folder} does not exist")
    found = []
    for path in sorted(folder.glob("*.json")):
        if path.name.startswith("."):  # `score --out` writes its record of outputs there
            continue
        doc = read_document(path, "score file", fmt="json")
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise ValueError(f"score file {path} is no {SCHEMA['name']} v{SCHEMA['version']} score")
        for key, kind in (("controller", str), ("suite", dict), ("tasks", list)):
            if not isinstance(doc.get(key), kind):
                raise ValueError(f"score file {path} is malformed: no valid {key!r}")
        for k, task in enumerate(doc["tasks"]):
            if not isinstance(task, dict) or not isinstance(task.get("name"), str):
                raise ValueError(f"score file {path} is malformed: task {k} has no name")
        found.append((path, doc))
    if not found:
        raise ValueError(f"scores folder {folder} holds no score file (*.json)")
    return found


def _same_suite(doc: dict[str, Any], suite: Suite) -> bool:
    frozen = doc["suite"]
    return (frozen.get("name"), frozen.get("version"), frozen.get("digest")) == (
        suite.name,
        suite.version,
        suite.digest,
    )


def _whole(doc: dict[str, Any], suite: Suite) -> bool:
    """Whether the document scores every task of the suite, once each."""
    return sorted(t["name"] for t in doc["tasks"]) == sorted(t.name for t in suite.tasks)


def _task_logs(doc: dict[str, Any], suite: Suite) -> dict[str, np.ndarray]:
    """Per condition, log max(s_t, floor) of its tasks (a failed or unknown score: floor)."""
    condition = {t.name: t.condition for t in suite.tasks}
    logs: dict[str, list[float]] = {c: [] for c in suite.conditions}
    for task in doc["tasks"]:
        s = task.get("score")
        ok = task.get("status") == "ok" and isinstance(s, int | float) and math.isfinite(s)
        logs[condition[task["name"]]].append(math.log(max(s, SCORE_FLOOR) if ok else SCORE_FLOOR))
    return {c: np.array(v) for c, v in logs.items() if v}


def _geometric(*strata: np.ndarray, axis: int = -1) -> np.ndarray:
    """exp of the mean of the logs over all strata (tasks weighted equally)."""
    total = sum(x.sum(axis=axis) for x in strata)
    return np.exp(total / sum(x.shape[axis] for x in strata))


def _stratified(strata: tuple[np.ndarray, ...], statistic) -> tuple[float, float, float]:
    """(value, low, high): `statistic` of the strata and its `CONFIDENCE` interval by a
    bootstrap that resamples each stratum on its own (`scipy.stats.bootstrap` with one
    sample per stratum; percentile method, seeded). No spread in any stratum: no interval
    to resample (the reference's own score)."""
    from scipy.stats import bootstrap

    value = float(statistic(*strata))
    if all(np.ptp(x) == 0 for x in strata):
        return value, value, value
    res = bootstrap(
        strata,
        statistic,
        n_resamples=RESAMPLES,
        confidence_level=CONFIDENCE,
        method="percentile",
        vectorized=True,
        rng=np.random.default_rng(0),
    )
    return value, float(res.confidence_interval.low), float(res.confidence_interval.high)


def score_interval(doc: dict[str, Any], suite: Suite) -> tuple[float, float, float]:
    """(score, low, high): the score recomputed from the tasks and its `CONFIDENCE`
    interval by a bootstrap stratified by condition (module docstring)."""
    strata = tuple(_task_logs(doc, suite).values())
    return _stratified(strata, _geometric)


def probability_of_improvement(
    a: dict[str, Any], b: dict[str, Any], suite: Suite
) -> tuple[float, float, float]:
    """P(a's task score > b's) over the suite's tasks, and its `CONFIDENCE` interval.

    Ties count one half (as in rliable's probability of improvement); the interval is a
    bootstrap over tasks stratified by condition, like `score_interval`'s.
    """

    def scores(doc):
        return {
            t["name"]: (t.get("score") if t.get("status") == "ok" else 0.0) or 0.0
            for t in doc["tasks"]
        }

    sa, sb = scores(a), scores(b)
    strata = []
    for condition in suite.conditions:
        names = [t.name for t in suite.tasks if t.condition == condition]
        strata.append(np.array([float(sa[n] > sb[n]) + 0.5 * (sa[n] == sb[n]) for n in names]))

    def mean(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        return sum(x.sum(axis=axis) for x in xs) / sum(x.shape[axis] for x in xs)

    return _stratified(tuple(strata), mean)


def entry_of(doc: dict[str, Any]) -> dict[str, Any]:
    """What a scored controller is: the score file's ``entry`` (scored from a tuning
    file), a preset of a committed tuning (its file's protocol), or a hand-set entry."""
    if isinstance(doc.get("entry"), dict):
        return doc["entry"]
    from .registry import PRESET_TUNINGS, parse_spec

    try:
        name, _ = parse_spec(doc["controller"])
    except ValueError:
        name = doc["controller"]
    if name in PRESET_TUNINGS:
        path, label = PRESET_TUNINGS[name]
        tuning = read_document(path, "committed tuning", fmt="json")
        protocol = tuning["protocol"]
        objective = protocol.get("cost", "torque")
        return {
            "label": f"{name} ({label} tuned by {objective} on the {protocol['trajectory']} "
            f"trajectory, budget {protocol['budget']})",
            "track": track_of(objective),
            "controller": label,
            "objective": objective,
            "budget": protocol["budget"],
            "seed": protocol.get("seed"),
            "tuning_cost": {"evaluations": tuning["controllers"][label].get("evaluations")},
            "cpu_time_s": None,
            "file": path.name,
        }
    return {"label": doc["controller"], "track": "benchmark", "objective": None}


def _family(entry: dict[str, Any]) -> tuple | None:
    """Entries that differ only by their tuning seed share a family (None: hand-set)."""
    if entry.get("objective") is None:
        return None
    keys = ("controller", "objective", "split", "budget", "starts")
    return tuple(entry.get(k) for k in keys)


def _failed(doc: dict[str, Any]) -> int:
    """The tasks of a score document that did not end ok."""
    return sum(1 for t in doc["tasks"] if t.get("status") != "ok")


def _effort(doc: dict[str, Any]) -> tuple[float | None, float | None]:
    """(mean electrical energy per task in J, mean share of samples at V_max) over the
    tasks that ran."""
    ok = [t["summary"] for t in doc["tasks"] if t.get("status") == "ok" and t.get("summary")]
    if not ok:
        return None, None
    energy = [s.get("electrical_energy_j") for s in ok]
    saturated = [s.get("voltage_saturation_fraction") for s in ok]
    if any(not isinstance(v, int | float) for v in (*energy, *saturated)):
        return None, None
    return float(np.mean(energy)), float(np.mean(saturated))


def _cost_text(entry: dict[str, Any]) -> str:
    cost = entry.get("tuning_cost") or {}
    if cost.get("decisions"):  # a learned policy (bench.policies.policy_entry)
        parts = [
            f"{cost.get('simulated_s', 0) / 3600:.2f} h simulated ({cost['decisions']} "
            f"decisions), {cost.get('validation_evaluations')} validation evaluations"
        ]
        if entry.get("cpu_time_s"):
            parts.append(f"{entry['cpu_time_s'] / 60:.0f} min CPU (whole training run)")
        return ", ".join(parts)
    if not cost.get("evaluations"):
        return "-"
    parts = [f"{cost['evaluations']} evaluations"]
    if cost.get("reused_evaluations"):
        # counted as made (the method's cost); this run's CPU time does not include them
        parts[0] += f" ({cost['reused_evaluations']} reused from an earlier tuning)"
    if cost.get("simulated_s"):
        parts.append(f"{cost['simulated_s'] / 3600:.2f} h simulated")
    if entry.get("cpu_time_s"):
        parts.append(f"{entry['cpu_time_s'] / 60:.0f} min CPU (whole tuning run)")
    return ", ".join(parts)


def _cell(text: str) -> str:
    """Text safe in a Markdown table cell (a `|` would add a column)."""
    return text.replace("|", "\\|").replace("\n", " ")


def _number(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.3f}"


def leaderboard(scores: Sequence[tuple[Path, dict[str, Any]]], suite: Suite) -> str:
    """Markdown tables of the scores of `suite`, one per track, best first; then the
    files left out (module docstring)."""
    if suite.split != "test":
        raise ValueError(
            f"suite {suite.name} is a {suite.split} suite; a leaderboard ranks test suites"
        )
    ranked = [(p, d) for p, d in scores if _same_suite(d, suite) and _whole(d, suite)]
    rows = []
    for path, doc in ranked:
        entry = entry_of(doc)
        score, low, high = score_interval(doc, suite)
        rows.append((path, doc, entry, score, low, high, _failed(doc)))
    families: dict[tuple, list[float]] = {}
    for _, _, entry, score, _, _, _ in rows:
        if _family(entry) is not None:
            families.setdefault(_family(entry), []).append(score)
    lines = [
        f"{suite.name} (version {suite.version}, digest {suite.digest}): score = "
        f"{suite.reference_controller}'s platform RMS error / the controller's, geometric "
        f"mean over the {len(suite.tasks)} tasks (a failed task at {SCORE_FLOOR:g}); ranked "
        "by failed tasks first, then score; "
        f"{CONFIDENCE:.0%} interval: bootstrap over tasks stratified by condition "
        "(docs/metrics.md, The leaderboard)",
    ]
    for track, description in TRACKS.items():
        mine = sorted(
            (r for r in rows if r[2].get("track", "benchmark") == track),
            key=lambda r: (r[6], -r[3], r[0].name),  # failed tasks first, then score
        )
        if mine:
            lines += _track_table(track, description, mine, families, suite)
    lines += _unranked([(p, d) for p, d in scores if (p, d) not in ranked])
    return "\n".join(lines)


def _track_table(
    track: str, description: str, rows: list[tuple], families: dict, suite: Suite
) -> list[str]:
    """One track's table, its rows ranked already: (path, doc, entry, score, low, high,
    failed) each."""
    conditions = list(suite.conditions)
    lines = [
        "",
        f"**{track.capitalize()} track** — {description}",
        "",
        "| rank | entry | score [95 % CI] | over seeds | "
        + " | ".join(conditions)
        + " | failed | energy (J/task) | at V_max | tuning cost |",
        "|---|---|---|---|" + "---|" * len(conditions) + "---|---|---|---|",
    ]
    for rank, (_, doc, entry, score, low, high, failed) in enumerate(rows, 1):
        by = {c: math.exp(float(np.mean(v))) for c, v in _task_logs(doc, suite).items()}
        family = families.get(_family(entry), []) if _family(entry) else []
        seeds = (
            f"{min(family):.3f}–{max(family):.3f} ({len(family)} seeds)" if len(family) > 1 else "-"
        )
        energy, saturated = _effort(doc)
        lines.append(
            f"| {rank} | {_cell(entry['label'])} | **{_number(score)}** "
            f"[{_number(low)}, {_number(high)}] | {seeds} | "
            + " | ".join(_number(by.get(c)) for c in conditions)
            + f" | {failed} of {len(doc['tasks'])} | "
            + ("-" if energy is None else f"{energy:.1f}")
            + " | "
            + ("-" if saturated is None else f"{saturated:.1%}")
            + f" | {_cell(_cost_text(entry))} |"
        )
    return lines


def _unranked(others: list[tuple[Path, dict[str, Any]]]) -> list[str]:
    """The lines naming the score files left out (another suite or version, a subset)."""
    if not others:
        return []
    lines = [
        "",
        "Not ranked (another suite or version, or not every task; rerun `maryland-bench score`):",
    ]
    for path, doc in others:
        frozen = doc["suite"]
        lines.append(
            f"- {path.name}: `{_cell(doc['controller'])}` on {frozen.get('name')} version "
            f"{frozen.get('version')}, digest {frozen.get('digest')}, "
            f"{len(doc['tasks'])} of its tasks"
        )
    return lines
