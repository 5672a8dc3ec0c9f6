"""Tuning files: written atomically, read back checked whole."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ...bench.outputs import write_json
from ...bench.registry import build_controller
from ...documents import read_document, shipped_file
from ...simulation import RunSettings
from .protocol import LEGACY_PARAMS, LEGACY_PHYSICS, Protocol


def _leaves(value: Any, change: Callable[[Any], Any]) -> Any:
    """`value` with `change` applied to every leaf of its nested dicts and lists."""
    if isinstance(value, dict):
        return {k: _leaves(v, change) for k, v in value.items()}
    if isinstance(value, list):
        return [_leaves(v, change) for v in value]
    return change(value)


def _inf_to_null(value: Any) -> Any:
    return None if isinstance(value, float) and math.isinf(value) else value


def _null_to_inf(value: Any) -> Any:
    return math.inf if value is None else value


_COST_KEYS = {"train_cost", "start_cost", "best_cost", "improvements"}
"""The fields of a controller's entry and its starts that hold costs (inf: diverged)."""


def save(doc: dict[str, Any], path: Path) -> None:
    """Write a tuning document atomically.

    A cost that is infinite (its run diverged: a start point that does not hold the
    platform, say) has no JSON number: it is written as null and read back as inf.
    """
    write_json(path, _leaves(doc, _inf_to_null))


def load(path: str | Path) -> dict[str, Any]:
    """Read a tuning document written by `tune` (or `maryland-bench tune`), checked whole.

    Everything a reader of the file uses is checked before it is returned (`_check_document`):
    the protocol (with the physics of a file from before the protocol named one,
    `LEGACY_PHYSICS`, and no random held-out set where it names none), every controller's
    spec, gains and training cost, and every comparison's pair of controllers.

    Raises
    ------
    ValueError
        Missing or unreadable file, or a document that is incomplete or inconsistent
        (the message names the file and what is wrong).
    """
    path = Path(path)
    doc = read_document(path, "tuned gains file", fmt="json")
    try:
        _check_document(doc)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"tuned gains file {path} is malformed: {exc}") from None
    for entry in doc["controllers"].values():  # null costs are diverged runs: inf again
        for record in (entry, *entry.get("starts", ())):
            for key in _COST_KEYS & record.keys():
                record[key] = _leaves(record[key], _null_to_inf)
    return doc


_PROTOCOL_KEYS = tuple(f.name for f in Protocol.knobs() if not f.metadata["older"])
"""What every tuning file's protocol holds (the rest has defaults for older files)."""


def _table(value: Any, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{what} must be a table, got {type(value).__name__}")
    return value


def _cost(value: Any, what: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ValueError(f"{what} must be a number or null, got {value!r}")


def _check_document(doc: dict[str, Any]) -> None:
    """Raise ValueError for the first part of a tuning document a reader cannot use;
    fill the protocol's defaults for files written before they were recorded."""
    for key in ("protocol", "controllers", "comparisons"):
        if key not in doc:
            raise ValueError(f"missing {key!r}")
    protocol = _table(doc["protocol"], "protocol")
    missing = [k for k in _PROTOCOL_KEYS if k not in protocol]
    if missing:
        raise ValueError(f"protocol: missing {', '.join(map(repr, missing))}")
    if "integrator" not in protocol:  # a file from before the protocol said
        protocol.update(LEGACY_PHYSICS)
        protocol.setdefault("params", LEGACY_PARAMS)
    protocol.setdefault("random_heldout", 0)
    protocol.setdefault("sensors", None)
    protocol.setdefault("params", None)
    if not isinstance(protocol["heldout"], list):
        raise ValueError(f"protocol: heldout must be a list, got {protocol['heldout']!r}")
    try:
        Protocol.from_dict(protocol).validate()
    except (ValueError, TypeError) as exc:
        raise ValueError(f"protocol: {exc}") from None
    controllers = _table(doc["controllers"], "controllers")
    if not controllers:
        raise ValueError("controllers names no controller")
    for label, entry in controllers.items():
        entry = _table(entry, f"controller {label!r}")
        for key in ("controller", "gains", "train_cost"):
            if key not in entry:
                raise ValueError(f"controller {label!r}: missing {key!r}")
        gains = _table(entry["gains"], f"controller {label!r}: gains")
        for name, value in gains.items():
            _cost(value, f"controller {label!r}: gain {name!r}")
        _cost(entry["train_cost"], f"controller {label!r}: train_cost")
        if not isinstance(entry["controller"], str):
            raise ValueError(f"controller {label!r}: controller must be a spec string")
        try:
            build_controller(entry["controller"])
        except ValueError as exc:
            raise ValueError(f"controller {label!r}: {exc}") from None
    if not isinstance(doc["comparisons"], list):
        raise ValueError("comparisons must be a list")
    for i, pair in enumerate(doc["comparisons"]):
        pair = _table(pair, f"comparison {i + 1}")
        for key in ("special_case", "general"):
            if pair.get(key) not in controllers:
                raise ValueError(
                    f"comparison {i + 1}: {key} {pair.get(key)!r} is not one of its "
                    f"controllers {list(controllers)}"
                )
        for metric, spread in _table(
            pair.get("random_heldout_ratio", {}), f"comparison {i + 1}: random_heldout_ratio"
        ).items():
            what = f"comparison {i + 1}: random_heldout_ratio {metric!r}"
            spread = _table(spread, what)
            keys = ("cases", "failed", "median", "p5", "p95") if "median" in spread else ()
            for key in keys:
                if key not in spread:
                    raise ValueError(f"{what}: missing {key!r}")
                _cost(spread[key], f"{what}: {key}")


def protocol_settings(doc: dict[str, Any]) -> RunSettings:
    """A tuning document's run settings: its plant, physics and rig (as `load` read it)."""
    return Protocol.from_dict(doc["protocol"]).settings


def tuned_entry(reference: str) -> tuple[str, dict[str, Any]]:
    """The controller a tuning file holds, as `score` and `compare` take it.

    Parameters
    ----------
    reference : str
        ``TUNING.json`` (a file of one controller) or ``TUNING.json:LABEL`` (one of its
        controllers, by the label it was tuned under, e.g. ``fopid``); a bare file name
        that is no file here is a committed tuning (``maryland_mj/tuned/``), found from
        any folder.

    Returns
    -------
    spec : str
        The tuned controller's spec (what a run builds).
    entry : dict
        What the entry is, for a score file and a leaderboard: ``label`` (a line: the
        controller, tuned by which objective on which split, budget, seed), ``track``
        ("benchmark" for the score objective, "paper" for the paper's criteria),
        ``controller`` (the label), ``objective``, ``split``, ``budget``, ``starts``,
        ``seed``, ``tuning_cost`` (evaluations, simulated and wall seconds), the whole
        tuning's ``cpu_time_s``, the file's name and its ``sha256``.

    Raises
    ------
    ValueError
        Not a tuning file, or no such label in it (one line).
    """
    import hashlib

    from ...bench.leaderboard import track_of

    # The label follows the file's name and may hold colons itself (``mine.py:MyPD``).
    text, _, label = reference.partition(".json:")
    text = text + ".json" if label else reference
    path = Path(text)
    if not path.is_file() and "/" not in text:
        with contextlib.suppress(FileNotFoundError):  # else `load` names the missing file
            path = shipped_file("tuned", text)
    doc = load(path)
    controllers = doc["controllers"]
    if not label:
        if len(controllers) != 1:
            raise ValueError(
                f"tuned gains file {path} holds {len(controllers)} controllers; name one: "
                + ", ".join(f"{path}:{k}" for k in controllers)
            )
        (label,) = controllers
    if label not in controllers:
        raise ValueError(
            f"tuned gains file {path} has no controller {label!r}: {list(controllers)}"
        )
    protocol = doc["protocol"]
    objective = protocol["cost"]
    where = protocol.get("split") or f"the {protocol['trajectory']} trajectory"
    entry = controllers[label]
    return entry["controller"], {
        "label": (
            f"{label} tuned by {objective} on {where} (budget {protocol['budget']}, "
            f"{protocol['starts']} starts, seed {protocol['seed']})"
        ),
        "track": track_of(objective),
        "controller": label,
        "objective": objective,
        "split": protocol.get("split"),
        "budget": protocol["budget"],
        "starts": protocol["starts"],
        "seed": protocol["seed"],
        "tuning_cost": entry.get("tuning_cost"),
        "cpu_time_s": doc.get("cpu_time_s"),
        "file": path.name,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
    }
