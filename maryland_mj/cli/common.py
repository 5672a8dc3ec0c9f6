"""What the commands share: options, the timing split, running and writing sets of runs.

Choice lists come from the registries they describe (plants, motors, variants,
trajectories, controllers), never retyped here; the run options from `RunSettings`' fields.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from ..bench.registry import BUILTIN
from ..simulation import PLANTS, RunSettings

FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def choices(names) -> str:
    """`a, b, c` for help texts."""
    return ", ".join(names)


CONTROLLER_HELP = (
    f"built-in names ({choices(BUILTIN)}) or module:Class / file.py:Class, each optionally "
    "NAME(key=value, ...); comma-separated"
)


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


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def add_jobs_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--jobs", type=positive_int, default=None, help="parallel processes (default: all cores)"
    )


def add_serve_options(p: argparse.ArgumentParser) -> None:
    """--web-port, --grpc-port, --bind: where the Rerun web viewer is served."""
    from ..bench.viewing import BIND, GRPC_PORT, WEB_PORT

    p.add_argument("--web-port", type=int, default=WEB_PORT, help="HTTP port of the web viewer")
    p.add_argument(
        "--grpc-port", type=int, default=GRPC_PORT, help="port of the gRPC server feeding it"
    )
    p.add_argument("--bind", default=BIND, help="IP address to serve on (0.0.0.0: every interface)")


def add_output_options(p: argparse.ArgumentParser) -> None:
    """--out, --rerun, --spawn, --serve (and its ports), --no-figures, --jobs, --quiet."""
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--rerun", metavar="FILE.rrd", default=None, help="also write a Rerun recording")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer (with --rerun)")
    p.add_argument(
        "--serve",
        action="store_true",
        help="then serve the recording to a browser until Ctrl-C (with --rerun; no display needed)",
    )
    add_serve_options(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_jobs_option(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_run_options(p: argparse.ArgumentParser, *, skip: tuple[str, ...] = ()) -> None:
    """One option per `RunSettings` field but those in `skip`: its help, unit, choices
    and default come from the field (`simulation.settings`), so that every command that
    runs simulations offers every setting and a new field needs no code here.

    `run_overrides` gives back the ones given, as `RunSettings` keywords.
    """
    for f in dataclasses.fields(RunSettings):
        if f.name in skip:
            continue
        meta = f.metadata
        help = meta["help"] + (f" ({meta['unit']})" if meta["unit"] else "")
        default = f.default if f.default is not dataclasses.MISSING else None
        if default not in (None, ()):
            help += f" (default: {default})"
        flag = "--" + f.name.replace("_", "-")
        kind = meta["cli"]
        if kind == "sensors":
            add_sensor_options(p)
        elif kind == "json":
            p.add_argument(
                "--disturbance" if f.name == "disturbances" else flag,
                action="append" if f.name == "disturbances" else "store",
                dest=f.name,
                default=None,
                metavar="JSON",
                help=help
                + ": JSON text, or a .json/.toml file holding it"
                + (" (repeatable)" if f.name == "disturbances" else ""),
            )
        elif kind == "file":
            p.add_argument(flag, default=None, metavar="FILE", help=help)
        else:
            numeric = meta["unit"] is not None
            choices = list(meta["choices"]) if meta["choices"] is not None else None
            p.add_argument(
                flag, default=None, type=float if numeric else str, choices=choices, help=help
            )


def run_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The `RunSettings` fields given on the command line (`add_run_options`), read:
    parameter files loaded, JSON parsed, the sensor options gathered into one table."""
    from ..physics.params import Params

    out: dict[str, Any] = {}
    for f in dataclasses.fields(RunSettings):
        kind = f.metadata["cli"]
        if kind == "sensors":
            value = sensor_settings(args)
        else:
            value = getattr(args, f.name, None)
        if value is None:
            continue
        if kind == "file":
            value = Params.from_file(value)
        elif kind == "json" and f.name == "disturbances":
            value = [d for text in value for d in _json_tables(text, "--disturbance")]
        elif kind == "json":
            (value,) = _json_tables(value, "--" + f.name.replace("_", "-"))
        out[f.name] = value
    return out


def run_settings(args: argparse.Namespace, **fixed: Any) -> RunSettings:
    """`RunSettings` from the command line's options (and `fixed` fields over them).

    A parameter file MuJoCo cannot compile is named in the error.
    """
    overrides = run_overrides(args)
    try:
        return RunSettings(**{**overrides, **fixed})
    except ValueError as exc:
        if "MuJoCo cannot compile" in str(exc):
            files = [getattr(args, k, None) for k in ("params", "nominal_params")]
            given = [f for f in files if f]
            if given:
                raise ValueError(f"parameter file {given[0]}: {exc}") from None
        raise


def add_sensor_options(p: argparse.ArgumentParser) -> None:
    """--encoder-counts, --velocity, --delay, --pwm-bits: the rig's sensors and amplifier."""
    from ..physics.sensors import VELOCITY_SOURCES

    p.add_argument("--encoder-counts", type=int, default=None, help="encoder counts per revolution")
    p.add_argument(
        "--velocity",
        default=None,
        choices=VELOCITY_SOURCES,
        help="measured speed (default: difference with an encoder, else tachometer)",
    )
    p.add_argument(
        "--delay", type=float, default=None, help="measurement delay (s), whole control periods"
    )
    p.add_argument("--pwm-bits", type=int, default=None, help="PWM amplifier resolution (bits)")


def sensor_settings(args: argparse.Namespace) -> dict | None:
    """The sensor options as `RunSettings(sensors=...)` takes them; None where none is set."""
    from ..physics.sensors import SENSOR_KEYS

    sensors = {key: getattr(args, key, None) for key in SENSOR_KEYS}
    sensors = {key: value for key, value in sensors.items() if value is not None}
    return sensors or None


def add_deviation_option(p: argparse.ArgumentParser) -> None:
    """--deviation-from: how the disturbance metrics measure a run's deviation."""
    from ..bench.metrics import DEVIATION_REFERENCES

    p.add_argument(
        "--deviation-from",
        default="start",
        choices=list(DEVIATION_REFERENCES),
        help="what the disturbance metrics measure the deviation from: "
        + "; ".join(f"{k}: {v}" for k, v in DEVIATION_REFERENCES.items()),
    )


def _json_tables(text: str, option: str) -> list:
    """One JSON option's value: JSON text, or a .json/.toml file (a list, or a table with a
    "disturbances" list), as a list of what it holds."""
    import json

    from ..documents import read_document

    if text.lstrip().startswith(("{", "[")):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{option} is not valid JSON ({exc}): {text!r}") from None
    else:
        path = Path(text)
        if path.suffix == ".toml":
            doc = read_document(path, f"{option} file", fmt="toml")
        else:
            try:
                doc = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise ValueError(f"{option} file {text}: {exc}") from None
        if isinstance(doc, dict) and set(doc) == {"disturbances"}:
            doc = doc["disturbances"]
    return doc if isinstance(doc, list) else [doc]


PLANT_HELP = f"{choices(PLANTS)}, or several comma-separated"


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
