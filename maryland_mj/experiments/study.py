"""A study: a named set of cases, how its rows are summed up, printed and plotted.

The base of every built-in study (`studies.STUDIES`), of a user's sweep file
(`sweep_file.load_sweep_file`) and of the convergence study (`convergence`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..bench.report import summary_rows, summary_table
from ..bench.runs import PAPER_CONTROLLERS
from .sweep import Case

__all__ = ["PAPER_AND_TUNED", "TUNED", "Study"]


TUNED = ("tuned_pid_speed", "tuned_fopid_speed", "tuned_pid_position", "tuned_fopid_position")
"""The committed fair tuning of both controllers, both error signals."""

PAPER_AND_TUNED = (*PAPER_CONTROLLERS, *TUNED)
"""The paper's controllers and the committed tuning: most studies' controllers."""


@dataclass(frozen=True)
class Study:
    """A named set of cases, the label that varies along the plot's x axis, and a text."""

    name: str
    description: str
    cases: list[Case]
    factor: str
    columns: tuple[str, ...] = ()
    """The summary columns its table shows (default `TABLE_COLUMNS`)."""
    panels: tuple[tuple[str, str], ...] = ()
    """(summary column, axis label) of its plot's panels (default `PLOT_METRICS`)."""

    def rows(self, entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The summary rows of the finished cases (`summary_rows`)."""
        return summary_rows(entries)

    def table(self, rows: list[dict[str, Any]]) -> str:
        """The rows as the printed table (`summary_table`)."""
        return summary_table(rows, list(self.cases[0].labels), self.columns)

    def findings(self, rows: list[dict[str, Any]]) -> dict[str, Any]:
        """What the study concludes beyond its rows, for summary.json (none by default)."""
        return {}

    def plot(self, rows: list[dict[str, Any]], path: Path) -> Path:
        """The study's figure (`plot_study`)."""
        title = f"{self.name}: {self.description}"
        from ..bench.plots import plot_study  # matplotlib: only to plot

        return plot_study(rows, self.factor, title, path, self.panels)
