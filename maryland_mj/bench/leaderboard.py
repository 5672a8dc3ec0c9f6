"""The leaderboard: every stored score of one suite version, ranked (`maryland-bench leaderboard`).

A score file (`score.json`, `bench.score`) is ranked only next to scores of the same
suite name, version and digest: a score of another version measured other tasks. Files
of other suites or versions are listed apart, named; a file that is no score document is
bad input.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..documents import read_document
from .score import SCHEMA
from .suite import Suite

__all__ = ["leaderboard", "read_scores"]


def read_scores(folder: str | Path) -> list[tuple[Path, dict[str, Any]]]:
    """Every score document in `folder` (`*.json`, sorted by name).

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
        doc = read_document(path, "score file", fmt="json")
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise ValueError(f"score file {path} is no {SCHEMA['name']} v{SCHEMA['version']} score")
        for key in ("controller", "suite", "score", "score_by_condition", "failed", "tasks"):
            if key not in doc:
                raise ValueError(f"score file {path} is malformed: missing {key!r}")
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


def leaderboard(scores: Sequence[tuple[Path, dict[str, Any]]], suite: Suite) -> str:
    """A Markdown table of the scores of `suite`, best first; then the files left out.

    Columns: rank, controller, overall score (geometric mean over the tasks, 1 = the
    suite's frozen reference), the score per condition, the failed tasks.
    """
    ranked = [(p, d) for p, d in scores if _same_suite(d, suite)]
    ranked.sort(key=lambda item: -(item[1]["score"] or 0.0))
    conditions = list(suite.conditions)
    lines = [
        f"{suite.name} (version {suite.version}, digest {suite.digest}): score = "
        f"{suite.reference_controller}'s platform RMS error / the controller's, geometric "
        "mean over the tasks (docs/metrics.md, Scores)",
        "",
        "| rank | controller | score | " + " | ".join(conditions) + " | failed |",
        "|---|---|---|" + "---|" * len(conditions) + "---|",
    ]

    def number(value: float | None) -> str:
        return "-" if value is None else f"{value:.3f}"

    for rank, (_, doc) in enumerate(ranked, 1):
        by = doc["score_by_condition"]
        cells = [number(by.get(c)) for c in conditions]
        lines.append(
            f"| {rank} | `{doc['controller']}` | **{number(doc['score'])}** | "
            + " | ".join(cells)
            + f" | {len(doc['failed'])} of {len(doc['tasks'])} |"
        )
    others = [(p, d) for p, d in scores if not _same_suite(d, suite)]
    if others:
        lines += [
            "",
            "Not ranked (made on another suite or version; rerun `maryland-bench score`):",
        ]
        for path, doc in others:
            frozen = doc["suite"]
            lines.append(
                f"- {path.name}: `{doc['controller']}` on {frozen.get('name')} version "
                f"{frozen.get('version')}, digest {frozen.get('digest')}"
            )
    return "\n".join(lines)
