"""Figures like the paper's (Figs. 6–12) and a platform-path plot, with matplotlib (Agg).

Each function takes finished runs and a target path and writes one PNG. Long series
are thinned to at most `MAX_POINTS` points per line (a plot cannot show more).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from ..physics.trajectories import Trajectory
from ..simulation import SimulationResult
from .accuracy import RTOL
from .executors import process_pool
from .outputs import atomic_save

__all__ = [
    "PLOT_METRICS",
    "plot_angle_error",
    "plot_convergence",
    "plot_convergence_study",
    "plot_platform_path",
    "plot_scores",
    "plot_study",
    "plot_torque",
    "plot_trajectory",
    "render_study_figures",
]

MAX_POINTS = 1500
DPI = 110
MOTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green")


def _figure(rows: int, cols: int, size: tuple[float, float], **kw):
    """Subplots with fixed margins: a layout engine would cost ~40 % of the render time."""
    fig, axes = plt.subplots(rows, cols, figsize=size, squeeze=False, **kw)
    top = 1.0 - 0.45 / size[1]
    bottom = 0.5 / size[1]
    fig.subplots_adjust(
        left=0.07, right=0.985, top=top, bottom=bottom, hspace=0.5 if rows > 1 else 0.2, wspace=0.2
    )
    return fig, axes


def _thin(n: int) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / MAX_POINTS))))


def save_figure(fig, path: Path, dpi: int = DPI) -> Path:
    """Save a figure atomically and close it: a kill mid-write leaves the old file."""
    path = Path(path)
    try:
        atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)
    return path


def _label(name: str, r: SimulationResult) -> str:
    return f"{name} ({r.plant})"


def plot_trajectory(trajectory: Trajectory, path: Path, samples: int = 3001) -> Path:
    """Fig. 6: the desired platform position per axis (m) against time (s)."""
    t = np.linspace(0.0, trajectory.duration, samples)
    p, _, _ = trajectory(t)
    fig, axes = _figure(3, 1, (7, 6), sharex=True)
    axes = axes[:, 0]
    fig.subplots_adjust(left=0.12, hspace=0.15)
    for k, (ax, axis) in enumerate(zip(axes, "xyz", strict=True)):
        ax.plot(t, p[:, k], color="k", lw=1.2)
        ax.set_ylabel(f"p_{axis} (m)")
        ax.grid(alpha=0.3)
        for s in trajectory.switch_times:
            ax.axvline(s, color="grey", lw=0.6, ls=":")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Desired platform trajectory '{trajectory.name}' (paper Fig. 6)")
    return save_figure(fig, path)


def plot_torque(runs: Sequence[tuple[str, SimulationResult]], path: Path) -> Path:
    """Figs. 7–10: desired vs obtained motor torque (motor 1) and the torque error (all motors)."""
    fig, axes = _figure(len(runs), 2, (12, 2.8 * len(runs)))
    for row, (name, r) in zip(axes, runs, strict=True):
        s = _thin(r.t.size)
        row[0].plot(r.t[s], r.torque_des[s, 0], "k-", lw=1.2, label="desired Tm_des")
        row[0].plot(r.t[s], r.torque[s, 0], ".", ms=1.5, color="tab:red", label="obtained Kt·i")
        row[0].set_ylabel("motor 1 torque (N·m)")
        row[0].set_title(f"{_label(name, r)}: desired vs obtained")
        row[0].legend(loc="upper right", fontsize=8)
        for j in range(3):
            err = r.torque_des[s, j] - r.torque[s, j]
            row[1].plot(r.t[s], err, lw=0.8, color=MOTOR_COLOURS[j], label=f"motor {j + 1}")
        row[1].set_ylabel("Tm_des − Tm (N·m)")
        row[1].set_title(f"{_label(name, r)}: torque error")
        row[1].legend(loc="upper right", fontsize=8)
        for ax in row:
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return save_figure(fig, path)


def plot_angle_error(runs: Sequence[tuple[str, SimulationResult]], path: Path) -> Path:
    """Figs. 11–12: input-link angle error θ_d − θ per motor (degrees)."""
    fig, axes = _figure(len(runs), 1, (9, 2.6 * len(runs)))
    fig.subplots_adjust(left=0.09)
    for ax, (name, r) in zip(axes[:, 0], runs, strict=True):
        s = _thin(r.t.size)
        for j in range(3):
            err = np.rad2deg(r.theta_des[s, j] - r.theta[s, j])
            ax.plot(r.t[s], err, lw=0.8, color=MOTOR_COLOURS[j], label=f"motor {j + 1}")
        ax.set_ylabel("θ_d − θ (deg)")
        ax.set_title(f"{_label(name, r)}: input-link angle error")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    return save_figure(fig, path)


def plot_platform_path(runs: Sequence[tuple[str, SimulationResult]], path: Path) -> Path:
    """The platform's path: desired and obtained, top view (x–y) and height against time."""
    fig, axes = _figure(1, 2, (12, 4.8))
    top, side = axes[0]
    first = runs[0][1]
    s = _thin(first.t.size)
    top.plot(first.platform_des[s, 0], first.platform_des[s, 1], "k-", lw=1.5, label="desired")
    side.plot(first.t[s], first.platform_des[s, 2], "k-", lw=1.5, label="desired")
    for name, r in runs:
        s = _thin(r.t.size)
        top.plot(r.platform[s, 0], r.platform[s, 1], lw=0.8, label=_label(name, r))
        side.plot(r.t[s], r.platform[s, 2], lw=0.8, label=_label(name, r))
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("platform path, top view")
    side.set_xlabel("time (s)")
    side.set_ylabel("z (m)")
    side.set_title("platform height")
    for ax in (top, side):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    return save_figure(fig, path)


def plot_convergence(doc: dict, path: Path) -> Path:
    """Best training cost against evaluations, every start of every tuned controller.

    One panel per controller (log cost axis); a dot marks where each start came within
    1 % of its final best.
    """
    entries = doc["controllers"]
    fig, axes = _figure(1, len(entries), (5.0 * len(entries), 4.2), sharey=True)
    for ax, (label, entry) in zip(axes[0], entries.items(), strict=True):
        for start in entry["starts"]:
            steps = np.array(start["improvements"], dtype=float)
            if not np.isfinite(steps[:, 1]).any():
                continue
            evals = np.append(steps[:, 0], start["evaluations"])
            costs = np.append(steps[:, 1], steps[-1, 1])
            (line,) = ax.step(evals, costs, where="post", lw=1.0, label=start["label"])
            near = start["evaluations_to_1pct"]
            if near is not None:
                ax.plot(
                    near,
                    costs[np.searchsorted(evals, near, side="right") - 1],
                    "o",
                    ms=4,
                    color=line.get_color(),
                )
        ax.set_yscale("log")
        ax.set_xlabel("evaluations")
        flag = "" if entry["converged"] else " (NOT converged)"
        chosen = next((s["label"] for s in entry["starts"] if s.get("selected")), None)
        pick = f"; chosen: {chosen}" if chosen else ""
        ax.set_title(f"{label}: best {entry['train_cost']:.4g}{pick}{flag}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    protocol = doc["protocol"]
    if protocol.get("cost") == "score":
        axes[0, 0].set_ylabel(f"training cost: 1 / score on {protocol['split']}")
        trained = f"trained on {protocol['split']}, start chosen on {protocol['validation']}"
    else:
        axes[0, 0].set_ylabel(f"training cost: Σ motors {protocol['cost']} MSE")
        trained = f"trained on {protocol['trajectory']} ({protocol['error']} error)"
    fig.suptitle(
        f"tuning convergence: {protocol['optimizer']}, {protocol['starts']} starts, "
        f"{protocol['budget']} evaluations per controller, {trained}",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.94))  # the title above the panels, never cut off
    return save_figure(fig, path)


_TASKS: list[Callable[[], Path]] = []


def _run_task(i: int) -> str:
    return str(_TASKS[i]())


def render_study_figures(records, trajectory_name: str, folder: Path, jobs: int | None = None):
    """All figures of a study into `folder`: trajectory, torque and angle error per plant,
    platform path. Rendered in forked processes (the runs are shared, not copied)."""
    from ..physics.trajectories import get_trajectory

    ok = [(r.config.name, r.result) for r in records if r.status == "ok"]
    folder = Path(folder)
    tasks: list[Callable[[], Path]] = [
        lambda: plot_trajectory(get_trajectory(trajectory_name), folder / "trajectory.png")
    ]
    for plant in sorted({r.plant for _, r in ok}):
        group = [(n, r) for n, r in ok if r.plant == plant]
        tasks.append(lambda g=group, p=plant: plot_torque(g, folder / f"torque_{p}.png"))
        tasks.append(lambda g=group, p=plant: plot_angle_error(g, folder / f"angle_error_{p}.png"))
    if ok:
        tasks.append(lambda: plot_platform_path(ok, folder / "platform_path.png"))
    jobs = min(len(tasks), os.cpu_count() or 1) if jobs is None else max(1, jobs)
    if jobs == 1 or sys.platform != "linux":
        return [task() for task in tasks]
    _TASKS[:] = tasks  # before the workers fork: they inherit the tasks, not a copy by pickle
    try:
        with process_pool(jobs, start_method="fork") as pool:  # the tasks are closures
            return [Path(p) for p in pool.map(_run_task, range(len(tasks)))]
    finally:
        _TASKS.clear()


# --------------------------------------------------------------------------- studies


PLOT_METRICS = (
    ("mse_torque", "Σ torque MSE (N²·m²)"),
    ("mse_angle", "Σ angle MSE (rad²)"),
    ("max_overshoot_deg", "max overshoot (deg)"),
)
"""The panels of a study's plot unless it names its own (`Study.panels`)."""


_LOG_SCALED = (
    "mse_torque",
    "mse_angle",
    "iae_angle",
    "disturbance_iae_rad_s",
    "disturbance_peak_deviation_rad",
)
"""Summary columns plotted on a log axis (they span decades across controllers)."""


def plot_study(
    rows: list[dict[str, Any]],
    factor: str,
    title: str,
    path: Path,
    metrics: tuple[tuple[str, str], ...] = (),
) -> Path:
    """Three metrics against the study's factor, one line per controller: by default
    (`PLOT_METRICS`) torque MSE, angle MSE and overshoot (MSE, not SSE, so that different
    control periods compare)."""
    levels = list(dict.fromkeys(str(r[factor]) for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    metrics = list(metrics or PLOT_METRICS)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    fig.subplots_adjust(left=0.06, right=0.99, top=0.9, bottom=0.25, wspace=0.25)
    x = np.arange(len(levels))
    for ax, (key, label) in zip(axes, metrics, strict=True):
        for ctrl in controllers:
            y = [
                next(
                    (
                        r[key]
                        for r in rows
                        if r["controller"] == ctrl and str(r[factor]) == lv and r[key] is not None
                    ),
                    np.nan,
                )
                for lv in levels
            ]
            ax.plot(x, y, "o-", label=ctrl)
        ax.set_xticks(x, levels, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel(factor)
        ax.set_ylabel(label)
        positive = [r[key] for r in rows if r[key] is not None]
        if key in _LOG_SCALED and positive and min(positive) > 0:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_convergence_study(rows: list[dict[str, Any]], title: str, path: Path) -> Path:
    """Relative difference to the converged run against the step, per metric (worst
    case whose reference is converged), one line per integrator; and the wall time per run."""
    metrics = [
        ("rel_sse_torque", "torque SSE"),
        ("rel_sse_angle", "angle SSE"),
        ("rel_max_overshoot_deg", "max overshoot"),
        ("rel_platform_rms_error_mm", "platform RMS error"),
    ]
    steps = sorted({r["dt_ms"] for r in rows})
    integrators = list(dict.fromkeys(r["integrator"] for r in rows))
    fig, axes = plt.subplots(1, len(metrics) + 1, figsize=(19, 4.4))
    fig.subplots_adjust(left=0.05, right=0.99, top=0.86, bottom=0.14, wspace=0.3)
    for ax, (key, label) in zip(axes, metrics, strict=False):
        shown: list[float] = []
        for integrator in integrators:
            worst = [
                max(
                    (
                        r[key]
                        for r in rows
                        if r["dt_ms"] == dt and r["integrator"] == integrator and r.get(key)
                    ),
                    default=np.nan,
                )
                for dt in steps
            ]
            ax.plot(steps, worst, "o-", label=integrator)
            shown = [*shown, *worst]
        if np.nanmax(np.asarray(shown, dtype=float), initial=0.0) > 0:  # else all agree
            ax.set_yscale("log")
        ax.axhline(RTOL, color="k", lw=0.8, ls="--")
        ax.set_title(label)
        ax.grid(alpha=0.3, which="both")
    cost = axes[-1]
    for integrator in integrators:
        wall = [
            np.median(
                [
                    r["wall_time_s"]
                    for r in rows
                    if r["dt_ms"] == dt and r["integrator"] == integrator and r["status"] == "ok"
                ]
                or [np.nan]
            )
            for dt in steps
        ]
        cost.plot(steps, wall, "o-", label=integrator)
    cost.set_yscale("log")
    cost.set_title("wall time per run (s, median)")
    cost.grid(alpha=0.3, which="both")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(steps, [f"{dt:g}" for dt in steps])
        ax.xaxis.set_minor_locator(plt.NullLocator())
        ax.set_xlabel("physics step (ms)")
    axes[0].set_ylabel("relative difference to the converged run (worst case)")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def _entry_name(doc: dict[str, Any]) -> str:
    """A short name of a scored entry: its tuning label's head, or its spec without the
    folders of a file path (a legend never carries an absolute path)."""
    entry = doc.get("entry")
    if isinstance(entry, dict) and entry.get("controller"):
        seed = f" s{entry['seed']}" if entry.get("seed") is not None else ""
        return f"{Path(str(entry['controller'])).name} ({entry.get('objective')}{seed})"
    spec = str(doc["controller"])
    head, paren, _ = spec.partition("(")
    name = Path(head).name if "/" in head else head
    return name + ("(…)" if paren else "")


def plot_scores(doc: dict[str, Any], baselines: dict[str, dict[str, Any]], path: Path) -> Path:
    """A score as scores are compared: per condition with intervals, and error against
    effort beside the other entries.

    Left: the entry's score per condition (geometric mean over the condition's tasks, log
    scale) with its 95 % interval (a bootstrap over those tasks), each other entry's as a
    grey tick. Right: error (1 / overall score) against effort (mean electrical energy
    per task) of every entry, the Pareto front of the lower-left drawn; this entry in
    colour.

    Parameters
    ----------
    doc : dict
        A score document (`bench.score.score_document`).
    baselines : dict
        Name → score document of the same suite version (may be empty).
    path : Path
        The PNG to write.
    """
    fig, (ax, pareto) = plt.subplots(
        1, 2, figsize=(12.0, 4.8), gridspec_kw={"width_ratios": [1.6, 1.0]}
    )
    fig.subplots_adjust(left=0.07, right=0.98, top=0.86, bottom=0.2, wspace=0.3)
    _plot_conditions(ax, doc, baselines)
    _plot_pareto(pareto, doc, baselines)
    return save_figure(fig, path)


def _logs_by_condition(doc: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per condition, the log of each task's score (a failed task at the floor)."""
    from .score import SCORE_FLOOR

    out: dict[str, list[float]] = {}
    for t in doc["tasks"]:
        s = t.get("score") if t.get("status") == "ok" else None
        ok = isinstance(s, int | float) and np.isfinite(s)
        out.setdefault(t["condition"], []).append(
            np.log(max(s, SCORE_FLOOR) if ok else SCORE_FLOOR)
        )
    return {c: np.array(v) for c, v in out.items()}


def _effort(doc: dict[str, Any]) -> float | None:
    """Mean electrical energy per task (J), or None where a task has none."""
    e = [t["summary"].get("electrical_energy_j") for t in doc["tasks"] if t.get("summary")]
    return float(np.mean(e)) if e and all(isinstance(v, int | float) for v in e) else None


def _geometric_interval(logs: np.ndarray) -> tuple[float, float, float]:
    """(geometric mean, 95 % interval low, high) of scores given by their logs: a
    percentile bootstrap of the mean log (no interval for one task or equal ones)."""
    from scipy.stats import bootstrap

    centre = float(np.exp(logs.mean()))
    if logs.size < 2 or np.ptp(logs) == 0:
        return centre, centre, centre
    ci = bootstrap(
        (logs,), np.mean, n_resamples=2000, method="percentile", rng=np.random.default_rng(0)
    ).confidence_interval
    return centre, float(np.exp(ci.low)), float(np.exp(ci.high))


def _plot_conditions(ax, doc: dict[str, Any], baselines: dict[str, dict[str, Any]]) -> None:
    """The entry's score per condition with its interval, the others' as grey ticks."""
    from .score import SCORE_FLOOR

    mine = _logs_by_condition(doc)
    conditions = list(mine)
    x = np.arange(len(conditions))
    centre, low, high = np.array([_geometric_interval(mine[c]) for c in conditions]).T
    name = _entry_name(doc)
    ax.bar(x, centre, 0.6, color="C0", alpha=0.85, label=name)
    ax.errorbar(
        x,
        centre,
        yerr=[centre - low, high - centre],
        fmt="none",
        ecolor="k",
        capsize=3,
        lw=1,
        label="95 % interval over the tasks",
    )
    for k, other in enumerate(baselines.values()):
        theirs = _logs_by_condition(other)
        ys = [float(np.exp(theirs[c].mean())) if c in theirs else np.nan for c in conditions]
        ax.plot(x, ys, "_", color="0.45", ms=18, mew=1.2, label="other entries" if k == 0 else None)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_yscale("log")
    ax.set_xticks(x, conditions, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(
        f"score (reference {doc['reference']['controller']} = 1; failed = {SCORE_FLOOR:g})"
    )
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="best")
    total = doc.get("score")
    ax.set_title(
        f"{name} on {doc['suite']['name']}: score per condition"
        + (f" (overall {total:.3f})" if total is not None else ""),
        fontsize=10,
    )


def _plot_pareto(ax, doc: dict[str, Any], baselines: dict[str, dict[str, Any]]) -> None:
    """Error (1 / score) against effort of every entry, the lower-left front drawn."""
    points = []
    for label, d in {
        _entry_name(doc): doc,
        **{_entry_name(o): o for o in baselines.values()},
    }.items():
        e, score = _effort(d), d.get("score")
        if e is not None and score:
            points.append((label, 1.0 / score, e, d is doc))
    best, front = np.inf, []
    for p in sorted(points, key=lambda p: (p[1], p[2])):
        if p[2] < best:
            best = p[2]
            front.append(p)
    if len(front) > 1:
        ax.plot(
            [p[1] for p in front],
            [p[2] for p in front],
            "-",
            color="0.7",
            lw=1,
            label="Pareto front",
        )
    for label, err, e, is_mine in points:
        ax.plot(err, e, "o", color="C0" if is_mine else "0.45", ms=7 if is_mine else 5)
        ax.annotate(label, (err, e), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("error: 1 / score (reference = 1)")
    ax.set_ylabel("effort: electrical energy per task (J)")
    ax.set_title("error against effort (lower left is better)", fontsize=10)
    ax.grid(alpha=0.3)
    if len(front) > 1:
        ax.legend(fontsize=7)
