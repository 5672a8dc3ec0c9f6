"""A run's settings: one frozen `RunSettings`, validated and normalised once.

Every entry point that runs simulations takes it — `simulate`, `ClosedLoop`,
`simulate_batch`, the Gymnasium environment, `bench.runs.RunConfig`, sweep files, the
tuning protocol — and the command line builds its options from its fields (help, unit,
choices and default in each field's metadata), so an option is one field here plus its
physics. The checks it is made of (`resolve_physics`, `check_noise`,
`check_integrator`, `check_plant_params`, the memory limit) stay usable on their own.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..physics import actuator
from ..physics.disturbances import check_disturbances, check_payload, noise_bytes
from ..physics.model import (
    INTEGRATORS,
    SOLVERS,
    VARIANTS,
    default_physics,
    integrator_option,
    load_model,
    platform_mass,
    solver_option,
)
from ..physics.params import Params
from ..physics.sensors import check_sensors

__all__ = [
    "DEFAULT_CONTROL_PERIOD",
    "EXACT",
    "INTEGRATORS",
    "MOTORS",
    "NOISE_KEYS",
    "PLANTS",
    "ModelCompileError",
    "RunSettings",
    "check_integrator",
    "check_model_compiles",
    "check_noise",
    "check_plant_params",
    "physics_times",
    "resolve_physics",
    "sample_times",
    "split_settings",
    "steps_per_period",
]

PLANTS = {
    "mujoco": "coupled mechanism simulated by MuJoCo (closed loops, full dynamics)",
    "decoupled": "the paper's model: each motor alone, the oracle's desired load torque as input",
}
"""Plants `simulate` can run."""

EXACT = "exact"
"""`SimulationResult.integrator` of the decoupled plant (exact zero-order hold, no choice)."""

MOTORS = {name: actuator.ACTUATORS[name] for name in ("python", "python_interpreted", "native")}
"""Motor realisations of the MuJoCo plant (the decoupled plant has its own exact motor)."""

NOISE_KEYS = {
    "theta": "standard deviation of the angle noise (rad)",
    "omega": "standard deviation of the speed noise (rad/s)",
    "seed": "seed of the noise generator (integer)",
}
"""Keys of `simulate(noise=...)`."""

DEFAULT_CONTROL_PERIOD = 0.001
"""The controller period Tc of every run unless told (s): the paper's 1 kHz loop."""


def resolve_physics(
    motor: str,
    integrator: str | None,
    dt: float | None,
    control_period: float = DEFAULT_CONTROL_PERIOD,
) -> tuple[str, float]:
    """The run's (integrator, physics step in s): what is given, else the motor's default.

    The one place a run's physics setting is defaulted (`physics.model.default_physics`:
    RK4 at 1 ms for the python motor, implicitfast at 0.5 ms for the native one). A
    control period that the default step does not divide gets the largest step below
    it that does (0.5 ms for a 0.5 ms period, 0.75 ms for 1.5 ms): never a coarser one.
    """
    default_integrator, default_dt = default_physics(motor)
    if dt is None:
        dt = default_dt
        # (a period that is no positive number is refused by RunSettings)
        if isinstance(control_period, int | float) and 0 < control_period < math.inf:
            dt = control_period / math.ceil(control_period / default_dt - 1e-9)
    return default_integrator if integrator is None else integrator, dt


def steps_per_period(dt: float, control_period: float) -> int:
    """Physics steps per control period.

    Raises
    ------
    ValueError
        dt or the period is not positive, or the period is not a whole multiple of dt.
    """
    dt = _positive_seconds("dt", dt)
    control_period = _positive_seconds("control_period", control_period)
    ratio = control_period / dt
    n_sub = round(ratio)
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * ratio:
        raise ValueError(
            f"control_period={control_period!r} s must be a whole multiple of dt={dt!r} s"
        )
    return n_sub


def _positive_seconds(name: str, value) -> float:
    """A finite duration > 0 s; ValueError naming it otherwise (strings and bools too)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ValueError(f"{name} must be a number of seconds, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0 s and finite, got {value!r}")
    return float(value)


def sample_times(duration: float, control_period: float) -> NDArray[np.float64]:
    """The control instants t_k = k·Tc of a run, both ends included (s)."""
    return np.arange(math.floor(duration / control_period + 1e-9) + 1) * control_period


def physics_times(samples: int, n_sub: int, dt: float) -> NDArray[np.float64]:
    """The physics instants of a run of `samples` control instants, n_sub steps apart (s)."""
    return np.arange((samples - 1) * n_sub + 1) * dt


def check_noise(noise: Mapping[str, float] | None) -> None:
    """Raise ValueError for unknown keys or negative deviations in a noise setting."""
    if noise is None:
        return
    if not isinstance(noise, Mapping):
        raise ValueError(f"noise must be a table of {', '.join(NOISE_KEYS)}, got {noise!r}")
    unknown = set(noise) - set(NOISE_KEYS)
    if unknown:
        raise ValueError(f"unknown noise setting(s) {sorted(unknown)}; use {', '.join(NOISE_KEYS)}")
    for key in ("theta", "omega"):
        value = noise.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"noise {key} must be a number, got {value!r}")
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"noise {key} (a standard deviation) must be >= 0, got {value!r}")
    seed = noise.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"noise seed must be a whole number >= 0, got {seed!r}")


def check_integrator(integrator: str, *, plant: str = "mujoco", motor: str = "python") -> None:
    """Raise ValueError for an unknown integrator, or one this plant and motor cannot use.

    The decoupled plant is integrated exactly (only the motor's default is accepted
    there); the native motor refuses RK4 (`actuator.check_actuator_integrator`).
    """
    option = integrator_option(integrator)
    if plant == "decoupled" and integrator != default_physics(motor)[0]:
        raise ValueError(
            f"integrator {integrator!r} applies to the MuJoCo plant only; the decoupled "
            "plant is integrated exactly"
        )
    if plant == "mujoco":
        actuator.check_actuator_integrator(motor, option)


def check_plant_params(
    plant: str,
    params: Params,
    variant: str = "lumped",
    disturbances: Sequence[Mapping[str, Any]] = (),
) -> None:
    """Refuse what this plant cannot model with these parameters, before any work.

    Raises
    ------
    ValueError
        `plant` is "decoupled" and `params` has motor or passive-joint friction (its exact
        ZOH motor has none); `plant` is "mujoco" and MuJoCo refuses to compile the model
        (`check_model_compiles`); or payload steps (checked `disturbances`) that would
        leave the platform without a positive mass.
    """
    if plant == "decoupled" and (params.motor.friction > 0 or params.passive_friction > 0):
        raise ValueError(
            "the decoupled plant has no Coulomb friction (its motor model is linear): set "
            "motor.friction and passive_friction to 0 or use plant 'mujoco'"
        )
    if plant == "mujoco":
        check_model_compiles(params, variant)
    check_payload(disturbances, platform_mass(params, variant))


class ModelCompileError(ValueError):
    """Parameters MuJoCo cannot compile into the mechanism (a ValueError: bad input)."""


def check_model_compiles(params: Params, variant: str = "lumped") -> None:
    """Refuse parameters MuJoCo will not compile (a body lighter than its minimum mass, a
    rod's inertia that breaks A + B >= C, ...), as `maryland-bench model` does, before any
    run: the mechanism is compiled once per parameter set and variant.

    Raises
    ------
    ModelCompileError
        MuJoCo's compiler error, in one line.
    """
    error = _compile_error(params, variant)
    if error is not None:
        raise ModelCompileError(f"MuJoCo cannot compile the model for these parameters: {error}")


@functools.lru_cache(maxsize=64)
def _compile_error(params: Params, variant: str) -> str | None:
    try:
        load_model(params, variant=variant)
    except ValueError as exc:
        return " ".join(str(exc).split())
    return None


RUN_MEMORY_ENV = "MARYLAND_MAX_RUN_GIB"
"""Environment variable raising (or lowering) the memory one run may take, in GiB (default 4)."""

_BYTES_PER_SAMPLE = 1024  # logs and references per control period (~100 floats, rounded up)
_BYTES_PER_STEP = 128  # the reachability check and the decoupled load, per physics step


def max_run_bytes() -> float:
    """The memory limit of one run (bytes): `RUN_MEMORY_ENV` GiB, default 4 GiB."""
    raw = os.environ.get(RUN_MEMORY_ENV, "4")
    try:
        gib = float(raw)
    except ValueError:
        gib = math.nan
    if not (math.isfinite(gib) and gib > 0):  # nan would compare False: no limit at all
        raise ValueError(f"{RUN_MEMORY_ENV}={raw!r} is not a number of GiB > 0")
    return gib * 2**30


def check_run_size(
    duration: float, control_period: float, n_sub: int, extra_bytes: float = 0.0
) -> None:
    """Refuse a run whose sampled series would not fit the memory limit (before allocating).

    `extra_bytes`: what else the run allocates (band-limited noise, `noise_bytes`).
    """
    samples = duration / control_period + 1
    need = samples * (_BYTES_PER_SAMPLE + n_sub * _BYTES_PER_STEP) + extra_bytes
    limit = max_run_bytes()
    if need > limit:
        raise ValueError(
            f"a run of {duration:g} s at {control_period:g} s control period needs about "
            f"{need / 2**30:.3g} GiB, over the limit of {limit / 2**30:.3g} GiB "
            f"(set {RUN_MEMORY_ENV} to change it)"
        )


# ----------------------------------------------------------------------------- RunSettings


def _option(
    help: str,
    *,
    unit: str | None = None,
    choices=None,
    cli: str = "value",
    flag: str | None = None,
) -> dict:
    """A field's metadata: what it means (`help`, `unit`), the names it may take
    (`choices`: the registry itself, never a copy), and how the command line reads it
    (`cli`: "value" for a plain option, "file" for a parameter file, "json" for one table
    as JSON text or a .json/.toml file, "json_list" for tables of those, repeatable,
    "sensors" for one option per `SENSOR_KEYS` entry; `flag`: the option's name where it
    is not the field's)."""
    return {"help": help, "unit": unit, "choices": choices, "cli": cli, "flag": flag}


def _default_physics_help() -> str:
    python, native = default_physics("python"), default_physics("native")
    return (
        f"{python[0]} at {python[1] * 1e3:g} ms with the python motor, {native[0]} at "
        f"{native[1] * 1e3:g} ms with the native one"
    )


def _as_params(value: Any, name: str) -> Params | None:
    """`value` if a `Params` or None; TypeError otherwise."""
    if value is None or isinstance(value, Params):
        return value
    raise TypeError(f"{name} must be maryland_mj.Params, got {type(value).__name__}")


def read_tables(values: Mapping[str, Any]) -> dict[str, Any]:
    """`RunSettings` keywords in a file's form with their parameter tables read: a
    `Params.to_dict()` table (or part of one: the rest default) under ``params`` or
    ``nominal_params`` becomes a `Params`.

    Raises
    ------
    ValueError
        A parameter table with an unknown key or a bad value, named.
    """
    out = dict(values)
    for name in ("params", "nominal_params"):
        if isinstance(out.get(name), Mapping):
            out[name] = Params.from_dict(out[name], source=name)
    return out


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """A run's physics and rig: everything but the controller and the trajectory.

    Frozen; validated and normalised on construction, so a `RunSettings` that exists is
    one a run can start with (bar the trajectory's own reachability). ``dt`` and
    ``integrator`` are stored as resolved (None asks for the motor's default,
    `resolve_physics`), so that a file written from it says what made its numbers;
    `replace` re-resolves what was left to the default. `to_dict`/`from_dict` give and
    take the JSON-ready form that run files, sweep files and tuning files hold.

    Raises
    ------
    TypeError
        `params` or `nominal_params` is not a `Params` (`from_dict` reads tables).
    ValueError
        The first setting that is unknown or out of range, named (a name outside its
        registry, a step that does not divide the control period, an integrator the plant
        or motor cannot use, bad noise, disturbances or sensors, parameters MuJoCo cannot
        compile or the decoupled plant cannot model, a run over the memory limit).
    """

    plant: str = field(default="mujoco", metadata=_option("plant", choices=PLANTS))
    motor: str = field(
        default="python",
        metadata=_option("motor realisation of the MuJoCo plant", choices=MOTORS),
    )
    variant: str = field(
        default="lumped",
        metadata=_option("mass distribution of the MuJoCo model", choices=VARIANTS),
    )
    duration: float | None = field(
        default=None, metadata=_option("run length (default: the trajectory's)", unit="s")
    )
    dt: float | None = field(
        default=None,
        metadata=_option(
            f"physics step (default: the motor's, {_default_physics_help()})", unit="s"
        ),
    )
    integrator: str | None = field(
        default=None,
        metadata=_option(
            f"MuJoCo's integrator (default: the motor's, {_default_physics_help()})",
            choices=INTEGRATORS,
        ),
    )
    solver: str | None = field(
        default=None,
        metadata=_option(
            "MuJoCo's constraint solver of the loop closures (default: MuJoCo's, Newton)",
            choices=SOLVERS,
        ),
    )
    control_period: float = field(
        default=DEFAULT_CONTROL_PERIOD,
        metadata=_option("controller period, a whole multiple of dt", unit="s"),
    )
    params: Params = field(
        default_factory=Params,
        metadata=_option("the plant's parameters (a TOML/JSON parameter file)", cli="file"),
    )
    nominal_params: Params | None = field(
        default=None,
        metadata=_option(
            "what the controller's feed-forward believes (a parameter file; default: the plant's)",
            cli="file",
        ),
    )
    noise: dict[str, Any] | None = field(
        default=None,
        metadata=_option(
            "seeded Gaussian measurement noise, a table "
            + ", ".join(f"{k}: {v}" for k, v in NOISE_KEYS.items()),
            cli="json",
        ),
    )
    disturbances: tuple[dict[str, Any], ...] = field(
        default=(),
        metadata=_option(
            "load torques on the motors (N·m), forces on the platform (N, N·s), payload "
            "steps (kg): tables {kind, shape, time, value, ...} (physics.disturbances)",
            cli="json_list",
            flag="--disturbance",
        ),
    )
    sensors: dict[str, Any] | None = field(
        default=None,
        metadata=_option(
            "the rig's encoder, speed measurement, delay and PWM amplifier (default: ideal)",
            cli="sensors",
        ),
    )

    def __post_init__(self) -> None:
        setattr_ = functools.partial(object.__setattr__, self)
        params = _as_params(self.params, "params")
        setattr_("params", Params() if params is None else params)
        setattr_("nominal_params", _as_params(self.nominal_params, "nominal_params"))
        for what, value, known in (
            ("plant", self.plant, PLANTS),
            ("motor", self.motor, MOTORS),
            ("model variant", self.variant, VARIANTS),
        ):
            if not isinstance(value, str) or value not in known:
                raise ValueError(f"unknown {what} {value!r}; choose one of {sorted(known)}")
        # What was left to the default, so that `replace` can default it again.
        setattr_(
            "_defaulted", frozenset(k for k in ("dt", "integrator") if getattr(self, k) is None)
        )
        integrator, dt = resolve_physics(self.motor, self.integrator, self.dt, self.control_period)
        setattr_("integrator", integrator)
        setattr_("dt", dt)
        check_integrator(integrator, plant=self.plant, motor=self.motor)
        if self.solver is not None:
            solver_option(self.solver)
            if not self.mujoco:
                raise ValueError(
                    "solver applies to the MuJoCo plant only; the decoupled "
                    "plant has no constraints"
                )
        if self.duration is not None:
            setattr_("duration", _positive_seconds("duration", self.duration))
        check_noise(self.noise)
        setattr_("noise", None if self.noise is None else dict(self.noise))
        n_sub = steps_per_period(dt, self.control_period)
        given = self.disturbances
        if given is None:
            given = ()
        if isinstance(given, Mapping) or not isinstance(given, Sequence) or isinstance(given, str):
            raise ValueError(f"disturbances must be a list of tables, got {given!r}")
        checked = check_disturbances(
            given, self.duration, plant=self.plant, control_period=self.control_period
        )
        setattr_("disturbances", tuple(dict(d) for d in given))
        if self.duration is not None:
            check_run_size(
                self.duration, self.control_period, n_sub, noise_bytes(checked, self.control_period)
            )
        sensors = check_sensors(self.sensors, self.control_period, self.duration)
        setattr_("sensors", dict(self.sensors) if self.sensors else None)
        check_plant_params(self.plant, self.params, self.variant, checked)
        setattr_("_derived", (n_sub, checked, sensors))

    # ------------------------------------------------------------------ derived values

    @property
    def steps_per_period(self) -> int:
        """Physics steps per control period."""
        return self._derived[0]

    @property
    def checked_disturbances(self) -> tuple[dict[str, Any], ...]:
        """The disturbances as `physics.disturbances.check_disturbances` normalises them."""
        return self._derived[1]

    @property
    def checked_sensors(self) -> dict[str, Any]:
        """The sensors as `physics.sensors.check_sensors` normalises them ({}: ideal)."""
        return self._derived[2]

    @property
    def mujoco(self) -> bool:
        """Whether the plant is MuJoCo's (the decoupled one has no integrator choice)."""
        return self.plant == "mujoco"

    # ------------------------------------------------------------------ building

    @classmethod
    def of(cls, settings: RunSettings | None = None, /, **overrides: Any) -> RunSettings:
        """`settings` with `overrides` (field names) applied, or new settings from them.

        Raises
        ------
        TypeError
            `settings` is not a `RunSettings`, or an override is no field of it.
        """
        if settings is None:
            cls._check_names(overrides, TypeError)
            return cls(**overrides)
        if not isinstance(settings, RunSettings):
            raise TypeError(
                f"settings must be maryland_mj.RunSettings, got {type(settings).__name__}"
            )
        return settings.replace(**overrides) if overrides else settings

    def replace(self, **changes: Any) -> RunSettings:
        """A copy with `changes`; a physics step or integrator that was defaulted is
        defaulted again (for the new motor or control period), one that was given is kept.

        Raises
        ------
        TypeError
            A change that is no field.
        """
        if not changes:
            return self
        self._check_names(changes, TypeError)
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name in self._defaulted:
            values[name] = None
        return RunSettings(**{**values, **changes})

    def for_duration(self, duration: float) -> RunSettings:
        """These settings with `duration` where none was set (s), checked against it."""
        return self if self.duration is not None else self.replace(duration=duration)

    @classmethod
    def _check_names(cls, names, error: type[Exception]) -> None:
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(names) - set(known))
        if unknown:
            raise error(f"unknown run setting(s) {unknown}; known: {', '.join(known)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields; `from_dict` rebuilds equal settings. The plant's parameters
        are written in full (a file says what the plant was, whatever the defaults become);
        no nominal model and no disturbances are null."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["params"] = self.params.to_dict()
        out["nominal_params"] = (
            None if self.nominal_params is None else self.nominal_params.to_dict()
        )
        out["disturbances"] = [dict(d) for d in self.disturbances] or None
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSettings:
        """Settings from `to_dict`'s form (a subset of keys is fine: the rest default).

        Raises
        ------
        ValueError
            A key that is no field, or any setting `RunSettings` refuses.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"run settings must be a table, got {data!r}")
        cls._check_names(data, ValueError)
        try:
            return cls(**read_tables(data))
        except TypeError as exc:
            raise ValueError(str(exc)) from None


def split_settings(data: Mapping[str, Any], own: Iterable[str]) -> tuple[dict, RunSettings]:
    """A flat table of a file (a run config, a tuning protocol): the keys in `own`, and
    the rest read as `RunSettings` (`RunSettings.from_dict`).

    Raises
    ------
    ValueError
        A remaining key that is no `RunSettings` field, or a setting it refuses.
    """
    own = set(own)
    mine = {k: v for k, v in data.items() if k in own}
    return mine, RunSettings.from_dict({k: v for k, v in data.items() if k not in own})


def option_names(kind: str | None = None) -> tuple[str, ...]:
    """Names of `RunSettings`' fields (those the command line reads as `kind`, if given)."""
    return tuple(
        f.name for f in dataclasses.fields(RunSettings) if kind is None or f.metadata["cli"] == kind
    )
