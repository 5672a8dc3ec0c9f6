"""Commands that run a set of runs and report them: paper, compare, tuned, check."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..bench.provenance import engine_note
from ..bench.runs import PAPER_PLANTS
from ..physics.trajectories import TRAJECTORIES
from ..simulation import PLANTS
from .common import Timer, check_targets, finish, print_random_heldout, report_check, simulate_runs
from .options import (
    CONTROLLER_HELP,
    FORMATTER,
    PLANT_HELP,
    add_deviation_option,
    add_jobs_option,
    add_output_options,
    add_run_options,
    run_overrides,
    run_settings,
)

DEFAULT_BASELINE = Path("benchmarks") / "baseline.json"

REFERENCE_CONTROLLERS = ("model_based", "pid", "fopid", "pid_ff", "fopid_ff")
"""What `tuned` shows next to the tuned gains."""


def cmd_paper(args: argparse.Namespace) -> int:
    """The paper's study (Section V): PID and PI^λD^μ, coupled and decoupled plant."""
    from ..bench.report import PAPER_CAVEAT, paper_table, paper_verdict
    from ..bench.runs import paper_runs

    timer = Timer()
    settings = run_settings(args)
    check_targets(args)
    records = simulate_runs(paper_runs(settings), args, timer)
    print(PAPER_CAVEAT)
    print()
    for plant in PAPER_PLANTS:
        print(paper_table(records, plant))
        verdict = paper_verdict(records, plant)
        if verdict:
            print(verdict)
        print()
    return finish(args, records, "maryland-bench paper", timer, "paper")


def _plants(text: str) -> list[str]:
    plants = [p.strip() for p in text.split(",") if p.strip()]
    for plant in plants:
        if plant not in PLANTS:
            raise ValueError(f"unknown plant {plant!r}; choose one of {sorted(PLANTS)}")
    if not plants:
        raise ValueError(f"--plant names no plant; choose from {sorted(PLANTS)}")
    return plants


def cmd_compare(args: argparse.Namespace) -> int:
    """Any controllers on any trajectory and plant(s)."""
    from ..bench.registry import split_specs
    from ..bench.report import runs_table
    from ..bench.runs import RunConfig

    timer = Timer()
    by_plant = {plant: run_settings(args, plant=plant) for plant in _plants(args.plant)}
    controllers = [_resolved(c) for c in split_specs(args.controllers)]
    configs = [
        RunConfig(spec, args.trajectory, settings, deviation_from=args.deviation_from, **named)
        for settings in by_plant.values()
        for spec, named in controllers
    ]
    check_targets(args)
    records = simulate_runs(configs, args, timer)
    print(runs_table(records))
    print()
    command = "maryland-bench " + " ".join(sys.argv[1:])
    return finish(args, records, command, timer, args.trajectory)


def _resolved(item: str) -> tuple[str, dict]:
    """A controller of `--controllers`: a spec, or a tuning file's entry
    (``TUNING.json[:LABEL]``) as its spec and a run name that says what it is."""
    if ".json" not in item.split("(")[0]:
        return item, {}
    from ..bench.registry import spec_label
    from ..experiments.tuning import tuned_entry

    spec, entry = tuned_entry(item)
    seed = f"_seed{entry['seed']}" if entry.get("seed") is not None else ""
    return spec, {"name": f"{spec_label(entry['controller'])}_{entry['objective']}{seed}"}


def _tuned_configs(doc: dict, trajectory: str, settings, deviation_from: str):
    """The tuning's controllers and the references, on one trajectory, with `settings`
    (a `RunSettings`) for all."""
    from ..bench.registry import spec_label
    from ..bench.runs import RunConfig

    err = doc["protocol"]["error"]
    tuned = {
        label: RunConfig(
            entry["controller"],
            trajectory,
            settings,
            name=f"{trajectory}_tuned_{spec_label(label)}_{err}",
            deviation_from=deviation_from,
        )
        for label, entry in doc["controllers"].items()
    }
    references = [
        RunConfig(c, trajectory, settings, deviation_from=deviation_from)
        for c in REFERENCE_CONTROLLERS
    ]
    return tuned, references


def _print_ratios(doc: dict, records: dict) -> None:
    """Special case / nested family SSE ratios on this trajectory, as `tune` compared them."""
    protocol = doc["protocol"]
    for c in doc["comparisons"]:
        a, b = records[c["special_case"]], records[c["general"]]
        if not a.status == b.status == "ok":
            continue
        torque = sum(a.metrics["sse_torque"]) / sum(b.metrics["sse_torque"])
        angle = sum(a.metrics["sse_angle"]) / sum(b.metrics["sse_angle"])
        print(
            f"fair tuning ({protocol['error']} error, trained on {protocol['trajectory']}, "
            f"{protocol['budget']} evaluations each): torque SSE {c['special_case']}/"
            f"{c['general']} = {torque:.3f}, angle SSE = {angle:.3f} (the paper claims > 2 "
            "for torque)"
        )
        print_random_heldout(c, protocol)


def cmd_tuned(args: argparse.Namespace) -> int:
    """Evaluate tuned gains on the paper trajectory next to the references."""
    from ..bench.report import runs_table
    from ..experiments import tuning

    doc = tuning.load(Path(args.gains))
    note = engine_note(doc.get("versions"), args.gains)
    if note:
        print(note)
    # The rig, physics and plant the tuning was made on, but for what is given here.
    settings = tuning.protocol_settings(doc).replace(**run_overrides(args))
    tuned, references = _tuned_configs(doc, args.trajectory, settings, args.deviation_from)
    timer = Timer()
    check_targets(args)
    records = simulate_runs([*tuned.values(), *references], args, timer)
    print(runs_table(records))
    print()
    _print_ratios(doc, dict(zip(tuned, records, strict=False)))
    extra = {"tuned_gains": doc}
    return finish(args, records, "maryland-bench tuned", timer, args.trajectory, extra=extra)


def cmd_check(args: argparse.Namespace) -> int:
    """Rerun what the baseline covers; exit 1 when a metric drifts."""
    from ..bench import baseline
    from ..bench.outputs import check_output_folder
    from ..bench.runs import run_all

    path = Path(args.baseline)
    if args.update_baseline:
        check_output_folder(path.parent, "--baseline's folder")
        if path.is_dir():
            raise ValueError(f"--baseline {path} is a folder; give a file name")
        configs = (
            baseline.load(path, to_check=False)[0] if path.exists() else baseline.baseline_runs()
        )
        records = run_all(configs, jobs=args.jobs, progress=not args.quiet)
        baseline.write(path, baseline.make_baseline(records))
        print(f"baseline rewritten: {path} ({len(records)} runs)")
        return 0
    configs, doc = baseline.load(path)
    note = engine_note(doc.get("versions"), str(path))
    if note:
        print(note)
    records = run_all(configs, jobs=args.jobs, progress=not args.quiet)
    subject = f"{path} ({len(records)} runs)"
    passed = report_check("regression check", subject, baseline.compare(doc, records), not note)
    return 0 if passed else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add paper, compare, tuned and check to the subcommands."""
    p = sub.add_parser(
        "paper",
        help="the paper's PID vs PI^λD^μ study (Table II, figures)",
        formatter_class=FORMATTER,
    )
    add_run_options(p, skip=("plant",))  # the paper's study runs both plants
    add_output_options(p)
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser(
        "compare",
        help="any controllers on any trajectory",
        formatter_class=FORMATTER,
        description=f"Controllers: {CONTROLLER_HELP}.",
    )
    p.add_argument(
        "--controllers", required=True, help="e.g. 'pid,fopid,PID(kp=300,error=position)'"
    )
    p.add_argument("--trajectory", default="paper", choices=list(TRAJECTORIES))
    p.add_argument("--plant", default="mujoco", help=PLANT_HELP)
    add_run_options(p, skip=("plant",))
    add_deviation_option(p)
    add_output_options(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "tuned", help="evaluate tuned gains on the paper trajectory", formatter_class=FORMATTER
    )
    p.add_argument(
        "--gains",
        default="results/tuned.json",
        help="file written by `tune` (maryland_mj/tuned/tuned_speed.json is the committed one)",
    )
    p.add_argument("--trajectory", default="paper", choices=list(TRAJECTORIES))
    add_run_options(p)  # each defaults to the tuning's own (its rig, physics and plant)
    add_deviation_option(p)
    add_output_options(p)
    p.set_defaults(func=cmd_tuned)

    p = sub.add_parser(
        "check",
        help="regression check of the metrics against the baseline",
        formatter_class=FORMATTER,
    )
    p.add_argument("--baseline", default=str(DEFAULT_BASELINE), help="baseline file")
    p.add_argument("--update-baseline", action="store_true", help="rerun and rewrite the baseline")
    add_jobs_option(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_check)
