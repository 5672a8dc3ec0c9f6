"""The command line's options: run options built from `RunSettings`' fields, output,
serving and parallelism options, and reading them back.

Choice lists come from the registries they describe (plants, motors, variants,
trajectories, controllers), never retyped here; the run options from `RunSettings`' fields
(help, unit, choices, default), so that a new field is an option of every command that
runs simulations.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from ..bench.registry import BUILTIN
from ..simulation import PLANTS, RunSettings
from ..simulation.settings import ModelCompileError


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's default-showing help, once: an option whose help states its default
    already (a resolved physics default, "the trajectory's"), or whose default is None or
    a flag's False, shows no second "(default: ...)"."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        # `is`, not `in`: a default of 0 equals False, and is shown
        if "default" in text or any(action.default is v for v in (None, False, argparse.SUPPRESS)):
            return text
        return super()._get_help_string(action)


FORMATTER = _Formatter


def choices(names) -> str:
    """`a, b, c` for help texts."""
    return ", ".join(names)


CONTROLLER_HELP = (
    f"built-in names ({choices(BUILTIN)}) or module:Class / file.py:Class, each optionally "
    "NAME(key=value, ...), or a tuning file's controller TUNING.json[:LABEL]; comma-separated"
)


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def jobs_count(text: str) -> int:
    """argparse type of --jobs: a whole number from 1 to `executors.max_jobs`."""
    from ..bench.executors import JOBS_PER_CORE, max_jobs

    value = positive_int(text)
    if value > max_jobs():
        raise argparse.ArgumentTypeError(
            f"expected at most {max_jobs()} ({JOBS_PER_CORE} per core of this machine), "
            f"got {text!r}"
        )
    return value


def add_jobs_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--jobs",
        type=jobs_count,
        default=None,
        help="parallel processes, never more than the runs (default: all cores)",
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
        flag, kind = _flag(f), meta["cli"]
        if kind == "sensors":
            add_sensor_options(p)
        elif kind in ("json", "json_list"):
            many = kind == "json_list"
            p.add_argument(
                flag,
                action="append" if many else "store",
                dest=f.name,
                default=None,
                metavar="JSON",
                help=help
                + ": JSON text, or a .json/.toml file holding it"
                + (" (repeatable)" if many else ""),
            )
        elif kind == "file":
            p.add_argument(flag, default=None, metavar="FILE", help=help)
        else:
            numeric = meta["unit"] is not None
            choices = list(meta["choices"]) if meta["choices"] is not None else None
            p.add_argument(
                flag, default=None, type=float if numeric else str, choices=choices, help=help
            )


def _flag(f: dataclasses.Field) -> str:
    """The option of a `RunSettings` field: its metadata's, else ``--field-name``."""
    return f.metadata["flag"] or "--" + f.name.replace("_", "-")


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
        elif kind == "json_list":
            value = [d for text in value for d in _json_tables(text, _flag(f))]
        elif kind == "json":
            tables = _json_tables(value, _flag(f))
            if len(tables) != 1:
                raise ValueError(f"{_flag(f)} takes one table, got {len(tables)}")
            (value,) = tables
        out[f.name] = value
    return out


def run_settings(args: argparse.Namespace, **fixed: Any) -> RunSettings:
    """`RunSettings` from the command line's options (and `fixed` fields over them).

    A parameter file MuJoCo cannot compile is named in the error (only the run's own
    parameters are compiled: the nominal ones are a model the controller is given).
    """
    overrides = run_overrides(args)
    try:
        return RunSettings(**{**overrides, **fixed})
    except ModelCompileError as exc:
        if getattr(args, "params", None) and "params" not in fixed:
            raise ValueError(f"parameter file {args.params}: {exc}") from None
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
    from ..documents import parse_document, read_value

    if text.lstrip().startswith(("{", "[")):
        doc = parse_document(text, option, "json")
    else:
        path = Path(text)
        if path.suffix not in (".json", ".toml"):
            raise ValueError(
                f"{option} takes JSON text ({{...}} or [...]) or a .json/.toml file, got {text!r}"
            )
        doc = read_value(path, f"{option} file")
        if isinstance(doc, dict) and set(doc) == {"disturbances"}:
            doc = doc["disturbances"]
    return doc if isinstance(doc, list) else [doc]


PLANT_HELP = f"{choices(PLANTS)}, or several comma-separated"
