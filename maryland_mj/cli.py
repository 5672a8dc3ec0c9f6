"""`maryland-bench`: the project's command line (also `python -m maryland_mj`).

Exit codes: 0 success; 1 a run failed or the regression check found drift; 2 bad
input (the message names what was wrong; nothing is written).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import __version__

DEFAULT_BASELINE = Path("benchmarks") / "baseline.json"


class Timer:
    """Wall-time split of a command (s)."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = {}
        self.start = time.perf_counter()

    def add(self, name: str, seconds: float) -> None:
        self.parts[name] = self.parts.get(name, 0.0) + seconds

    def summary(self) -> str:
        total = time.perf_counter() - self.start
        parts = ", ".join(f"{k} {v:.2f} s" for k, v in self.parts.items())
        return f"wall time {total:.2f} s ({parts})"


def _figures_for(records, trajectory_name, jobs):
    from . import plots

    def render(folder: Path) -> list[Path]:
        return plots.render_study_figures(records, trajectory_name, folder, jobs=jobs)

    return render


def _import_plotting() -> None:
    """Import matplotlib while the simulations run in worker processes."""
    from . import plots  # noqa: F401


def _finish(args, records, command: str, timer: Timer, trajectory_name: str, extra=None) -> int:
    from .study import write_outputs

    if args.rerun:
        from .recording import record_runs, view

        t0 = time.perf_counter()
        record_runs(records, args.rerun)
        timer.add("recording", time.perf_counter() - t0)
        print(f"Rerun recording: {args.rerun} (open it with: maryland-bench view {args.rerun})")
        if args.spawn:
            try:
                view(args.rerun, wait=False)
            except ValueError as exc:  # no viewer here: the recording is still there
                print(f"maryland-bench: warning: {exc}", file=sys.stderr)
    t0 = time.perf_counter()
    figures = None if args.no_figures else _figures_for(records, trajectory_name, args.jobs)
    written = write_outputs(Path(args.out), records, command, figures=figures, extra=extra)
    timer.add("figures and files", time.perf_counter() - t0)
    print(f"wrote {len(written)} files to {args.out}/ (metrics.json, metrics.csv, figures)")
    failed = [r for r in records if r.status != "ok"]
    for r in failed:
        print(f"FAILED {r.spec.name}: {r.reason}", file=sys.stderr)
    print(timer.summary())
    return 1 if failed else 0


def _simulate(specs, args, timer: Timer):
    from .study import run_all

    t0 = time.perf_counter()
    warm = None if args.no_figures else _import_plotting
    records = run_all(specs, jobs=args.jobs, progress=not args.quiet, while_waiting=warm)
    timer.add("simulation", time.perf_counter() - t0)
    timer.add("metrics", sum(r.metrics_time_s for r in records))
    return records


def _cmd_paper(args: argparse.Namespace) -> int:
    """The paper's study (Section V): PID and PI^λD^μ, coupled and decoupled plant."""
    from .params import Params
    from .report import paper_table
    from .study import paper_runs

    timer = Timer()
    params = Params.from_file(args.params).to_dict() if args.params else None
    if args.rerun:
        _check_rerun_target(args.rerun)
    records = _simulate(paper_runs(params), args, timer)
    for plant in ("mujoco", "decoupled"):
        print(paper_table(records, plant))
        print()
    return _finish(args, records, "maryland-bench paper", timer, "paper")


def _cmd_compare(args: argparse.Namespace) -> int:
    """Any controllers on any trajectory and plant(s)."""
    from .params import Params
    from .registry import split_specs
    from .report import runs_table
    from .study import RunSpec

    timer = Timer()
    params = Params.from_file(args.params).to_dict() if args.params else None
    plants = [p.strip() for p in args.plant.split(",") if p.strip()]
    specs = [
        RunSpec(
            controller=c,
            trajectory=args.trajectory,
            plant=plant,
            motor=args.motor,
            variant=args.variant,
            duration=args.duration,
            dt=args.dt,
            control_period=args.control_period,
            params=params,
        )
        for plant in plants
        for c in split_specs(args.controllers)
    ]
    if args.rerun:
        _check_rerun_target(args.rerun)
    records = _simulate(specs, args, timer)
    print(runs_table(records))
    print()
    return _finish(
        args, records, "maryland-bench " + " ".join(sys.argv[1:]), timer, args.trajectory
    )


def _check_rerun_target(path: str) -> None:
    from .recording import check_target

    check_target(path)


def _cmd_check(args: argparse.Namespace) -> int:
    """Rerun what the baseline covers; non-zero exit when a metric drifts."""
    from . import baseline
    from .study import run_all

    path = Path(args.baseline)
    if args.update_baseline:
        specs = baseline.baseline_runs() if not path.exists() else baseline.load(path)[0]
        records = run_all(specs, jobs=args.jobs, progress=not args.quiet)
        doc = baseline.make_baseline(records)
        baseline.write(path, doc)
        print(f"baseline rewritten: {path} ({len(records)} runs)")
        return 0
    specs, doc = baseline.load(path)
    records = run_all(specs, jobs=args.jobs, progress=not args.quiet)
    problems = baseline.compare(doc, records)
    if problems:
        print(f"regression check FAILED against {path}:")
        for p in problems:
            print(f"  {p}")
        return 1
    print(f"regression check passed: {len(records)} runs agree with {path} within tolerance")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    """Tune PID and FOPID with the same cost, budget and training trajectory."""
    from . import tuning

    out = Path(args.gains)
    if out.exists() and out.is_dir():
        raise ValueError(f"--gains {out} is a folder; give a file name")

    def progress(kind: str, iteration: int, cost: float) -> None:
        if not args.quiet:
            print(f"  {kind}: iteration {iteration}, best cost {cost:.6g}", file=sys.stderr)

    timer = Timer()
    doc = tuning.tune(
        error=args.error,
        budget=args.budget,
        trajectory=args.trajectory,
        cost=args.cost,
        jobs=args.jobs,
        progress=progress,
    )
    tuning.save(doc, out)
    for kind in ("pid", "fopid"):
        entry = doc[kind]
        gains = ", ".join(f"{k}={v:.4g}" for k, v in entry["gains"].items())
        print(
            f"{kind.upper():>5}: {gains}  cost {entry['start_cost']:.4g} -> {entry['cost']:.4g}"
            f" in {entry['evaluations']} evaluations ({entry['stopped']})"
        )
    print(f"tuned gains saved to {out}")
    print(timer.summary())
    return 0


def _cmd_tuned(args: argparse.Namespace) -> int:
    """Evaluate tuned gains on the paper trajectory next to the references."""
    from . import tuning
    from .report import runs_table
    from .study import RunSpec

    doc = tuning.load(Path(args.gains))
    err = doc["error"]
    tuned = {
        kind: tuning.controller_spec(kind, doc[kind]["gains"], err) for kind in ("pid", "fopid")
    }
    names = {"pid": f"tuned_pid_{err}", "fopid": f"tuned_fopid_{err}"}
    specs = [
        RunSpec(
            controller=tuned[k], trajectory=args.trajectory, name=f"{args.trajectory}_{names[k]}"
        )
        for k in ("pid", "fopid")
    ]
    specs += [
        RunSpec(controller=c, trajectory=args.trajectory)
        for c in ("model_based", "pid", "fopid", "pid_ff", "fopid_ff")
    ]
    timer = Timer()
    if args.rerun:
        _check_rerun_target(args.rerun)
    records = _simulate(specs, args, timer)
    print(runs_table(records))
    print()
    by_name = {r.spec.name: r for r in records}
    a, b = by_name[specs[0].name], by_name[specs[1].name]
    if a.status == b.status == "ok":
        ratio = sum(a.metrics["sse_torque"]) / sum(b.metrics["sse_torque"])
        angle = sum(a.metrics["sse_angle"]) / sum(b.metrics["sse_angle"])
        print(
            f"fair tuning ({err} error, trained on {doc['trajectory']}, {doc['budget']} evaluations"
            f" each): torque SSE PID/FOPID = {ratio:.3f}, angle SSE PID/FOPID = {angle:.3f}"
            " (the paper claims > 2 for torque)"
        )
    extra = {"tuned_gains": doc}
    return _finish(args, records, "maryland-bench tuned", timer, args.trajectory, extra=extra)


def _run_study(study, args: argparse.Namespace) -> int:
    import csv
    import io

    from .files import atomic_write, write_json
    from .studies import plot_study, summary_rows, summary_table
    from .study import Progress, versions
    from .sweep import run_sweep

    timer = Timer()
    folder = Path(args.out) / study.name
    store = folder / "cases.jsonl"
    if args.fresh and store.exists():
        store.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    bar = Progress(len(study.cases), enabled=not args.quiet)

    def progress(done: int, total: int, entry: dict) -> None:
        bar.step(entry.get("name", ""), entry.get("status", ""), entry.get("wall_time_s"), done)

    t0 = time.perf_counter()
    entries = run_sweep(
        study.cases,
        store,
        executor=args.executor,
        jobs=args.jobs,
        address=args.scheduler,
        progress=progress,
    )
    timer.add("cases", time.perf_counter() - t0)
    rows = summary_rows(entries)
    labels = [k for k in study.cases[0].labels]
    print(f"study '{study.name}': {study.description}")
    print(summary_table(rows, labels))
    doc = {
        "study": study.name,
        "description": study.description,
        "versions": versions(),
        "cases": entries,
        "summary": rows,
    }
    write_json(folder / "summary.json", doc)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(folder / "summary.csv", buf.getvalue().encode())
    if not args.no_figures:
        t0 = time.perf_counter()
        plot_study(
            rows, study.factor, f"{study.name}: {study.description}", folder / f"{study.name}.png"
        )
        timer.add("figure", time.perf_counter() - t0)
    print(
        f"wrote {folder}/ (cases.jsonl, summary.json, summary.csv"
        f"{'' if args.no_figures else f', {study.name}.png'})"
    )
    print(timer.summary())
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:
        print(f"FAILED {r['name']}: {r['reason']}", file=sys.stderr)
    return 1 if failed else 0


def _cmd_study(args: argparse.Namespace) -> int:
    """A built-in robustness study."""
    from .studies import STUDIES

    return _run_study(STUDIES[args.name](duration=args.duration), args)


def _cmd_sweep(args: argparse.Namespace) -> int:
    """A user's sweep described in a TOML file."""
    from .studies import load_sweep_file

    return _run_study(load_sweep_file(args.file), args)


def _sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results", help="output folder (a subfolder per study)")
    p.add_argument("--executor", default="process", choices=["sequential", "process", "dask"])
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    p.add_argument("--jobs", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--fresh", action="store_true", help="discard stored cases, run all again")
    p.add_argument("--no-figures", action="store_true", help="skip the plot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_model(args: argparse.Namespace) -> int:
    """Check the MuJoCo model against the Lagrangian oracle and time raw stepping."""
    import mujoco

    from .dynamics import inverse_dynamics, mujoco_inverse_dynamics
    from .model import VARIANTS, load_model, model_params
    from .params import Params
    from .trajectories import PaperTrajectory

    params = Params.from_file(args.params) if args.params else Params()
    model = load_model(params, variant=args.variant)
    prm = model_params(model)
    p, v, a = PaperTrajectory()(np.linspace(0.0, 15.0, 61))
    oracle = inverse_dynamics(p, v, a, prm)
    mj = mujoco_inverse_dynamics(model, p, v, a)
    rel = np.abs(mj - oracle).max() / np.abs(oracle).max()
    print(f"maryland-mj {__version__}, mujoco {mujoco.__version__}")
    print(f"model variant: {args.variant} ({VARIANTS[args.variant]})")
    print(
        f"oracle load torque on the paper trajectory: {oracle.min():.4f} .. {oracle.max():.4f} N·m"
    )
    print(f"MuJoCo inverse dynamics vs oracle: max relative difference {rel:.2e}")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[:] = inverse_dynamics(np.array(prm.home), np.zeros(3), np.zeros(3), prm)
    steps = int(2.0 / model.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    elapsed = time.perf_counter() - start
    closure = np.abs(data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]).max()
    print(
        f"held at home for 2 s: closure violation {closure:.2e} m; {steps / elapsed:,.0f} steps/s"
    )
    return 0 if (rel < 1e-5 or args.variant != "lumped") else 1


def _cmd_view(args: argparse.Namespace) -> int:
    """Open a saved Rerun recording in the viewer."""
    from .recording import view

    view(args.file)
    return 0


def _output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--rerun", metavar="FILE.rrd", default=None, help="also write a Rerun recording")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer (with --rerun)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="maryland-bench",
        description="Trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.",
        formatter_class=fmt,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "paper", help="the paper's PID vs PI^λD^μ study (Table II, figures)", formatter_class=fmt
    )
    p.add_argument("--params", default=None, help="TOML/JSON parameter file (e.g. Table I)")
    _output_options(p)
    p.set_defaults(func=_cmd_paper)

    p = sub.add_parser(
        "compare",
        help="any controllers on any trajectory",
        formatter_class=fmt,
        description="Controllers: built-in names (pid, fopid, stiff_pid, PID, FOPID) "
        "or module:Class / file.py:Class, each optionally NAME(key=value, ...); "
        "comma-separated.",
    )
    p.add_argument(
        "--controllers", required=True, help="e.g. 'pid,fopid,PID(kp=300,error=position)'"
    )
    p.add_argument("--trajectory", default="paper", help="paper, circle, helix, minjerk, hold")
    p.add_argument("--plant", default="mujoco", help="mujoco, decoupled, or both comma-separated")
    p.add_argument("--motor", default="python", choices=["python", "native"])
    p.add_argument("--variant", default="lumped", choices=["lumped", "uniform", "massive_bars"])
    p.add_argument("--duration", type=float, default=None, help="s (default: the trajectory's)")
    p.add_argument("--dt", type=float, default=0.0005, help="physics step (s)")
    p.add_argument("--control-period", type=float, default=0.001, help="controller period (s)")
    p.add_argument("--params", default=None, help="TOML/JSON parameter file")
    _output_options(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser(
        "check", help="regression check of the metrics against the baseline", formatter_class=fmt
    )
    p.add_argument("--baseline", default=str(DEFAULT_BASELINE), help="baseline file")
    p.add_argument("--update-baseline", action="store_true", help="rerun and rewrite the baseline")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "tune", help="tune PID and PI^λD^μ fairly by pattern search", formatter_class=fmt
    )
    p.add_argument("--error", default="speed", choices=["speed", "position"])
    p.add_argument("--budget", type=int, default=60, help="cost evaluations per controller")
    p.add_argument("--trajectory", default="minjerk", help="training trajectory (not the paper's)")
    p.add_argument(
        "--cost",
        default="torque",
        choices=["torque", "angle"],
        help="sum over motors of the MSE of this error",
    )
    p.add_argument("--gains", default="results/tuned.json", help="where to save the gains")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes per poll")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser(
        "tuned", help="evaluate tuned gains on the paper trajectory", formatter_class=fmt
    )
    p.add_argument("--gains", default="results/tuned.json", help="file written by `tune`")
    p.add_argument("--trajectory", default="paper")
    p.add_argument("--duration", type=float, default=None, help="s (default: the trajectory's)")
    _output_options(p)
    p.set_defaults(func=_cmd_tuned)

    p = sub.add_parser(
        "study", help="robustness study: payload, noise, mismatch, sampling", formatter_class=fmt
    )
    p.add_argument("name", choices=["payload", "noise", "mismatch", "sampling"])
    p.add_argument("--duration", type=float, default=None, help="s (default: 15, the paper's)")
    _sweep_options(p)
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser("sweep", help="a grid of runs described in a TOML file", formatter_class=fmt)
    p.add_argument("file", help="sweep description (.toml), see maryland_mj.studies")
    _sweep_options(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser(
        "model", help="check the MuJoCo model against the Lagrangian oracle", formatter_class=fmt
    )
    p.add_argument("--variant", default="lumped", choices=["lumped", "uniform", "massive_bars"])
    p.add_argument("--params", default=None, help="TOML/JSON parameter file (default: SPEC values)")
    p.set_defaults(func=_cmd_model)

    p = sub.add_parser("view", help="open a saved Rerun recording", formatter_class=fmt)
    p.add_argument("file", help="recording (.rrd)")
    p.set_defaults(func=_cmd_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"maryland-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("maryland-bench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
