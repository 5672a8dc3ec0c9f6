"""Frozen, versioned task suites: `maryland-v1` and its successors (docs/metrics.md, "Scores").

A suite is one TOML file shipped with the package (``maryland_mj/suites/NAME.toml``): the
physics every task runs with, a list of trajectories (named ones and seeded random smooth
ones) and a list of conditions (sensors, disturbances, a scaled plant with the controller
kept on the nominal model); its tasks are the product of the two, each one `RunConfig`
for a given controller. A file states its format (the layout this loader reads), its name
``PREFIX-vN`` and its version N, and a digest of every task's resolved configuration: a
change of anything a task computes — the file, a default of the plant or of the physics —
no longer matches the digest, and the loader refuses the file instead of scoring other
tasks under the old name. The reference controller's per-task errors, which the
normalised score divides by, are frozen in the same file (`freeze_reference`).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ..documents import read_document
from ..physics.params import Params
from ..physics.trajectories import RANDOM_PREFIX, MinimumJerk, get_trajectory
from ..simulation import RunSettings
from .registry import ControllerSpec
from .runs import RunConfig

__all__ = [
    "DEFAULT_SUITE",
    "FORMATS",
    "Suite",
    "Task",
    "available_suites",
    "freeze_reference",
    "load_suite",
    "reference_digest",
    "suite_path",
    "tasks_digest",
]

MAX_TASKS = 10_000
"""The most tasks a suite may have (its product of trajectories and conditions)."""

FORMATS = (1,)
"""Layouts of a suite file this loader reads (the file's ``format``)."""

DEFAULT_SUITE = "maryland-v2"
"""The suite `maryland-bench score` runs unless told otherwise."""

_NAME = re.compile(r"^(?P<prefix>[a-z][a-z0-9_-]*[a-z0-9])-v(?P<version>[1-9][0-9]*)$")

SPLITS = ("train", "validation", "test")
"""What a suite is for (its file's ``split``; a file that names none is a test suite):
tuning and training read only ``train`` suites, selection (the best start, a checkpoint)
only ``validation`` ones, and a leaderboard ranks only ``test`` ones."""
_CONDITION = re.compile(r"^[a-z][a-z0-9_]*$")
_TOP_KEYS = {
    "format",
    "name",
    "version",
    "description",
    "physics",
    "trajectories",
    "conditions",
    "reference",
    "digest",
    "split",
    "reference_digest",
}
_PHYSICS_KEYS = {"plant", "motor", "integrator", "dt", "control_period"}
_CONDITION_KEYS = {"description", "sensors", "disturbances", "params_scale", "nominal"}
_MASSES = ("m_a", "m_b", "m_p")
"""What a condition's ``params_scale.masses`` scales."""


@dataclass(frozen=True)
class Task:
    """One task of a suite: a trajectory under a condition."""

    name: str
    """``TRAJECTORY/CONDITION``, e.g. ``random1000/rig``."""
    trajectory: str
    """The trajectory's registry name (``random:SEED`` for a random one)."""
    condition: str
    """The condition's name in the suite file."""
    settings: RunSettings
    """The run's physics and rig: the suite's physics with the condition's changes,
    validated once when the suite is loaded."""
    deviation_from: str = "start"
    """What the disturbance metrics measure from (`metrics.DEVIATION_REFERENCES`)."""

    def config(self, controller: str | ControllerSpec) -> RunConfig:
        """The run of this task for a controller spec (text, or parsed)."""
        return RunConfig(controller, self.trajectory, self.settings, self.name, self.deviation_from)


@dataclass(frozen=True)
class Suite:
    """A loaded, validated suite."""

    name: str
    version: int
    description: str
    path: Path
    tasks: tuple[Task, ...]
    conditions: dict[str, str]
    """Condition name → its description, in the file's order."""
    condition_settings: dict[str, dict[str, Any]]
    """Condition name → the `RunSettings` fields it sets over the suite's physics (the
    plant's and the controller's parameters as `Params`, sensors, disturbances)."""
    reference_controller: str
    reference_rms_mm: dict[str, float]
    """Per task name, the reference controller's platform RMS error (mm); empty while the
    file is not frozen yet."""
    digest: str
    split: str = "test"
    """`SPLITS`: what the suite is for."""

    def configs(self, controller: str | ControllerSpec) -> list[RunConfig]:
        """Every task's run for one controller spec, in the suite's order (a parsed spec
        given is shared by the runs: parsed and checked once)."""
        return [task.config(controller) for task in self.tasks]


def available_suites() -> list[str]:
    """Names of the suites shipped with the package."""
    folder = resources.files("maryland_mj.suites")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def suite_path(suite: str | Path) -> Path:
    """The file of a shipped suite by name, or the path given (a ``.toml`` file).

    Raises
    ------
    ValueError
        An unknown name.
    """
    text = str(suite)
    if text.endswith(".toml") or "/" in text:
        return Path(text)
    if text not in available_suites():
        raise ValueError(f"unknown suite {text!r}; shipped: {', '.join(available_suites())}")
    return Path(str(resources.files("maryland_mj.suites") / f"{text}.toml"))


def _trajectory_label(trajectory: str) -> str:
    """``random:1000`` → ``random1000``; a named trajectory keeps its name."""
    return trajectory.replace(RANDOM_PREFIX, "random")


def _number(where: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{where} must be > 0, got {value!r}")
    return float(value)


def _scaled_params(where: str, scale: Any) -> Params:
    """The nominal `Params` with a condition's factors applied (module docstring)."""
    nominal = Params()
    if not isinstance(scale, dict) or not scale:
        raise ValueError(f"{where} must be a non-empty table of factors, got {scale!r}")
    top: dict[str, float] = {}
    motor: dict[str, float] = {}
    for key, factor in scale.items():
        factor = _number(f"{where}.{key}", factor, positive=True)
        if key == "masses":
            for m in _MASSES:
                top[m] = getattr(nominal, m) * factor
        elif key.startswith("motor.") and hasattr(nominal.motor, key[len("motor.") :]):
            field = key[len("motor.") :]
            motor[field] = getattr(nominal.motor, field) * factor
        elif key in Params.__dataclass_fields__ and key != "motor":
            top[key] = getattr(nominal, key) * factor
        else:
            raise ValueError(f"{where}: {key!r} is no parameter (a Params field, motor.X, masses)")
    try:
        return nominal.replace(**top, **({"motor": motor} if motor else {}))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def _condition_settings(name: str, table: Any) -> tuple[dict[str, Any], str]:
    """(the `RunSettings` fields it sets, description) of one condition table; the
    values are checked where they are used, by `RunSettings` (`_tasks`)."""
    where = f"condition {name!r}"
    if not _CONDITION.match(name):
        raise ValueError(f"{where}: names are lower-case words (a-z, 0-9, _)")
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table")
    unknown = sorted(set(table) - _CONDITION_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; use {sorted(_CONDITION_KEYS)}")
    description = table.get("description", "")
    if not isinstance(description, str) or not description:
        raise ValueError(f"{where} needs a description")
    plant = Params()
    if "params_scale" in table:
        plant = _scaled_params(f"{where} params_scale", table["params_scale"])
    nominal = table.get("nominal", False)
    if not isinstance(nominal, bool):
        raise ValueError(f"{where}: nominal must be true or false, got {nominal!r}")
    changes = {
        "params": plant,
        "nominal_params": Params() if nominal else None,
        "sensors": table.get("sensors"),
        "disturbances": table.get("disturbances"),
    }
    return changes, description


def _trajectories(table: Any) -> list[str]:
    if not isinstance(table, dict) or set(table) - {"named", "random_seeds", "duration"}:
        raise ValueError(
            "[trajectories] must hold `named` and `random_seeds` lists (and a `duration`)"
        )
    named, seeds = table.get("named", []), table.get("random_seeds", [])
    if not isinstance(named, list) or not all(isinstance(n, str) for n in named):
        raise ValueError(f"trajectories.named must be a list of names, got {named!r}")
    if not isinstance(seeds, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds
    ):
        raise ValueError(f"trajectories.random_seeds must be whole numbers >= 0, got {seeds!r}")
    out = [*named, *(f"{RANDOM_PREFIX}{s}" for s in seeds)]
    if len(out) > MAX_TASKS:  # before any is drawn: each is a reachability check
        raise ValueError(
            f"{len(out)} trajectories, more than the {MAX_TASKS} tasks a suite may have"
        )
    if not out or len(set(out)) != len(out):
        raise ValueError(f"trajectories must be a non-empty list without repeats, got {out}")
    for name in out:
        get_trajectory(name)  # an unknown name, named
    return out


def _physics(table: Any) -> dict[str, Any]:
    if not isinstance(table, dict) or set(table) != _PHYSICS_KEYS:
        raise ValueError(f"[physics] must set exactly {sorted(_PHYSICS_KEYS)}")
    for key in ("plant", "motor", "integrator"):
        if not isinstance(table[key], str):
            raise ValueError(f"physics.{key} must be a name, got {table[key]!r}")
    return {
        "plant": table["plant"],
        "motor": table["motor"],
        "integrator": table["integrator"],
        "dt": _number("physics.dt", table["dt"], positive=True),
        "control_period": _number("physics.control_period", table["control_period"], positive=True),
    }


DIGESTED_KEYS = (
    *("controller", "trajectory", "plant", "motor", "variant", "duration", "dt"),
    *("integrator", "control_period", "params", "name", "nominal_params", "noise"),
    *("disturbances", "sensors", "deviation_from"),
)
"""The run-config keys maryland-v1's digest was made of (version 0.2's `RunConfig.to_dict`)."""


def tasks_digest(tasks: tuple[Task, ...] | list[Task]) -> str:
    """A hash of what the tasks compute: every resolved run configuration (for a fixed
    controller) and the waypoints of the random trajectories."""
    items, defaults = [], RunConfig("-").to_dict()
    for task in tasks:
        entry = task.config("-").to_dict()
        # A run option added after a suite was frozen computes nothing new at its default:
        # it enters the hash only when a task sets it.
        entry = {k: v for k, v in entry.items() if k in DIGESTED_KEYS or v != defaults[k]}
        trajectory = get_trajectory(task.trajectory)
        if isinstance(trajectory, MinimumJerk):
            entry["waypoints"] = [list(p) for p in trajectory.waypoints]
        items.append(entry)
    text = json.dumps(items, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def reference_digest(controller: str, rms_mm: dict[str, float]) -> str:
    """A hash of a suite's frozen reference: its controller and per-task errors (what
    every score divides by), kept in the file's ``reference_digest``."""
    text = json.dumps({"controller": controller, "rms_error_mm": rms_mm}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _reference(path: Path, table: Any, names: list[str]) -> tuple[str, dict[str, float]]:
    if not isinstance(table, dict) or set(table) - {"controller", "rms_error_mm"}:
        raise ValueError("[reference] must hold `controller` and `rms_error_mm`")
    controller = table.get("controller")
    if not isinstance(controller, str) or not controller:
        raise ValueError("reference.controller must be a controller spec")
    rms = table.get("rms_error_mm", {})
    if not isinstance(rms, dict):
        raise ValueError("reference.rms_error_mm must be a table of task → mm")
    if rms and set(rms) != set(names):
        missing, extra = sorted(set(names) - set(rms)), sorted(set(rms) - set(names))
        raise ValueError(
            f"reference.rms_error_mm must name every task: missing {missing}, unknown {extra}"
        )
    return controller, {
        k: _number(f"reference.rms_error_mm[{k!r}]", v, positive=True) for k, v in rms.items()
    }


def load_suite(suite: str | Path = DEFAULT_SUITE, *, check_reachable: bool = True) -> Suite:
    """Read and validate a suite: by name (a shipped one) or from a ``.toml`` file.

    Parameters
    ----------
    suite : str or Path
        A shipped suite's name (`available_suites`) or a file.
    check_reachable : bool
        Also check every task's run settings and that its trajectory lies in the
        workspace of its plant (`RunConfig.validate`; 0.1 s per task).

    Returns
    -------
    Suite

    Raises
    ------
    ValueError
        One line naming the file and what is wrong: an unknown format, a name that is not
        ``PREFIX-vVERSION`` of its version, an unknown key, a bad condition or trajectory,
        a digest that no longer matches what the tasks compute (a changed suite needs a
        new version), a reference table that does not name every task.
    """
    path = suite_path(suite)
    doc = read_document(path, "suite file", fmt="toml")
    try:
        return _build(path, doc, check_reachable)
    except ValueError as exc:
        raise ValueError(f"suite file {path}: {exc}") from None


def _build(path: Path, doc: dict[str, Any], check_reachable: bool) -> Suite:
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown}")
    if doc.get("format") not in FORMATS:
        raise ValueError(
            f"format {doc.get('format')!r} is not one this version of maryland-mj reads "
            f"({list(FORMATS)}); upgrade the package"
        )
    name, version = doc.get("name"), doc.get("version")
    match = _NAME.match(name) if isinstance(name, str) else None
    if not match or version != int(match["version"]) or isinstance(version, bool):
        raise ValueError(
            f"name {name!r} and version {version!r} must read PREFIX-vN with version = N"
        )
    description = doc.get("description")
    if not isinstance(description, str) or not description:
        raise ValueError("a suite needs a description")
    split = doc.get("split", "test")
    if split not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")
    tasks, conditions, settings_of = _tasks(doc)
    names = [t.name for t in tasks]
    reference, rms = _reference(path, doc.get("reference"), names)
    if rms and doc.get("reference_digest") != reference_digest(reference, rms):
        raise ValueError(
            "its frozen reference (controller and per-task errors) is not what "
            f"{name} froze (reference_digest {reference_digest(reference, rms)}, file "
            f"{doc.get('reference_digest')!r}): every score divides by it; new reference "
            "numbers are a new version"
        )
    digest = tasks_digest(tasks)
    if doc.get("digest") != digest:
        raise ValueError(
            f"its tasks compute something else than {name} froze (digest {digest}, file "
            f"{doc.get('digest')!r}): a change of what a task computes needs a new version "
            f"(a new file, -v{version + 1}); the old file stays as it was"
        )
    if check_reachable:
        spec = None
        for task in tasks:
            try:
                spec = spec or ControllerSpec.parse(reference)  # parsed and built once
                task.config(spec).validate()
            except ValueError as exc:
                raise ValueError(f"task {task.name}: {exc}") from None
    return Suite(
        name=name,
        version=version,
        description=description,
        path=path,
        tasks=tasks,
        conditions=conditions,
        condition_settings=settings_of,
        reference_controller=reference,
        reference_rms_mm=rms,
        digest=digest,
        split=split,
    )


def _tasks(
    doc: dict[str, Any],
) -> tuple[tuple[Task, ...], dict[str, str], dict[str, dict[str, Any]]]:
    """(tasks, condition descriptions, condition settings) of a suite document."""
    physics = _physics(doc.get("physics"))
    trajectories = _trajectories(doc.get("trajectories"))
    if "duration" in doc["trajectories"]:  # every task's run length (s), e.g. a short split
        physics["duration"] = _number(
            "trajectories.duration", doc["trajectories"]["duration"], positive=True
        )
    conditions_table = doc.get("conditions")
    if not isinstance(conditions_table, dict) or not conditions_table:
        raise ValueError("[conditions] must hold at least one condition table")
    if len(trajectories) * len(conditions_table) > MAX_TASKS:
        raise ValueError(
            f"{len(trajectories)} trajectories x {len(conditions_table)} conditions is more "
            f"than the {MAX_TASKS} tasks a suite may have"
        )
    try:
        base = RunSettings(**physics)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"[physics]: {exc}") from None
    conditions, settings_of, run_of = {}, {}, {}
    for cname, table in conditions_table.items():
        settings_of[cname], conditions[cname] = _condition_settings(cname, table)
        try:  # the one validation of the condition's settings
            run_of[cname] = base.replace(**settings_of[cname])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"condition {cname!r}: {exc}") from None
    tasks = tuple(
        Task(
            name=f"{_trajectory_label(t)}/{c}",
            trajectory=t,
            condition=c,
            settings=run_of[c],
            # A disturbance's recovery is its own: measured against the run without it.
            deviation_from="undisturbed" if run_of[c].disturbances else "start",
        )
        for t in trajectories
        for c in conditions
    )
    return tasks, conditions, settings_of


def build_tasks(path: Path, doc: dict[str, Any]) -> tuple[Task, ...]:
    """The tasks of a suite document, its digest unchecked (`maryland-bench suite digest`).

    Raises
    ------
    ValueError
        A bad physics, trajectory or condition table (one line naming the file).
    """
    try:
        return _tasks(doc)[0]
    except ValueError as exc:
        raise ValueError(f"suite file {path}: {exc}") from None


_REFERENCE_BLOCK = "[reference.rms_error_mm]"


def freeze_reference(path: str | Path, score: dict[str, Any]) -> None:
    """Write a reference score's per-task RMS errors (mm) into a suite file, once.

    The block goes last in the file (``[reference.rms_error_mm]``, one line per task, the
    shortest repr of each float). Only a complete score of the suite's own reference
    controller, every task ok, is frozen; a file that holds the block already is left alone:
    new reference numbers are a new version.

    Raises
    ------
    ValueError
        The score is not the reference's, misses a task, has a failed task, or the file is
        frozen already.
    """
    path = Path(path)
    suite = load_suite(path, check_reachable=False)
    if suite.reference_rms_mm:
        raise ValueError(f"suite file {path} is frozen already: new numbers are a new version")
    if score.get("controller") != suite.reference_controller:
        raise ValueError(f"the score is {score.get('controller')!r}'s, not the reference's")
    rms = {t["name"]: t["summary"].get("platform_rms_error_mm") for t in score["tasks"]}
    if list(rms) != [t.name for t in suite.tasks] or any(v is None for v in rms.values()):
        raise ValueError("the reference score must hold every task of the suite, each ok")
    lines = [
        "",
        "# Frozen with the reference's score (maryland-bench suite freeze FILE).",
        _REFERENCE_BLOCK,
        *(f'"{name}" = {value!r}' for name, value in rms.items()),
    ]
    text = path.read_text().rstrip("\n")
    # A top-level key goes before the first table: after the file's `digest` line.
    line = (
        f'reference_digest = "{reference_digest(suite.reference_controller, rms)}"'
        "  # of [reference] (maryland_mj.bench.suite.reference_digest)"
    )
    text = re.sub(r"(?m)^(digest = .*)$", lambda m: m.group(1) + "\n" + line, text, count=1)
    path.write_text(text + "\n" + "\n".join(lines) + "\n")
