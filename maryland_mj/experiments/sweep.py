"""The sweep engine: independent cases run by an executor, stored as they finish.

A sweep is a list of `Case`s (a `RunConfig` plus the factor values that label it). The
executor is one of

- "sequential": in this process, one case after the other (a sweep of a user's
  controller file in one worker process instead: a controller that ends its process
  then fails its case, reported, instead of ending the sweep without a word);
- "process": a local process pool (default: all cores);
- "dask": a `dask.distributed` cluster, given its scheduler address (no home-made
  scheduler).

Every finished case is appended at once to a JSON-lines store (`cases.jsonl`, one
flushed and fsynced line per case), so an interrupted sweep keeps what it finished and a
rerun with the same store resumes, skipping those cases. A stored case carries what
decides its result: its configuration (the key) and a fingerprint of the code that
computed it (package version, sources, models, committed tunings, a user's controller
file); a resume reuses it only while both are the same, and says how many it reran.
Results do not depend on the executor: a case is a deterministic simulation, its metrics
are plain floats that round-trip through JSON exactly. A case whose worker dies is rerun
alone, so only the guilty case fails; a case that fails (diverges, raises, or kills its
worker) is recorded with status "failed", its name and its reason, never dropped.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..bench.executors import (
    EXECUTORS,
    IN_PROCESS,
    Cluster,
    Processes,
    WorkerDied,
    check_executor,
    dask_client,
    default_jobs,
)
from ..bench.provenance import case_fingerprint
from ..bench.runs import RunConfig, RunRecord, execute_many

__all__ = [
    "EXECUTORS",
    "Case",
    "CaseStore",
    "case_result",
    "grid",
    "run_sweep",
    "validate_cases",
]


@dataclass(frozen=True)
class Case:
    """One independent run of a sweep, with the factor values that label it."""

    config: RunConfig
    labels: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """A stable identifier of what the case computes: its configuration, name aside.

        The name (and so the case's position in a grid) is left out, so adding values to
        a grid does not change the keys of the cases that were already there.
        """
        config = {k: v for k, v in self.config.to_dict().items() if k != "name"}
        blob = json.dumps(config, sort_keys=True, default=str)
        return hashlib.sha1(blob.encode()).hexdigest()[:16]

    @property
    def fingerprint(self) -> str:
        """What decides the case's result besides its configuration: the code that computes it."""
        return case_fingerprint(self.config.controller)


def case_result(record: RunRecord) -> dict[str, Any]:
    """What a sweep stores of a case's run: plain JSON data, its metrics (units as in
    `bench.metrics`) only if it is ok (the `runs.RecordReducer` of a sweep, applied on
    the worker that ran it, so that no sampled result crosses back)."""
    return {
        "name": record.config.name,
        "status": record.status,
        "reason": record.reason,
        "metrics": record.metrics if record.status == "ok" else {},
        "wall_time_s": record.wall_time_s,
    }


class CaseStore:
    """Append-only JSON-lines store of finished cases, one fsynced line per case.

    Crash-safe: a line torn by a kill mid-write is dropped when the store is opened
    (`repair`), so the next entry starts on a line of its own.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if self.path.is_symlink():  # appending through it would write someone else's file
            raise ValueError(
                f"sweep store {self.path} is a symbolic link; a store must be a file of its own"
            )
        self.malformed = 0
        """Lines of the last `load` that are no entry at all (not a table with a key)."""

    def load(self) -> dict[str, dict[str, Any]]:
        """The stored entries by case key (the last one of a key wins)."""
        done: dict[str, dict[str, Any]] = {}
        self.malformed = 0
        if not self.path.exists():
            return done
        for line in self.path.read_text().splitlines():
            try:  # NaN or Infinity is no JSON this store writes: the line is malformed
                entry = json.loads(line, parse_constant=_no_constant)
            except ValueError:
                entry = None  # an interrupted write, or an edit
            if isinstance(entry, dict) and isinstance(entry.get("key"), str):
                done[entry["key"]] = entry
            elif line.strip():
                self.malformed += 1
        return done

    @contextlib.contextmanager
    def locked(self):
        """Hold the store's folder for one sweep: a second sweep on the same --out is
        refused (both ran every case, each appending the other's)."""
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path.parent, os.O_RDONLY)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise ValueError(
                    f"another sweep is writing to {self.path.parent}: wait for it, or give "
                    "another --out"
                ) from None
            yield self
        finally:
            os.close(fd)  # releases the lock

    def repair(self) -> None:
        """Cut a torn last line (no newline at the end) off the store."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as fh:
                fh.truncate(data.rfind(b"\n") + 1)
                fh.flush()
                os.fsync(fh.fileno())

    def clear(self) -> None:
        """Remove the store (`run_sweep(fresh=True)`)."""
        self.path.unlink(missing_ok=True)

    def append(self, entry: dict[str, Any]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as fh:
            fh.write(json.dumps(entry, allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a store holds")


def _entry(case: Case, index: int, result: dict[str, Any]) -> dict[str, Any]:
    return {
        "key": case.key,
        "code": case.fingerprint,
        "version": __version__,
        "index": index,
        "labels": case.labels,
        **result,
    }


_SUMMED = ("sse_torque", "sse_angle", "mse_torque", "mse_angle")


def _well_formed(entry: Any) -> bool:
    """Whether a stored line is an entry the summary can read (else its case is rerun)."""
    if not (
        isinstance(entry, dict)
        and isinstance(entry.get("key"), str)
        and isinstance(entry.get("name"), str)
        and isinstance(entry.get("labels"), dict)
        and entry.get("status") in ("ok", "failed")
        and isinstance(entry.get("metrics"), dict)
    ):
        return False
    if entry["status"] != "ok":
        return True
    metrics = entry["metrics"]
    return all(
        isinstance(metrics.get(k), list)
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in metrics[k])
        for k in _SUMMED
    )


LOST = WorkerDied.__name__
"""How the reason of a case whose worker process died begins, on any executor: such a
case is rerun on resume (the death may be the machine's, not the case's)."""


def _reusable(entry: dict[str, Any] | None, case: Case, retry_failed: bool) -> bool:
    """Whether a stored entry stands for the case now: same code, readable, and not a
    lost worker."""
    if entry is None or entry.get("code") != case.fingerprint or not _well_formed(entry):
        return False
    if entry.get("status") != "ok":
        return not (retry_failed or str(entry.get("reason", "")).startswith(LOST))
    return True


def validate_cases(cases: Sequence[Case]) -> None:
    """Raise ValueError for a case that would fail to start, or two cases that compute
    the same run (the message names them).

    Two cases are the same when their configurations are equal as the run reads them:
    controller specs compared parsed (" pid" is "pid", ``kp=1`` is ``kp=1.0``) and
    numbers by value (a grid listing 1 and 1.0).
    """
    seen: dict[str, str] = {}
    for case in cases:
        try:
            case.config.validate()
        except ValueError as exc:
            raise ValueError(f"case {case.config.name!r}: {exc}") from None
        config = {k: v for k, v in case.config.to_dict().items() if k != "name"}
        config["controller"] = [case.config.spec.name, case.config.spec.kwargs]
        same = json.dumps(_by_value(config), sort_keys=True, default=str)
        if same in seen:
            raise ValueError(
                f"cases {seen[same]!r} and {case.config.name!r} compute the same run "
                "(a controller or a grid value listed twice)"
            )
        seen[same] = case.config.name


def _by_value(value: Any) -> Any:
    """`value` with every number as a float (1 and 1.0 alike), booleans kept."""
    if isinstance(value, dict):
        return {k: _by_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_by_value(v) for v in value]
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return value


def _run(todo: list[tuple[int, Case]], workers, emit: Callable[[int, Case, dict], None]) -> None:
    """The cases on `workers` (`bench.runs.execute_many`: cases that can share a batch go
    to a worker together where one worker runs them; a case whose worker dies fails
    alone), each emitted as it finishes."""
    configs = [case.config for _, case in todo]
    execute_many(
        configs, case_result, workers=workers, done=lambda k, result: emit(*todo[k], result)
    )


def run_sweep(
    cases: Sequence[Case],
    store: Path,
    *,
    executor: str = "process",
    jobs: int | None = None,
    address: str | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    retry_failed: bool = False,
    notice: Callable[[str], None] | None = None,
    fresh: bool = False,
) -> list[dict[str, Any]]:
    """Run every case the store does not hold for the current code; all entries in order.

    Parameters
    ----------
    cases : sequence of Case
        Validated here first (bad input raises before anything runs or is written).
    store : Path
        The JSON-lines store (`CaseStore`); created as cases finish.
    executor, jobs, address
        Where the cases run (see `bench.executors`).
    progress : callable, optional
        ``progress(done, total, entry)`` after every case.
    retry_failed : bool
        Also rerun stored cases that failed (those whose worker died always rerun).
    notice : callable, optional
        Called with a line of text about reused or recomputed stored cases.
    fresh : bool
        Discard the stored cases first: only once the cases are valid and the executor
        is ready (a bad setting destroys nothing).

    Returns
    -------
    list of dict
        One entry per case, in case order.
    """
    check_executor(executor, address)
    validate_cases(cases)
    with contextlib.ExitStack() as stack:
        # Dask: connected (or refused, ValueError) before the store is touched.
        client = stack.enter_context(dask_client(address)) if executor == "dask" else None
        store = stack.enter_context(CaseStore(store).locked())
        if fresh:
            store.clear()
        workers = _workers(cases, executor, jobs, client)
        return _resume(cases, store, workers, progress, retry_failed, notice)


def _workers(cases: Sequence[Case], executor: str, jobs: int | None, client):
    """Where the cases run (`bench.executors.Workers`): a user's controller file runs
    in a worker process even on the sequential executor (a controller that ends its
    process then fails its case), the built-in ones in this process."""
    if executor == "dask":
        return Cluster(client)
    if executor == "process":
        return Processes(default_jobs(jobs))
    user_code = any(":" in case.config.controller for case in cases)
    return Processes(1) if user_code else IN_PROCESS


def _resume(cases, store, workers, progress, retry_failed, notice):
    """`run_sweep` once its executor is ready: reuse what the store holds, run the rest."""
    store.repair()
    stored = store.load()
    results: dict[int, dict[str, Any]] = {
        i: {**stored[c.key], "index": i}
        for i, c in enumerate(cases)
        if _reusable(stored.get(c.key), c, retry_failed)
    }
    todo = [(i, c) for i, c in enumerate(cases) if i not in results]
    stale = sum(1 for _, c in todo if c.key in stored)
    malformed = store.malformed + sum(
        1 for c in cases if c.key in stored and not _well_formed(stored[c.key])
    )
    if notice is not None and malformed:
        notice(f"{malformed} malformed line(s) in {store.path} ignored (their cases are rerun)")
    if notice is not None and (results or stale):
        notice(
            f"{len(results)} stored case(s) reused; {stale} stored case(s) rerun (computed by "
            "other code, or failed)"
        )
    total = len(cases)

    def emit(i: int, case: Case, result: dict) -> None:
        entry = _entry(case, i, result)
        store.append(entry)
        results[i] = entry
        if progress is not None:
            progress(len(results), total, entry)

    if todo:
        _run(todo, workers, emit)
    return [results[i] for i in range(total)]


def _set(target: dict[str, Any], dotted: str, value: Any) -> None:
    """Set a nested value: dotted parts name table keys, or (a whole number) the 1-based
    position in a list that is already there, e.g. "disturbances.1.value"."""
    parts = dotted.split(".")
    for part in parts[:-1]:
        if isinstance(target, list):
            target = target[int(part) - 1]
            continue
        if not isinstance(target.get(part), dict | list):
            target[part] = {}
        target = target[part]
    if isinstance(target, list):
        target[int(parts[-1]) - 1] = value
    else:
        target[parts[-1]] = value


def grid(base: dict[str, Any], axes: dict[str, Iterable[Any]]) -> list[dict[str, Any]]:
    """The Cartesian product of `axes` applied to `base` (dotted keys set nested values)."""
    names = list(axes)
    combos = []
    for values in itertools.product(*(list(axes[n]) for n in names)):
        item = json.loads(json.dumps(base))
        for name, value in zip(names, values, strict=True):
            _set(item, name, value)
        combos.append(item)
    return combos
