"""Rerun recordings of runs (placeholder until the Rerun issue lands)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["check_target", "record_runs", "view"]


def check_target(path: str) -> None:
    raise ValueError("--rerun is not available yet in this version of maryland-bench")


def record_runs(records, path: str | Path, *, spawn: bool = False) -> None:
    raise ValueError("--rerun is not available yet in this version of maryland-bench")


def view(path: str | Path) -> None:
    raise ValueError("viewing recordings is not available yet in this version of maryland-bench")
