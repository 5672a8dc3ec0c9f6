"""Result files: metrics.json, metrics.csv and figures, each written atomically.

A file appears complete or not at all: it is written to a temporary name beside its
target and renamed into place (`atomic_write`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import signals
from .metrics import CSV_METRICS, METRIC_UNITS
from .provenance import versions

__all__ = [
    "FIGURE_PATTERNS",
    "atomic_write",
    "check_output_folder",
    "csv_text",
    "json_safe",
    "metrics_csv",
    "metrics_document",
    "publish",
    "umask_mode",
    "write_json",
    "write_outputs",
]


def umask_mode() -> int:
    """0o666 less the process umask: the mode a plain open() would give a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_save(path: Path, write: Callable[[str], None]) -> None:
    """Have `write(tmp)` fill a temporary file beside `path`, then rename it into place.

    A kill mid-write leaves the old file (or none), never a torn one; the new file gets the
    mode a plain open() would give it.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path: Path, data: bytes) -> None:
    """Write `data` to a temporary file beside `path`, then rename it into place."""
    atomic_save(path, lambda tmp: Path(tmp).write_bytes(data))


def write_json(path: Path, doc: Any) -> None:
    """Atomically write `doc` as indented JSON (no NaN/inf: they are not JSON)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())


def metrics_document(records: Iterable, command: str, extra: dict | None = None) -> dict:
    """The content of metrics.json: the command, versions, units and every run."""
    return {
        "command": command,
        "versions": versions(),
        "units": METRIC_UNITS,
        "runs": [r.to_json() for r in records],
        **(extra or {}),
    }


def csv_text(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """CSV with a header line (the csv module writes None as an empty field)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _cell(per_joint: list[float] | None, j: int) -> str:
    """Joint j's value, or empty where the metric has no samples (a peak after the start-up
    of a run shorter than it)."""
    return "" if per_joint is None else repr(per_joint[j])


def metrics_csv(records: Iterable) -> str:
    """One row per run and motor; failed runs have a row with empty metrics."""
    rows = []
    for r in records:
        c = r.config
        base = [c.name, c.controller, c.trajectory, c.settings.plant, r.status]
        if r.status != "ok":
            rows.append([*base, "", *([""] * len(CSV_METRICS))])
            continue
        for j in range(3):
            rows.append([*base, j + 1, *(_cell(r.metrics[m], j) for m in CSV_METRICS)])
    header = ["run", "controller", "trajectory", "plant", "status", "motor", *CSV_METRICS]
    return csv_text(header, rows)


FIGURE_PATTERNS = ("trajectory.png", "torque_*.png", "angle_error_*.png", "platform_path.png")
"""The figures `paper`, `compare` and `tuned` write: older ones not written again are removed."""

_SCRATCH = ".figures-"


def check_output_folder(path: str | Path, what: str = "--out") -> Path:
    """The output folder, checked before any work: named, a folder, and writable.

    Nothing is created: a folder that does not exist yet must be creatable, which is
    probed in its nearest existing parent with a temporary file (it tells a read-only
    file system even to root, for whom permission bits do not count).

    Raises
    ------
    ValueError
        Empty, an existing file, or not writable.
    """
    if not str(path).strip():
        raise ValueError(f"{what} must name a folder, got an empty string")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path} is a file, not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{what} {path}: {parent} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise ValueError(f"{what} {path} is not writable: {exc.strerror or exc}") from None
    return path


def _remove_stale_scratch(out_dir: Path) -> None:
    """Scratch folders left by a killed command (its process is gone) are removed."""
    for folder in out_dir.glob(f"{_SCRATCH}*"):
        try:
            pid = int(folder.name[len(_SCRATCH) :].split("-")[0])
            os.kill(pid, 0)  # still running: leave it alone
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


MANIFEST = ".maryland-outputs.json"
"""A folder's record of the files each set (by its marker) wrote: what `publish` may
remove when the set is written again."""


def _manifest(out_dir: Path) -> dict[str, list[str]]:
    """The folder's manifest; empty where there is none or it is not one."""
    try:
        doc = json.loads((out_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(doc, dict):
        return {}
    return {
        k: [n for n in v if isinstance(n, str) and "/" not in n]
        for k, v in doc.items()
        if isinstance(k, str) and isinstance(v, list)
    }


def publish(
    out_dir: Path,
    write: Callable[[Path], None],
    marker: str,
    stale: Sequence[str] = (),
) -> list[Path]:
    """Write a command's set of result files so that no mix of two commands is left.

    `write(scratch)` writes every file into a scratch folder inside `out_dir`; only when
    all of them are written are they moved in (renames, which need no space): first the
    old `marker` (the set's index, metrics.json or summary.json) is removed, then every
    other new file is moved in and the files of the previous set under the same marker
    (as the folder's manifest, `MANIFEST`, recorded them) that match a `stale` pattern
    and that this command did not write are removed — never a file the tool did not
    write, whatever its name —, and the new `marker` is moved in last, then the manifest.
    A failure while writing (a full disk, a figure that cannot be drawn), or a SIGINT /
    SIGTERM received by then (`signals.raise_pending`), leaves the previous results as
    they were; a kill amid the renames leaves no marker, never an
    old one beside new files. Returns the files moved in, the marker last.
    """
    out_dir = Path(out_dir)
    made = [p for p in (out_dir, *out_dir.parents) if not p.exists()]
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create output folder {out_dir}: {exc.strerror}") from exc
    _remove_stale_scratch(out_dir)
    scratch = Path(tempfile.mkdtemp(dir=out_dir, prefix=f"{_SCRATCH}{os.getpid()}-"))
    try:
        try:
            write(scratch)
            signals.raise_pending()  # a signal received meanwhile: nothing is moved in
        except BaseException:  # failed or interrupted: no empty folder of ours is left
            shutil.rmtree(scratch, ignore_errors=True)
            for folder in made:  # innermost first; rmdir leaves one that holds anything
                with contextlib.suppress(OSError):
                    folder.rmdir()
            raise
        new = sorted(p.name for p in scratch.iterdir() if p.name != marker)
        if not (scratch / marker).is_file():
            raise RuntimeError(f"{marker} was not written")  # a bug, not a user's error
        manifest = _manifest(out_dir)
        previous = set(manifest.get(marker, ()))
        (out_dir / marker).unlink(missing_ok=True)
        written = []
        for name in new:
            os.replace(scratch / name, out_dir / name)
            written.append(out_dir / name)
        for pattern in stale:
            for path in out_dir.glob(pattern):
                if path.name in previous and path not in written and path.name != marker:
                    path.unlink(missing_ok=True)
        os.replace(scratch / marker, out_dir / marker)
        manifest[marker] = [*new, marker]
        with contextlib.suppress(OSError):  # without it, the next run removes nothing
            atomic_write(out_dir / MANIFEST, (json.dumps(manifest, indent=1) + "\n").encode())
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return [*written, out_dir / marker]


def write_outputs(
    out_dir: Path,
    records: Sequence,
    command: str,
    *,
    figures: Callable[[Path], list[Path]] | None = None,
    extra: dict | None = None,
) -> list[Path]:
    """Write metrics.json, metrics.csv, mujoco.log and figures into out_dir (`publish`).

    The documents are built first (so a run's bad value cannot leave half the output);
    everything is written into a scratch folder and moved in only once all of it was
    written; figures (and a log) of an earlier command that this one did not write are
    removed; metrics.json comes last.
    """
    document = json.dumps(metrics_document(records, command, extra), indent=1, allow_nan=False)
    table = metrics_csv(records)
    log = mujoco_log(records)

    def write(scratch: Path) -> None:
        if figures is not None:
            for path in figures(scratch):
                if Path(path).parent != scratch:
                    os.replace(path, scratch / Path(path).name)
        atomic_write(scratch / "metrics.csv", table.encode())
        if log:
            atomic_write(scratch / MUJOCO_LOG, log.encode())
        atomic_write(scratch / "metrics.json", (document + "\n").encode())

    written = publish(out_dir, write, "metrics.json", (*FIGURE_PATTERNS, MUJOCO_LOG))
    figures_first = sorted(written[:-1], key=lambda p: p.suffix != ".png")
    return [*figures_first, written[-1]]


MUJOCO_LOG = "mujoco.log"
"""MuJoCo's warnings of the runs, under the output folder (not MUJOCO_LOG.TXT in the cwd)."""


def mujoco_log(records: Iterable) -> str:
    """One line per MuJoCo warning: the run's name, then the message."""
    return "".join(f"{r.config.name}: {m}\n" for r in records for m in r.messages)


def json_safe(value: Any) -> Any:
    """`value` with every non-finite float as its name ("nan", "inf", "-inf") and every
    object JSON cannot hold as its repr: a result document can always be written."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return repr(value)
