"""Sets of runs: specify, execute (in parallel processes), report, write atomically.

A `RunSpec` names everything a run needs, as plain values (so it can cross a process
boundary and be written to JSON); `execute` turns it into a `RunRecord` with status
"ok" (metrics and the result) or "failed" (the reason; no numbers).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import math
import multiprocessing
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import __version__
from .files import atomic_write, write_json
from .metrics import METRIC_UNITS, compute_metrics
from .params import Params
from .registry import build_controller, spec_label
from .simulation import PLANTS, SimulationDiverged, SimulationResult, simulate, steps_per_period
from .trajectories import get_trajectory

__all__ = [
    "RunRecord",
    "RunSpec",
    "execute",
    "paper_runs",
    "run_all",
    "versions",
    "write_outputs",
]


@dataclass(frozen=True)
class RunSpec:
    """One run: controller spec, trajectory name, plant and simulation settings."""

    controller: str
    trajectory: str = "paper"
    plant: str = "mujoco"
    motor: str = "python"
    variant: str = "lumped"
    duration: float | None = None
    dt: float = 0.0005
    control_period: float = 0.001
    params: dict[str, Any] | None = None
    name: str = ""
    model_params: dict[str, Any] | None = None
    """What the controller's feed-forward believes (None: the plant's `params`)."""
    noise: dict[str, float] | None = None
    """Measurement noise: {"theta": rad, "omega": rad/s, "seed": int} (None: none)."""

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", default_run_name(self))

    def validate(self) -> None:
        """Raise ValueError now for anything that would make the run fail to start."""
        build_controller(self.controller)
        get_trajectory(self.trajectory)
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant {self.plant!r}; choose one of {sorted(PLANTS)}")
        if self.motor not in ("python", "native"):
            raise ValueError(f"unknown motor {self.motor!r}; choose 'python' or 'native'")
        steps_per_period(self.dt, self.control_period)
        if self.duration is not None and not (self.duration > 0 and math.isfinite(self.duration)):
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        self.make_params()
        self.make_model_params()

    def make_params(self) -> Params:
        return Params() if self.params is None else Params.from_dict(self.params)

    def make_model_params(self) -> Params | None:
        """The controller's model (None: the plant's own parameters)."""
        if self.model_params is None:
            return None
        return Params.from_dict(self.model_params, source="model_params")

    def config(self) -> dict[str, Any]:
        return asdict(self)


def default_run_name(spec: RunSpec) -> str:
    """`{trajectory}_{controller label}_{plant}`, e.g. paper_pid_mujoco."""
    return f"{spec.trajectory}_{spec_label(spec.controller)}_{spec.plant}"


@dataclass
class RunRecord:
    """The outcome of one run."""

    spec: RunSpec
    status: str
    reason: str = ""
    metrics: dict[str, Any] = field(default_factory=dict)
    result: SimulationResult | None = None
    wall_time_s: float = 0.0
    metrics_time_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        out = {
            "name": self.spec.name,
            "controller": self.spec.controller,
            "trajectory": self.spec.trajectory,
            "plant": self.spec.plant,
            "status": self.status,
            "reason": self.reason,
            "metrics": self.metrics if self.status == "ok" else {},
            "wall_time_s": round(self.wall_time_s, 4),
            "config": self.spec.config(),
        }
        if self.result is not None:
            out["controller_config"] = self.result.controller_config
        return out


def execute(spec: RunSpec) -> RunRecord:
    """Run one spec; divergence or an exception inside the run gives status "failed"."""
    start = time.perf_counter()
    try:
        controller = build_controller(spec.controller)
        result = simulate(
            controller,
            spec.trajectory,
            plant=spec.plant,
            motor=spec.motor,
            duration=spec.duration,
            params=spec.make_params(),
            dt=spec.dt,
            control_period=spec.control_period,
            variant=spec.variant,
            model_params=spec.make_model_params(),
            noise=spec.noise,
        )
    except SimulationDiverged as exc:
        return RunRecord(spec, "failed", str(exc), wall_time_s=time.perf_counter() - start)
    except Exception as exc:  # a user's controller may raise anything: report, don't crash
        reason = f"{type(exc).__name__}: {exc}"
        return RunRecord(spec, "failed", reason, wall_time_s=time.perf_counter() - start)
    sim_time = time.perf_counter() - start
    t0 = time.perf_counter()
    metrics = compute_metrics(result)
    return RunRecord(
        spec,
        "ok",
        metrics=metrics,
        result=result,
        wall_time_s=sim_time,
        metrics_time_s=time.perf_counter() - t0,
    )


class Progress:
    """A one-line progress bar on a terminal, one line per finished run otherwise."""

    def __init__(self, total: int, stream=None, enabled: bool = True) -> None:
        self.total, self.done = total, 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled and total > 1
        self.tty = self.enabled and hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, record: RunRecord) -> None:
        self.step(record.spec.name, record.status, record.wall_time_s)

    def step(self, name: str, status: str, seconds: float | None = None, done: int | None = None):
        """One more item finished (or `done` items in all)."""
        self.done = self.done + 1 if done is None else done
        if not self.enabled:
            return
        width = 24
        filled = round(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        took = "" if seconds is None else f" ({seconds:.1f} s)"
        line = f"[{bar}] {self.done}/{self.total} {name}: {status}{took}"
        if self.tty:
            end = "\n" if self.done == self.total else ""
            self.stream.write("\r\033[K" + line + end)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def run_all(
    specs: Sequence[RunSpec],
    *,
    jobs: int | None = None,
    progress: bool = True,
    while_waiting: Callable[[], None] | None = None,
) -> list[RunRecord]:
    """Execute the runs (validated first), `jobs` at a time in processes; results in order.

    `while_waiting` is called in this process once the workers are busy (to overlap
    other work, e.g. importing the plotting library, with the simulations).
    """
    for spec in specs:
        spec.validate()
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"run names must be unique, got {names}")
    jobs = min(len(specs), os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
    bar = Progress(len(specs), enabled=progress)
    if jobs == 1 or len(specs) == 1:
        records = []
        for spec in specs:
            records.append(execute(spec))
            bar.update(records[-1])
        if while_waiting is not None:
            while_waiting()
        return records
    ctx = multiprocessing.get_context("fork" if sys.platform == "linux" else "spawn")
    records: list[RunRecord | None] = [None] * len(specs)
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(execute, spec): i for i, spec in enumerate(specs)}
        if while_waiting is not None:
            while_waiting()
        for future in cf.as_completed(futures):
            i = futures[future]
            try:
                records[i] = future.result()
            except Exception as exc:  # the worker process itself died
                records[i] = RunRecord(specs[i], "failed", f"worker failed: {exc!r}")
            bar.update(records[i])
    return [r for r in records if r is not None]


def paper_runs(params: dict[str, Any] | None = None) -> list[RunSpec]:
    """The paper's study: its PID and PI^λD^μ on its trajectory, coupled and decoupled plant.

    `params` (a `Params.to_dict()`) replaces the SPEC defaults, e.g. with the real Table I.
    """
    return [
        RunSpec(controller=c, trajectory="paper", plant=p, params=params)
        for p in ("mujoco", "decoupled")
        for c in ("pid", "fopid")
    ]


def versions() -> dict[str, str]:
    return {
        "maryland_mj": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


# ----------------------------------------------------------------------------- outputs

CSV_METRICS = (
    "sse_torque",
    "mse_torque",
    "sse_angle",
    "mse_angle",
    "max_abs_torque_error",
    "max_abs_angle_error",
    "saturation_fraction",
    "electrical_energy_j",
)


def metrics_document(records: Iterable[RunRecord], command: str, extra: dict | None = None):
    return {
        "command": command,
        "versions": versions(),
        "units": METRIC_UNITS,
        "runs": [r.to_json() for r in records],
        **(extra or {}),
    }


def metrics_csv(records: Iterable[RunRecord]) -> str:
    """One row per run and motor; failed runs have a row with empty metrics."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["run", "controller", "trajectory", "plant", "status", "motor", *CSV_METRICS])
    for r in records:
        base = [r.spec.name, r.spec.controller, r.spec.trajectory, r.spec.plant, r.status]
        if r.status != "ok":
            writer.writerow([*base, "", *([""] * len(CSV_METRICS))])
            continue
        for j in range(3):
            writer.writerow([*base, j + 1, *(repr(r.metrics[m][j]) for m in CSV_METRICS)])
    return buf.getvalue()


def write_outputs(
    out_dir: Path,
    records: Sequence[RunRecord],
    command: str,
    *,
    figures: Callable[[Path], list[Path]] | None = None,
    extra: dict | None = None,
) -> list[Path]:
    """Write metrics.json, metrics.csv and figures into out_dir, each file atomically.

    Figures are rendered into a scratch folder first and moved in only when all of
    them succeeded; metrics.json is written last.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create output folder {out_dir}: {exc.strerror}") from exc
    written: list[Path] = []
    if figures is not None:
        with tempfile.TemporaryDirectory(dir=out_dir, prefix=".figures-") as scratch:
            for path in figures(Path(scratch)):
                target = out_dir / path.name
                os.replace(path, target)
                written.append(target)
    csv_path = out_dir / "metrics.csv"
    atomic_write(csv_path, metrics_csv(records).encode())
    json_path = out_dir / "metrics.json"
    write_json(json_path, metrics_document(records, command, extra))
    return [*written, csv_path, json_path]
