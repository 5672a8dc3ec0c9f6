"""What the commands share once their options are read: how a command fails, the timing
split, running a set of runs and writing what they give (tables, files, figures, the
recording), and the checks' verdicts. The options themselves are in `options`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


class Failed(Exception):
    """The command's work failed once it had started: exit 1 and one line, not bad input
    (exit 2 is for what is found before any work)."""


class WritingFailed(Failed):
    """Writing a command's results failed after its work was done."""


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
        return f"wall time {total:.2f} s" + (f" ({parts})" if parts else "")


def check_targets(args: argparse.Namespace) -> None:
    """Fail before any simulation if --out or --rerun cannot be written or --serve cannot
    serve (nothing is created)."""
    from ..bench.outputs import check_output_folder
    from ..bench.recording import check_target
    from ..bench.viewing import check_serve

    check_output_folder(args.out)

    if args.serve and not args.rerun:
        raise ValueError("--serve needs --rerun FILE.rrd (the recording to serve)")
    if args.rerun:
        check_target(args.rerun)
    if args.serve:
        check_serve(args.web_port, args.grpc_port, args.bind)


def serve_recording(args: argparse.Namespace, path: str) -> int:
    """Serve a recording with Rerun's web viewer until Ctrl-C (--web / --serve).

    Returns 0 when stopped by Ctrl-C, 1 when the server failed (one line on stderr).
    """
    from ..bench.viewing import serve

    def announce(line: str) -> None:
        print(line, flush=True)

    where = {"web_port": args.web_port, "grpc_port": args.grpc_port, "bind": args.bind}
    try:
        serve(path, announce=announce, **where)
    except RuntimeError as exc:
        print(f"maryland-bench: error: {exc}", file=sys.stderr)
        return 1
    return 0


def _import_plotting() -> None:
    """Import matplotlib while the simulations run in worker processes."""
    from ..bench import plots  # noqa: F401


def simulate_runs(configs, args: argparse.Namespace, timer: Timer):
    """Run the configs (all cores by default) and add their times to the timer."""
    from ..bench.runs import run_all

    t0 = time.perf_counter()
    warm = None if args.no_figures else _import_plotting
    records = run_all(configs, jobs=args.jobs, progress=not args.quiet, while_waiting=warm)
    timer.add("simulation", time.perf_counter() - t0)
    timer.add("metrics", sum(r.metrics_time_s for r in records))
    return records


def _record(args: argparse.Namespace, records, timer: Timer) -> None:
    from ..bench.recording import record_runs
    from ..bench.viewing import view

    t0 = time.perf_counter()
    record_runs(records, args.rerun)
    timer.add("recording", time.perf_counter() - t0)
    print(f"Rerun recording: {args.rerun} (open it with: maryland-bench view {args.rerun})")
    if args.spawn:
        try:
            view(args.rerun, wait=False)
        except ValueError as exc:  # no viewer here: the recording is still there
            print(f"maryland-bench: warning: {exc}", file=sys.stderr)


def finish(args, records, command: str, timer: Timer, trajectory: str, extra=None) -> int:
    """Write the recording, figures and metrics of a set of runs; exit code 1 if one failed."""
    from .. import signals
    from ..bench.outputs import write_outputs

    signals.raise_pending()  # no results are claimed for an interrupted command

    if args.rerun:
        _record(args, records, timer)
    t0 = time.perf_counter()
    figures = None
    if not args.no_figures:
        from ..bench import plots

        def figures(folder: Path) -> list[Path]:
            return plots.render_study_figures(records, trajectory, folder, jobs=args.jobs)

    written = write_outputs(Path(args.out), records, command, figures=figures, extra=extra)
    timer.add("figures and files", time.perf_counter() - t0)
    print(f"wrote {len(written)} files to {args.out}/ (metrics.json, metrics.csv, figures)")
    failed = [r for r in records if r.status != "ok"]
    for r in failed:
        print(f"FAILED {r.config.name}: {r.reason}", file=sys.stderr)
    print(timer.summary())
    served = serve_recording(args, args.rerun) if args.serve else 0
    return 1 if failed or served else 0


def print_random_heldout(comparison: dict, protocol: dict) -> None:
    """A tuning's special-case/general ratios over its random held-out set (median, 5–95 %)."""
    from ..experiments.tuning import RANDOM_PAYLOAD

    low, high = RANDOM_PAYLOAD
    for metric, what in (("cost", "training cost"), ("sse_angle", "angle SSE")):
        spread = comparison.get("random_heldout_ratio", {}).get(metric)
        if not spread or "median" not in spread:
            continue
        failed = f", {spread['failed']} failed" if spread["failed"] else ""
        print(
            f"{what} ratio {comparison['special_case']}/{comparison['general']} over "
            f"{spread['cases']} random held-out trajectories (payload x{low:g}-{high:g}{failed}): "
            f"median {spread['median']:.3f}, 5-95 % {spread['p5']:.3f}-{spread['p95']:.3f}"
        )


def report_check(what: str, subject: str, problems: list[str], exact: bool) -> bool:
    """Print a reproduction check's verdict (`check`, `score --check`); True if it passed."""
    if problems:
        print(f"{what} FAILED: {subject} does not reproduce:")
        for p in problems:
            print(f"  {p}")
        return False
    how = "bit for bit" if exact else "within the cross-engine tolerance"
    print(f"{what} passed: {subject} reproduces {how}")
    return True
