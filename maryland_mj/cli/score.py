"""`maryland-bench score`: a controller on a frozen suite, its scorecard, and `--check`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import Timer, WritingFailed, report_check
from .options import CONTROLLER_HELP, FORMATTER, add_jobs_option

DEFAULT_SCORES = Path("benchmarks") / "scores"
"""The committed scores of maryland-v1 (relative to the working folder); those of a later
suite version are in a folder of its name inside (`committed_scores`)."""


def committed_scores(suite_name: str) -> Path:
    """The folder of a shipped suite version's committed scores."""
    return DEFAULT_SCORES if suite_name == "maryland-v1" else DEFAULT_SCORES / suite_name


def _entry_label(doc: dict) -> str:
    """What a score file's controller is: its entry's label, else its spec."""
    entry = doc.get("entry")
    return entry["label"] if isinstance(entry, dict) else doc["controller"]


def scorecard(doc: dict) -> str:
    """A table: one row per trajectory, one column per condition, RMS error (mm) and the
    task's score; then the score per condition and overall."""
    tasks = doc["tasks"]
    conditions = list(dict.fromkeys(t["condition"] for t in tasks))
    trajectories = list(dict.fromkeys(t["name"].split("/")[0] for t in tasks))
    cell = {(t["name"].split("/")[0], t["condition"]): t for t in tasks}
    width = max(15, *(len(c) + 2 for c in conditions))
    lines = [
        f"{_entry_label(doc)} on {doc['suite']['name']}: platform RMS error (mm) [score = "
        f"{doc['reference']['controller']}'s error / this error]",
        "trajectory".ljust(12) + "".join(c.rjust(width) for c in conditions),
    ]
    for traj in trajectories:
        row = traj.ljust(12)
        for c in conditions:
            t = cell.get((traj, c))
            if t is None:
                text = "-"
            elif t["status"] != "ok":
                text = "FAILED [0]"
            else:
                s = "" if t["score"] is None else f" [{t['score']:.2f}]"
                text = f"{t['summary']['platform_rms_error_mm']:.3g}{s}"
            row += text.rjust(width)
        lines.append(row)
    by = doc["score_by_condition"]
    lines.append(
        "score".ljust(12)
        + "".join(("-" if by.get(c) is None else f"{by[c]:.3f}").rjust(width) for c in conditions)
    )
    overall = (
        "n/a (the suite has no frozen reference)"
        if doc["score"] is None
        else (f"{doc['score']:.4f}")
    )
    lines.append(
        f"overall score (geometric mean over {len(tasks)} tasks, failed tasks at "
        f"{doc['reference']['score_floor']:g}): {overall}"
    )
    if doc["failed"]:
        lines.append(f"failed tasks ({len(doc['failed'])}): {', '.join(doc['failed'])}")
    return "\n".join(lines)


def _baselines(folder: Path, doc: dict) -> dict[str, dict]:
    """The committed scores of the same suite version in `folder` (a missing folder or an
    unreadable file: none), by file name; the entry itself left out."""
    from ..documents import read_value

    out = {}
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            other = read_value(path, "score file")
        except ValueError:  # a bad file beside the committed ones draws nothing
            continue
        if (
            isinstance(other, dict)
            and other.get("suite") == doc["suite"]
            and isinstance(other.get("tasks"), list)
            and other.get("controller") != doc["controller"]
            and len(other["tasks"]) == len(doc["tasks"])
        ):
            out[path.stem] = other
    return out


def cmd_score(args: argparse.Namespace) -> int:
    """Score a controller on a suite (or `--check` a stored score)."""
    from ..bench import score
    from ..bench.outputs import check_output_folder
    from ..bench.registry import ControllerSpec
    from ..bench.suite import DEFAULT_SUITE, load_suite

    timer = Timer()
    if args.check:
        return _check_stored(args, timer)
    if args.controller is None:
        raise ValueError("give a CONTROLLER to score (or --check SCORE.json)")
    controller, entry = _scored_entry(args.controller)
    out = check_output_folder(args.out or "results")
    suite = load_suite(args.suite or DEFAULT_SUITE)
    spec = ControllerSpec.parse(controller)
    spec.check()  # a bad spec is bad input, before any run (its tasks share this check)
    tasks = None
    if args.tasks is not None:
        tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
        if not tasks:
            raise ValueError("--tasks names no task (leave it out to score the whole suite)")
    doc = score.score_suite(
        spec, suite, jobs=args.jobs, progress=not args.quiet, tasks=tasks, entry=entry
    )
    timer.add("simulation", sum(t["wall_time_s"] for t in doc["tasks"]))
    print(scorecard(doc))
    _publish_score(out, doc, args)
    print(timer.summary().replace("simulation", "simulation (summed over workers)"))
    for name in doc["failed"]:
        t = next(t for t in doc["tasks"] if t["name"] == name)
        print(f"FAILED {name}: {t['reason']}", file=sys.stderr)
    return 1 if doc["failed"] else 0


def _check_stored(args: argparse.Namespace, timer: Timer) -> int:
    """`score --check SCORE.json`: rerun a stored score as it was made; 0 if it reproduces."""
    from ..bench import score
    from ..bench.provenance import engine_note

    if args.controller is not None:
        raise ValueError("give a CONTROLLER or --check SCORE.json, not both")
    given = (("--tasks", args.tasks), ("--suite", args.suite), ("--out", args.out))
    ignored = [flag for flag, value in given if value is not None]
    if ignored:
        raise ValueError(
            f"--check reruns the stored score as it was made: {', '.join(ignored)} "
            "do not apply (it writes nothing)"
        )
    doc, suite = score.load_score(args.check)
    note = engine_note(doc["versions"], args.check)
    if note:
        print(note)
    problems, exact, notes = score.check_score(doc, suite, jobs=args.jobs, progress=not args.quiet)
    for line in notes:
        print(f"note: {line}")
    subject = f"{args.check} ({_entry_label(doc)} on {suite.name}, {len(doc['tasks'])} tasks)"
    if not report_check("score check", subject, problems, exact):
        return 1
    print(timer.summary())
    return 0


def _scored_entry(text: str) -> tuple[str, dict | None]:
    """(the controller spec to run, its leaderboard entry or None) of `score`'s CONTROLLER:
    a spec, a tuning file TUNING.json[:LABEL], or a policy file POLICY.npz."""
    head = text.split("(")[0]
    if ".json" in head:  # a tuning file (TUNING.json or TUNING.json:LABEL)
        from ..experiments.tuning import tuned_entry

        return tuned_entry(text)
    if head.endswith(".npz"):  # a policy file (maryland-bench learn)
        from ..bench.policies import policy_entry

        return policy_entry(text)
    if "," in head:
        raise ValueError("score takes one controller; run it once per controller")
    from ..bench.registry import anchored_spec

    anchored = anchored_spec(text)
    if anchored != text:  # a user's file: kept by its absolute path, shown as given
        return anchored, {"label": text, "track": "benchmark", "objective": None}
    return text, None


def _publish_score(out: Path, doc: dict, args: argparse.Namespace) -> None:
    """score.json and (unless --no-figures) scores.png into `out`, as one set or none: a
    failed plot leaves the previous score and figure as they were."""
    from ..bench.outputs import publish, write_json

    written = ["score.json"] + ([] if args.no_figures else ["scores.png"])

    def write(tmp: Path) -> None:
        write_json(tmp / "score.json", doc)
        if not args.no_figures:
            from ..bench.plots import plot_scores

            baselines = args.baselines or committed_scores(doc["suite"]["name"])
            plot_scores(doc, _baselines(Path(baselines), doc), tmp / "scores.png")

    try:
        publish(out, write, "score.json", ["scores.png"])
    except (OSError, ValueError) as exc:
        raise WritingFailed(f"writing the score to {out} failed: {exc}") from exc
    print(f"wrote {', '.join(written)} to {out}/")


def cmd_leaderboard(args: argparse.Namespace) -> int:
    """Rank every stored score of a suite version (a Markdown table on stdout)."""
    from ..bench.leaderboard import leaderboard, probability_of_improvement, read_scores
    from ..bench.suite import load_suite

    suite = load_suite(args.suite, check_reachable=False)
    if args.scores is None:
        args.scores = str(committed_scores(suite.name))
    scores = read_scores(args.scores)
    by_stem = {path.stem: doc for path, doc in scores}
    pairs = []
    for pair in args.versus or []:
        names = pair.split(",")
        if len(names) != 2 or any(n not in by_stem for n in names):
            raise ValueError(
                f"--versus {pair!r}: give two score files' names (without .json) of "
                f"{args.scores}: {', '.join(sorted(by_stem))}"
            )
        pairs.append(names)
    print(leaderboard(scores, suite))  # refuses a suite that is not a test suite
    for a, b in pairs:
        p, low, high = probability_of_improvement(by_stem[a], by_stem[b], suite)
        print(
            f"\nP({a} scores higher than {b} on a task) = {p:.3f} "
            f"[{low:.3f}, {high:.3f}] ({len(suite.tasks)} tasks; ties count 1/2)"
        )
    return 0


def cmd_suite(args: argparse.Namespace) -> int:
    """Make a new suite version: print its digest, or freeze its reference's numbers."""
    from ..bench import score
    from ..bench.suite import load_suite, suite_path, tasks_digest
    from ..documents import read_document

    path = suite_path(args.file)
    if args.action == "digest":
        # The digest of what the file's tasks compute, whatever its own `digest` line says.
        doc = read_document(path, "suite file", fmt="toml")
        from ..bench.suite import build_tasks

        print(tasks_digest(build_tasks(path, doc)))
        return 0
    suite = load_suite(path)
    if suite.reference_rms_mm:
        raise ValueError(f"suite file {path} is frozen already: new numbers are a new version")
    doc = score.score_suite(suite.reference_controller, suite, jobs=args.jobs, progress=True)
    from ..bench.suite import freeze_reference

    freeze_reference(path, doc)
    print(f"froze {suite.reference_controller}'s {len(doc['tasks'])} task errors into {path}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add score, leaderboard and suite to the subcommands."""
    from ..bench.suite import DEFAULT_SUITE

    p = sub.add_parser(
        "score",
        help="score one controller on a frozen task suite (scorecard, score.json)",
        formatter_class=FORMATTER,
        description=f"CONTROLLER: {CONTROLLER_HELP} (one only), or a tuning file "
        "TUNING.json[:LABEL] written by `tune` (its entry, labelled by how it was tuned), "
        "or a policy file POLICY.npz written by `learn` (its entry: what was trained, at "
        "what cost). "
        "The score is defined in docs/metrics.md (Scores).",
    )
    p.add_argument("controller", nargs="?", default=None, metavar="CONTROLLER")
    p.add_argument(
        "--suite", default=None, help=f"a shipped suite or a suite file (default: {DEFAULT_SUITE})"
    )
    p.add_argument(
        "--out", default=None, help="output folder (score.json, scores.png; default: results)"
    )
    p.add_argument(
        "--check",
        metavar="SCORE.json",
        default=None,
        help="rerun a stored score and say whether it reproduces",
    )
    p.add_argument(
        "--baselines",
        default=None,
        help="folder of committed scores drawn next to this one (default: the suite's, "
        f"{DEFAULT_SCORES}/SUITE; {DEFAULT_SCORES} for maryland-v1)",
    )
    p.add_argument(
        "--tasks", default=None, help="only these tasks, comma-separated (no suite score)"
    )
    p.add_argument("--no-figures", action="store_true", help="skip scores.png")
    add_jobs_option(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser(
        "leaderboard",
        help="rank the stored scores of a suite version (a Markdown table)",
        formatter_class=FORMATTER,
    )
    p.add_argument(
        "--scores",
        default=None,
        help="folder of score files (score.json form; default: the suite's committed ones, "
        f"{DEFAULT_SCORES}/SUITE, {DEFAULT_SCORES} for maryland-v1)",
    )
    p.add_argument("--suite", default=DEFAULT_SUITE, help="a shipped suite or a suite file")
    p.add_argument(
        "--versus",
        action="append",
        metavar="A,B",
        help="also print the probability that score file A beats B on a task (repeatable)",
    )
    p.set_defaults(func=cmd_leaderboard)

    p = sub.add_parser(
        "suite",
        help="make a new suite version: its digest, then its frozen reference numbers",
        formatter_class=FORMATTER,
        description="Write a new PREFIX-vN.toml (copy a shipped one), set `digest` to what "
        "`suite digest FILE` prints, then `suite freeze FILE` scores the reference "
        "controller on it and writes its per-task errors into the file (once).",
    )
    p.add_argument("action", choices=["digest", "freeze"])
    p.add_argument("file", metavar="FILE", help="a suite file (.toml) or a shipped suite")
    add_jobs_option(p)
    p.set_defaults(func=cmd_suite)
