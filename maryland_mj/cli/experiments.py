"""Commands built from many runs: tune, study, sweep."""

from __future__ import annotations

import argparse
import functools
import glob
import inspect
import sys
import time
import typing
from pathlib import Path

from ..bench.executors import EXECUTORS
from ..experiments.studies import STUDIES, Study
from ..experiments.tuning import HELDOUT
from .common import Failed, Timer, WritingFailed, print_random_heldout
from .options import FORMATTER, add_jobs_option, add_run_options, run_settings


@functools.cache
def _knob_types() -> dict[str, type]:
    """The type each `Protocol` field's option reads: its annotation without None (a
    tuple: a list of names). Once per process: the annotations are evaluated here."""
    from ..experiments.tuning import Protocol

    types = {}
    for name, hint in typing.get_type_hints(Protocol).items():
        base = next((t for t in typing.get_args(hint) if t is not type(None)), hint)
        types[name] = typing.get_origin(base) or base
    return types


def add_protocol_options(p: argparse.ArgumentParser) -> None:
    """One option per `Protocol` field (`Protocol.knobs`): its names, help, choices and
    default come from the field, so that a new field is an option of `tune` with no code
    here. A field whose default depends on the objective (None) is left to `Protocol`."""
    from ..experiments.tuning import Protocol

    for f in Protocol.knobs():
        meta, kind = f.metadata, _knob_types()[f.name]
        flags = meta["flags"] or ("--" + f.name.replace("_", "-"),)
        if kind is tuple:  # names, as one comma-separated text ('' for none)
            p.add_argument(*flags, dest=f.name, default=None, metavar="NAMES", help=meta["help"])
            continue
        choices = list(meta["choices"]) if meta["choices"] is not None else None
        p.add_argument(
            *flags, dest=f.name, type=kind, default=f.default, choices=choices, help=meta["help"]
        )


def _protocol(args: argparse.Namespace):
    """The `Protocol` of `tune`'s options (`add_protocol_options`) and run options."""
    from ..experiments.tuning import Protocol

    values = {f.name: getattr(args, f.name) for f in Protocol.knobs()}
    for name, value in values.items():
        if value is not None and _knob_types()[name] is tuple:
            values[name] = tuple(item.strip() for item in value.split(",") if item.strip())
    return Protocol(**values, settings=run_settings(args))


def _print_tuning(doc: dict) -> None:
    for label, entry in doc["controllers"].items():
        gains = ", ".join(f"{k}={v:.4g}" for k, v in entry["gains"].items())
        flags = []
        if entry["at_bound"]:
            flags.append(f"AT BOUND: {', '.join(entry['at_bound'])}")
        if not entry["converged"]:
            flags.append("NOT CONVERGED")
        flags += entry["notes"]
        costs = ", ".join(f"{s['best_cost']:.4g}" for s in entry["starts"])
        near = f"{entry['starts_near_best']}/{len(entry['starts'])} starts within 1 % of the best"
        print(
            f"{label}: {gains}\n  train cost {entry['train_cost']:.6g} "
            f"({entry['evaluations']} evaluations; starts: {costs}; {near})"
            f"{'  ' + '; '.join(flags) if flags else ''}"
        )
        if "validation" in entry["heldout"]:
            train, val = entry["train_metrics"], entry["heldout_metrics"]["validation"]
            print(
                f"  score {train['score']:.4g} on the training split, {val['score']:.4g} on "
                f"the validation split (failed tasks: {len(train['failed'])}, {len(val['failed'])})"
            )
        else:
            heldout = ", ".join(
                f"{case} {cost:.4g}" if cost is not None else f"{case} failed"
                for case, cost in entry["heldout"].items()
                if case in HELDOUT
            )
            print(f"  held out: {heldout}")
        check = entry.get("physics_check")
        if check and check["max_relative_error"] is not None:
            ref = check["reference"]
            print(
                f"  physics check: costs within {check['max_relative_error']:.2g} of "
                f"{ref['integrator']} at {ref['dt'] * 1e3:g} ms (tolerance {check['tolerance']:g})"
            )
    for c in doc["comparisons"]:
        if "validation_cost_ratio" in c:
            print(
                f"cost {c['special_case']}/{c['general']}: training {c['train_cost_ratio']:.4f}, "
                f"validation {c['validation_cost_ratio']:.4f} (score {c['general']}/"
                f"{c['special_case']})"
            )
            continue
        ratios = ", ".join(
            f"{case} {r:.3f}" for case, r in c["sse_torque_ratio"].items() if r and case in HELDOUT
        )
        print(f"torque SSE {c['special_case']}/{c['general']}: {ratios}")
        print_random_heldout(c, doc["protocol"])


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune controllers under one protocol (cost, budget, starts, training trajectory)."""
    from .. import signals
    from ..bench.outputs import check_output_folder, publish
    from ..bench.registry import split_specs
    from ..experiments import tuning

    out = Path(args.gains)
    if out.is_dir():
        raise ValueError(f"--gains {out} is a folder; give a file name")
    check_output_folder(out.parent, "--gains's folder")
    protocol = _protocol(args)

    def progress(line: str) -> None:
        if not args.quiet:
            print(f"  {line}", file=sys.stderr)

    timer = Timer()
    try:
        doc = tuning.tune(
            split_specs(args.controllers),
            protocol,
            executor=args.executor,
            jobs=args.jobs,
            address=args.scheduler,
            progress=progress,
            reuse=args.reuse,
        )
    except tuning.TuningFailed as exc:  # a controller raised, or a worker died: exit 1
        signals.raise_pending()  # unless the command's own signal took the worker down
        raise Failed(str(exc)) from exc
    plot = out.with_name(f"{out.stem}_convergence.png")
    plot_failed: list[str] = []

    def write(tmp: Path) -> None:
        tuning.save(doc, tmp / out.name)
        if args.no_figures:
            return
        from ..bench.plots import plot_convergence

        try:  # a plot that fails must not lose the tuning: the file goes in without it
            plot_convergence(doc, tmp / plot.name)
        except (OSError, ValueError) as exc:
            plot_failed.append(str(exc))

    try:  # one set: the old plot goes as the new tuning comes in, never beside it
        publish(out.parent, write, out.name, [glob.escape(plot.name)])
    except (OSError, ValueError) as exc:  # after the searches: a failure, not bad input
        raise WritingFailed(f"writing the tuning to {out} failed: {exc}") from exc
    _print_tuning(doc)
    print(f"tuned gains saved to {out}")
    if plot_failed:
        raise WritingFailed(f"the convergence plot failed: {plot_failed[0]}")
    if not args.no_figures:
        print(f"convergence: {plot}")
    print(timer.summary())
    _print_unconverged(doc)
    return 0


def _print_unconverged(doc: dict) -> None:
    """Name the tuned controllers that did not converge (the file is written and says so;
    a small budget is no failure)."""
    unconverged = [label for label, e in doc["controllers"].items() if not e["converged"]]
    if unconverged:
        print(
            f"not converged: {', '.join(unconverged)} (see the notes above; a larger "
            "--budget or more --starts)"
        )


def _run_cases(study: Study, store: Path, args: argparse.Namespace) -> list[dict]:
    from ..bench.progress import Progress
    from ..experiments.sweep import run_sweep

    bar = Progress(len(study.cases), enabled=not args.quiet)

    def progress(done: int, total: int, entry: dict) -> None:
        bar.step(entry.get("name", ""), entry.get("status", ""), entry.get("wall_time_s"), done)

    return run_sweep(
        study.cases,
        store,
        executor=args.executor,
        jobs=args.jobs,
        address=args.scheduler,
        progress=progress,
        retry_failed=args.retry_failed,
        notice=lambda line: print(line, file=sys.stderr),
        fresh=args.fresh,
    )


def _write_summary(
    study: Study, folder: Path, entries: list[dict], rows: list[dict], findings: dict
) -> None:
    from ..bench.outputs import atomic_write, csv_text, write_json
    from ..bench.provenance import versions

    doc = {
        "study": study.name,
        "description": study.description,
        "versions": versions(),
        "cases": entries,
        "summary": rows,
    }
    if findings:
        doc["findings"] = findings
    write_json(folder / "summary.json", doc)
    header = list(rows[0])
    table = csv_text(header, ([r.get(k) for k in header] for r in rows))
    atomic_write(folder / "summary.csv", table.encode())


def run_study(study: Study, args: argparse.Namespace, source: str | None = None) -> int:
    """Run (or resume) a study's cases, print its table, write its summary and plot;
    `source` (the sweep file) is named in a bad case's message."""
    from ..bench.outputs import check_output_folder, publish
    from ..experiments.sweep import validate_cases

    timer = Timer()
    try:
        validate_cases(study.cases)  # everything is checked before anything is touched
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}" if source else str(exc)) from None
    folder = check_output_folder(Path(check_output_folder(args.out)) / study.name)
    store = folder / "cases.jsonl"  # made, or emptied by --fresh, once the executor is ready
    t0 = time.perf_counter()
    entries = _run_cases(study, store, args)
    timer.add("cases", time.perf_counter() - t0)
    rows = study.rows(entries)
    print(f"study '{study.name}': {study.description}")
    print(study.table(rows))
    findings = study.findings(rows)
    figure_name = f"{study.name}.png"

    def write(scratch: Path) -> None:  # summary and figure replace the old ones together
        _write_summary(study, scratch, entries, rows, findings)
        if not args.no_figures:
            t0 = time.perf_counter()
            study.plot(rows, scratch / figure_name)
            timer.add("figure", time.perf_counter() - t0)

    publish(folder, write, "summary.json", (figure_name,))
    figure = "" if args.no_figures else f", {figure_name}"
    print(f"wrote {folder}/ (cases.jsonl, summary.json, summary.csv{figure})")
    print(timer.summary())
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:
        print(f"FAILED {r['name']}: {r['reason']}", file=sys.stderr)
    return 1 if failed else 0


def cmd_study(args: argparse.Namespace) -> int:
    """A built-in robustness study."""
    make = STUDIES[args.name]
    options = {"duration": args.duration}
    if args.controllers is not None:
        if "controllers" not in inspect.signature(make).parameters:
            raise ValueError(f"--controllers: study {args.name!r} has a fixed set of controllers")
        from ..bench.registry import split_specs

        options["controllers"] = split_specs(args.controllers)
        if not options["controllers"]:
            raise ValueError("--controllers names no controller")
    return run_study(make(**options), args)


def cmd_sweep(args: argparse.Namespace) -> int:
    """A user's sweep described in a TOML file."""
    from ..experiments.sweep_file import load_sweep_file

    return run_study(load_sweep_file(args.file), args, source=args.file)


def _add_sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results", help="output folder (a subfolder per study)")
    p.add_argument("--executor", default="process", choices=list(EXECUTORS))
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    add_jobs_option(p)
    p.add_argument("--fresh", action="store_true", help="discard stored cases, run all again")
    p.add_argument(
        "--retry-failed", action="store_true", help="rerun stored cases that failed, too"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the plot")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


LEARN_BASE = "benchmark_seed0.json:stiff_pid"
"""`learn`'s default base controller: the score-tuned PID of tuning seed 0."""


def _base_spec(text: str) -> str:
    """A base controller's spec from `--base`: a spec, or TUNING.json:LABEL (a path, or a
    committed tuning's name: `tuning.tuned_entry`)."""
    if ".json" not in text.split("(")[0]:
        from ..bench.registry import anchored_spec, build_controller

        build_controller(text)
        return anchored_spec(text)
    from ..experiments.tuning import tuned_entry

    return tuned_entry(text)[0]


def cmd_learn(args: argparse.Namespace) -> int:
    """Train the residual policy baseline (docs/controllers.md, "The learned baseline")."""
    from ..bench.outputs import check_output_folder

    for name in ("cpu_minutes", "validate_minutes"):
        value = getattr(args, name)
        if not (value > 0 and value < 1e5):
            raise ValueError(f"--{name.replace('_', '-')} must be in (0, 1e5), got {value!r}")
    if not 1 <= args.envs <= 1024:
        raise ValueError(f"--envs must be 1..1024, got {args.envs}")
    base = _base_spec(args.base)
    out = check_output_folder(args.out)
    try:
        from ..experiments.learning import train_residual
    except ImportError as exc:
        raise ValueError(
            f"learn needs the rl extra (pip install 'maryland-mj[rl]'): {exc}"
        ) from None
    timer = Timer()
    path = train_residual(
        base,
        out,
        seed=args.seed,
        cpu_budget_s=60.0 * args.cpu_minutes,
        validate_every_s=60.0 * args.validate_minutes,
        num_envs=args.envs,
        progress=None if args.quiet else print,
    )
    print(f"wrote {path} (score it: maryland-bench score {path})")
    print(timer.summary())
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add tune, learn, study and sweep to the subcommands."""
    p = sub.add_parser(
        "tune",
        help="tune controllers fairly: one cost, budget, starts and training trajectory",
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--controllers",
        default="pid,fopid",
        help="controllers to tune; each class declares its search_space",
    )
    add_protocol_options(p)
    add_run_options(p)
    p.add_argument("--gains", default="results/tuned.json", help="where to save the tuning")
    p.add_argument(
        "--reuse",
        action="append",
        default=None,
        metavar="TUNING.json",
        help="an earlier tuning of the same protocol but another --seed or --budget "
        "(repeatable): its deterministic starts (the hand-set ones, and any that stopped "
        "on its mesh within both budgets) are taken from it once they re-evaluate bit for "
        "bit; same result, less time",
    )
    p.add_argument("--executor", default="process", choices=list(EXECUTORS))
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    add_jobs_option(p)
    p.add_argument("--no-figures", action="store_true", help="skip the convergence plot")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser(
        "learn",
        help="train the residual policy baseline (PPO, needs the rl extra) on the training split",
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--base",
        default=LEARN_BASE,
        help="the classical controller the residual is added to: a spec or TUNING.json:LABEL",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of PPO and of the episodes")
    p.add_argument(
        "--cpu-minutes",
        type=float,
        default=30.0,
        help="CPU budget of the whole training, validations included",
    )
    p.add_argument(
        "--validate-minutes",
        type=float,
        default=5.0,
        help="CPU minutes between validations (checkpoint choice on the validation split)",
    )
    p.add_argument("--envs", type=int, default=16, help="episodes stepped in one batch")
    p.add_argument("--out", default="results/learn", help="folder for policy.npz, checkpoints/")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser(
        "study",
        help=f"robustness study: {', '.join(STUDIES)}",
        formatter_class=FORMATTER,
    )
    p.add_argument("name", choices=list(STUDIES))
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="s (default: each study's own; most run the paper trajectory's 15 s)",
    )
    p.add_argument(
        "--controllers",
        default=None,
        help="controller specs, comma-separated, for the studies that take them (convergence: "
        "default every built-in and tuned preset, on every built-in trajectory)",
    )
    _add_sweep_options(p)
    p.set_defaults(func=cmd_study)

    p = sub.add_parser(
        "sweep", help="a grid of runs described in a TOML file", formatter_class=FORMATTER
    )
    p.add_argument("file", help="sweep description (.toml), format in docs/sweeps.md")
    _add_sweep_options(p)
    p.set_defaults(func=cmd_sweep)
