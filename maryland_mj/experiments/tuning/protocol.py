"""The tuning protocol: what every tuned controller shares, and its held-out cases."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from maryland_mj.controllers.base import ERROR_SIGNALS

from ...bench import accuracy
from ...bench.runs import RunConfig
from ...physics.params import Params
from ...physics.trajectories import RANDOM_PREFIX, TRAJECTORIES, get_trajectory
from ...simulation import RunSettings
from ...simulation.settings import split_settings
from ..optimizers import OPTIMIZERS

COSTS = {"torque": "mse_torque", "angle": "mse_angle"}
"""The paper's training costs: the sum over the motors of this metric on the training
trajectory (the paper track: docs/paper-reproduction.md)."""

OBJECTIVES = {
    "score": "1 / the benchmark score on the training split (the score's own aggregate)",
    "torque": "the paper's criterion: sum over motors of the torque-error MSE on one trajectory",
    "angle": "sum over motors of the angle-error MSE on one trajectory",
}
"""What a tuning may minimise (`Protocol.cost`, ``tune --objective``): the benchmark's
objective (`objective.SuiteCost`, the benchmark track) or one of `COSTS`."""

TRAIN_SPLIT = "maryland-train-v1"
"""The training split the score objective tunes on (a ``train`` suite)."""

VALIDATION_SPLIT = "maryland-validation-v1"
"""The split that selects among a score tuning's starts and is its held-out check."""

HELDOUT: dict[str, dict[str, Any]] = {
    "paper": {"trajectory": "paper"},
    "circle": {"trajectory": "circle"},
    "helix": {"trajectory": "helix"},
    "paper_payload2x": {"trajectory": "paper", "params": {"m_p": 2 * Params().m_p}},
}
"""Held-out evaluation cases: RunConfig settings (the paper trajectory with 2× payload last)."""

RANDOM_HELDOUT = 20
"""Size of the seeded held-out set of random smooth trajectories (`random_heldout`)."""

MAX_RANDOM_HELDOUT = 1000
"""The largest random held-out set (each case is a run of every tuned controller at two
physics settings; 2 000 000 built its set for minutes and a gigabyte)."""

RANDOM_PAYLOAD = (0.5, 1.5)
"""Range of the platform-mass factor drawn per random held-out case (uniform)."""

PHYSICS_TOLERANCE = accuracy.RTOL
"""Largest relative change of a tuned controller's costs at the reference physics (the
accuracy criterion's; `accuracy.QUANTISED_RTOL` for a rig with an encoder or PWM)."""

REFERENCE_REFINEMENT = accuracy.REFERENCE_REFINEMENT
"""The reference physics of `physics_check`: RK4 at this fraction of the protocol's step."""

LEGACY_PHYSICS = {"integrator": "implicitfast", "dt": 0.0005, "control_period": 0.001}
"""The physics of a tuning file whose protocol does not name one (written before 0.2)."""

LEGACY_PARAMS = {"closure_time_constant": 0.001}
"""The plant of such a file: the loop closures' time constant of version 0.1."""


def random_heldout(n: int) -> dict[str, dict[str, Any]]:
    """The seeded held-out set: random smooth trajectories, a payload drawn per case.

    Case k (k = 1..n) runs `trajectories.random_minimum_jerk` of seed k (waypoints inside
    the workspace, 10 s) with the platform mass scaled by a factor drawn uniformly from
    `RANDOM_PAYLOAD` with seed k: the same cases on every machine.

    Parameters
    ----------
    n : int
        Number of cases.

    Returns
    -------
    dict
        {"random<k>": RunConfig settings} like `HELDOUT`.
    """
    cases = {}
    for k in range(1, n + 1):
        factor = float(np.random.default_rng(k).uniform(*RANDOM_PAYLOAD))
        cases[f"random{k}"] = {
            "trajectory": f"{RANDOM_PREFIX}{k}",
            "params": {"m_p": factor * Params().m_p},
        }
    return cases


def _knob(default: Any, help: str, *, choices=None, flags: tuple[str, ...] = (), older=False):
    """A `Protocol` field with its meaning: `help` (the `tune` option's help and the
    field's entry in the class docstring), `choices` (the registry itself, never a copy),
    `flags` (the option's names where they are not ``--field-name``), `older` (a tuning
    file written before the field existed may lack it)."""
    meta = {"help": help, "choices": choices, "flags": flags, "older": older}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Protocol:
    """What every tuned controller shares: cost, budget, starts, optimiser, training run.

    Its fields are declared once, with their meaning (`knobs`): they make `tune`'s
    options, the protocol table of a tuning file (`to_dict`, `from_dict`) and the
    attributes listed below.
    """

    error: str = _knob(
        "speed", "the error signal of every controller that has one", choices=ERROR_SIGNALS
    )
    trajectory: str = _knob(
        "minjerk",
        "the training trajectory of the paper's costs (unused by the score objective)",
        choices=TRAJECTORIES,
    )
    cost: str = _knob(
        "score",
        "the objective: " + "; ".join(f"{name}: {text}" for name, text in OBJECTIVES.items()),
        choices=OBJECTIVES,
        flags=("--objective", "--cost"),  # --cost: the option's older name
    )
    budget: int = _knob(400, "cost evaluations per controller, split evenly over the starts")
    starts: int = _knob(4, "starts per controller (the hand-set gains first)")
    optimizer: str = _knob("pattern", "the search of every start", choices=OPTIMIZERS)
    seed: int = _knob(0, "seed of the quasi-random starts and of differential evolution")
    heldout: tuple[str, ...] | None = _knob(
        None,
        f"the paper objectives' held-out cases, of {', '.join(HELDOUT)} (default: all of "
        "them; none for the score objective, held out on its validation split)",
        choices=HELDOUT,
    )
    random_heldout: int | None = _knob(
        None,
        "the paper objectives' seeded random smooth trajectories (payload x0.5-1.5) also "
        f"held out (default {RANDOM_HELDOUT}; 0 for the score objective)",
        older=True,
    )
    split: str | None = _knob(
        None,
        f"the score objective's training split, a train suite (default {TRAIN_SPLIT})",
        older=True,
    )
    validation: str | None = _knob(
        None,
        f"the score objective's validation split (default {VALIDATION_SPLIT})",
        older=True,
    )
    settings: RunSettings = field(default_factory=RunSettings)
    """The plant, physics and rig of every run, training and held out (a held-out case's
    trajectory and payload over it); dt and integrator recorded as resolved, so that the
    file says which physics made its numbers. The score objective's runs are its
    splits' tasks, each with its own settings."""

    def __post_init__(self) -> None:
        # The defaults that depend on the objective: the score objective's splits are part
        # of what it minimised, and it is held out on its validation split alone.
        splits = self.cost == "score"
        defaults = {
            "split": TRAIN_SPLIT if splits else None,
            "validation": VALIDATION_SPLIT if splits else None,
            "heldout": () if splits else tuple(HELDOUT),
            "random_heldout": 0 if splits else RANDOM_HELDOUT,
        }
        for name, default in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        if isinstance(self.heldout, list):
            object.__setattr__(self, "heldout", tuple(self.heldout))

    @classmethod
    def knobs(cls) -> tuple:
        """The fields a tuning chooses (all but `settings`), with their metadata."""
        return tuple(f for f in fields(cls) if f.name != "settings")

    @property
    def on_splits(self) -> bool:
        """Whether the objective is the benchmark's (runs on the splits' tasks)."""
        return self.cost == "score"

    def case_settings(self, case: dict[str, Any] | None = None) -> RunSettings:
        """The settings of a run: the protocol's, with the case's plant changes (a
        held-out payload, `Params` fields) over its parameters."""
        changes = (case or {}).get("params")
        if not changes:
            return self.settings
        return self.settings.replace(params=self.settings.params.replace(**changes))

    @property
    def physics(self) -> dict[str, Any]:
        """The runs' physics setting: {"integrator", "dt", "control_period"}."""
        s = self.settings
        return {"integrator": s.integrator, "dt": s.dt, "control_period": s.control_period}

    @property
    def reference_physics(self) -> dict[str, Any]:
        """`physics_check`'s setting: RK4 at 1/`REFERENCE_REFINEMENT` of the step."""
        return {**self.physics, "integrator": "RK4", "dt": self.settings.dt / REFERENCE_REFINEMENT}

    def to_dict(self) -> dict[str, Any]:
        """The protocol as a tuning file holds it: its own fields, then the settings'
        (flat, as `RunSettings.to_dict`)."""
        own = {f.name: getattr(self, f.name) for f in self.knobs()}
        return {**own, "heldout": list(self.heldout), **self.settings.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Protocol:
        """A protocol from `to_dict`'s form (or an older file's: missing settings default).

        Raises
        ------
        ValueError, TypeError
            An unknown key or a setting `RunSettings` refuses.
        """
        values, settings = split_settings(data, (f.name for f in cls.knobs()))
        return cls(**values, settings=settings)

    def heldout_cases(self) -> dict[str, dict[str, Any]]:
        """Every held-out case by name: the named ones, then the random set."""
        return {**{c: HELDOUT[c] for c in self.heldout}, **random_heldout(self.random_heldout)}

    def validate(self) -> None:
        """Raise ValueError for the first bad setting."""
        if self.error not in ERROR_SIGNALS:
            raise ValueError(f"error must be one of {ERROR_SIGNALS}, got {self.error!r}")
        if self.cost not in OBJECTIVES:
            raise ValueError(f"objective must be one of {list(OBJECTIVES)}, got {self.cost!r}")
        if self.on_splits:
            self._validate_splits()
        elif self.split is not None or self.validation is not None:
            raise ValueError(f"the {self.cost!r} objective runs no split; give none")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(
                f"unknown optimizer {self.optimizer!r}; choose one of {sorted(OPTIMIZERS)}"
            )
        if not (isinstance(self.starts, int) and self.starts >= 1):
            raise ValueError(f"starts must be a whole number >= 1, got {self.starts!r}")
        if not (isinstance(self.budget, int) and self.budget >= self.starts):
            raise ValueError(
                f"budget must be at least one evaluation per start ({self.starts}), "
                f"got {self.budget!r}"
            )
        trajectory = get_trajectory(self.trajectory)
        if isinstance(self.random_heldout, bool) or not (
            isinstance(self.random_heldout, int) and 0 <= self.random_heldout <= MAX_RANDOM_HELDOUT
        ):
            raise ValueError(
                f"random_heldout must be a whole number from 0 to {MAX_RANDOM_HELDOUT}, "
                f"got {self.random_heldout!r}"
            )
        if not isinstance(self.settings, RunSettings):
            raise TypeError(
                f"settings must be maryland_mj.RunSettings, got {type(self.settings).__name__}"
            )
        RunConfig(
            "pid", self.trajectory, self.settings.for_duration(trajectory.duration)
        ).validate()
        unknown = [h for h in self.heldout if h not in HELDOUT]
        if unknown:
            raise ValueError(f"unknown held-out case(s) {unknown}; choose from {sorted(HELDOUT)}")

    def _validate_splits(self) -> None:
        from .objective import check_split

        check_split(self.split, "train")
        check_split(self.validation, "validation")
        if self.heldout or self.random_heldout:
            raise ValueError(
                "the score objective is held out on its validation split; "
                "give no held-out cases (--heldout '' --random-heldout 0)"
            )
        if self.settings.to_dict() != RunSettings().to_dict():
            raise ValueError(
                "the score objective runs its splits' own tasks (each with its plant, "
                "physics and rig): run options do not apply"
            )

    @property
    def per_start(self) -> int:
        return self.budget // self.starts


def _attributes_section(cls: type[Protocol]) -> str:
    """The numpydoc Attributes section of `Protocol`, from its fields' metadata."""
    lines = ["", "", "    Attributes", "    ----------"]
    for f in cls.knobs():
        text = f.metadata["help"]
        lines += [f"    {f.name} : {f.type}", f"        {text[0].upper()}{text[1:]}."]
    lines += ["    settings : RunSettings", "        The runs' plant, physics and rig."]
    return "\n".join(lines)


Protocol.__doc__ = (Protocol.__doc__ or "").rstrip() + _attributes_section(Protocol)
