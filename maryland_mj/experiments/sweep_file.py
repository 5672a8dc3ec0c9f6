"""Sweep files: a user's grid of runs in TOML (`maryland-bench sweep FILE`).

`load_sweep_file` reads and checks one before any run — an unknown key, a value of the
wrong type, a name that is no plain folder name or a grid over the case limit is bad
input — and gives the `Study` of its cases. The format, with an example, is
docs/sweeps.md: every `RunSettings` field under its own name for all cases, a [grid] of
axes over them (dotted keys reach into params, noise, sensors and the file's
disturbances), the controllers, a name.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

from ..bench.registry import spec_label
from ..bench.runs import RunConfig
from ..documents import read_document
from ..physics.params import Params
from ..simulation.settings import option_names
from .studies import DISTURBANCE_COLUMNS, DISTURBANCE_PANELS
from .study import Study
from .sweep import Case, grid

__all__ = ["CASES_ENV", "MAX_NAME", "load_sweep_file", "max_cases"]


_RUN_SETTINGS = ("trajectory", "deviation_from", *option_names())
"""What a sweep file may set for all its cases: the trajectory, how disturbances are
measured, and every `RunSettings` field."""
_SWEEPABLE = _RUN_SETTINGS
"""What a [grid] axis may vary (dotted keys reach into params, noise and sensors, and into
the file's disturbances by position: "disturbances.1.value")."""
_SWEEP_KEYS = {"name", "controllers", "grid", *_RUN_SETTINGS}


CASES_ENV = "MARYLAND_MAX_CASES"
"""Environment variable raising (or lowering) the number of cases a sweep may have (10000)."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")

MAX_NAME = 200
"""Longest sweep name: its folder and `<name>.png` stay under a file system's 255 bytes."""


def max_cases() -> int:
    """The largest sweep (cases): `CASES_ENV`, default 10000."""
    raw = os.environ.get(CASES_ENV, "10000")
    if not raw.isdigit():
        raise ValueError(f"{CASES_ENV}={raw!r} is not a whole number of cases")
    return int(raw)


def _check_disturbance_axis(path: Path, key: str, disturbances: list) -> None:
    """A grid key into the file's disturbances: "disturbances.<position>.<key>"."""
    from ..physics.disturbances import DISTURBANCE_KEYS

    parts = key.split(".")
    n = len(disturbances)
    if (
        len(parts) != 3
        or not parts[1].isdigit()
        or not 1 <= int(parts[1]) <= n
        or parts[2] not in DISTURBANCE_KEYS
    ):
        raise ValueError(
            f"{path}: grid key {key!r} must be disturbances.<1..{n}>.<key> into the file's "
            f"{n} disturbance(s), key one of {list(DISTURBANCE_KEYS)}"
        )


def _check_sweep_document(path: Path, doc: dict) -> tuple[str, list[str], dict[str, list]]:
    """(name, controllers, grid) of a sweep file, every type checked; ValueError otherwise."""
    unknown = sorted(set(doc) - _SWEEP_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; known: {sorted(_SWEEP_KEYS)}")
    name = doc.get("name", path.stem)
    if not (isinstance(name, str) and _NAME.fullmatch(name) and ".." not in name):
        raise ValueError(
            f"{path}: name must be a plain folder name (letters, digits, _ . -), got {name!r}"
        )
    if len(name) > MAX_NAME:  # the folder and its <name>.png must fit a file name
        raise ValueError(f"{path}: name has {len(name)} characters, over the limit of {MAX_NAME}")
    controllers = doc.get("controllers")
    if not (isinstance(controllers, list) and controllers):
        raise ValueError(
            f"{path}: 'controllers' must be a list of controller specs, got {controllers!r}"
        )
    if not all(isinstance(c, str) and c.strip() for c in controllers):
        raise ValueError(f"{path}: every controller must be a spec string, got {controllers!r}")
    for key in ("trajectory", "deviation_from", *option_names("value")):
        value = doc.get(key)
        numeric = key in ("duration", "dt", "control_period")
        if value is not None and (
            (numeric and (isinstance(value, bool) or not isinstance(value, int | float)))
            or (not numeric and not isinstance(value, str))
        ):
            kind = "a number of seconds" if numeric else "a name"
            raise ValueError(f"{path}: {key} must be {kind}, got {value!r}")
    disturbances = doc.get("disturbances")
    if disturbances is not None and not (
        isinstance(disturbances, list) and all(isinstance(d, dict) for d in disturbances)
    ):
        raise ValueError(f"{path}: disturbances must be a list of tables, got {disturbances!r}")
    sensors = doc.get("sensors")
    if sensors is not None and not isinstance(sensors, dict):
        raise ValueError(f"{path}: sensors must be a table, got {sensors!r}")
    axes = doc.get("grid", {})
    if not isinstance(axes, dict) or any(not isinstance(v, list) or not v for v in axes.values()):
        raise ValueError(f"{path}: every [grid] entry must be a non-empty list of values")
    for key in axes:
        if key.split(".")[0] not in _SWEEPABLE:
            raise ValueError(f"{path}: cannot sweep {key!r}; sweepable: {sorted(_SWEEPABLE)}")
        if key.split(".")[0] == "disturbances":
            _check_disturbance_axis(path, key, disturbances or [])
    size = math.prod(len(v) for v in axes.values()) * len(controllers)
    if size > max_cases():
        raise ValueError(
            f"{path}: the grid has {size} cases, over the limit of {max_cases()} "
            f"(set {CASES_ENV} to change it)"
        )
    return name, controllers, axes


def load_sweep_file(path: str | Path) -> Study:
    """A user's sweep from a TOML file (format in the module docstring).

    Raises
    ------
    ValueError
        An unreadable file, an unknown key, a value of the wrong type, a name that is no
        plain folder name, or a grid over the case limit (before building a case).
    """
    path = Path(path)
    doc = read_document(path, "sweep file", fmt="toml")
    name, controllers, axes = _check_sweep_document(path, doc)
    base = {k: doc[k] for k in _RUN_SETTINGS if k in doc}
    cases = []
    for combo in grid(base, axes):
        params = combo.pop("params", None)
        if params is not None:
            try:
                params = Params().replace(**params).to_dict()
            except TypeError as exc:
                raise ValueError(f"{path}: bad params entry in [grid]: {exc}") from None
        labels = {key: _lookup(combo, params, key) for key in axes}
        # Named by the grid values, not the position: adding values renames nothing.
        where = "_".join(f"{key}{value}" for key, value in labels.items())
        for ctrl in controllers:
            label = spec_label(ctrl)
            run_name = "_".join(part for part in (name, where, label) if part)
            try:
                config = RunConfig.of(ctrl, params=params, name=run_name, **combo)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{path}: {exc}") from None
            cases.append(Case(config, {**labels, "controller": ctrl}))
    factor = next(iter(axes), "controller")
    if base.get("disturbances"):  # show how each case met them
        return Study(
            name,
            f"sweep from {path}",
            cases,
            factor,
            columns=DISTURBANCE_COLUMNS,
            panels=DISTURBANCE_PANELS,
        )
    return Study(name, f"sweep from {path}", cases, factor)


def _lookup(combo: dict, params: dict | None, key: str) -> Any:
    parts = key.split(".")
    source: Any = {"params": params or {}, **combo}
    for part in parts:
        source = source[int(part) - 1] if isinstance(source, list) else source[part]
    return source
