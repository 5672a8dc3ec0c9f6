"""The closed-loop runner: a controller, a trajectory, a plant (docs/model.md §5–§7).

`simulate` is the one place where control laws and physics meet. Per control period
Tc: read θ, θ̇ at t_k, call `controller.update` exactly once, clip the voltage to
±V_max, hold it for Tc while the plant advances Tc/dt physics steps.

Plants (`PLANTS`):

- "mujoco": the coupled mechanism in MuJoCo (loop closures, full dynamics), motors as
  the Python callback ("python") or MuJoCo's ``<dcmotor>`` ("native");
- "decoupled": the paper's independent-joint model — each motor alone (Jm, Bm,
  eq. 17) with the oracle's load torque along the *desired* motion as an exogenous
  input, integrated exactly (zero-order hold) at dt.

Both plants run in the same loop (`_run_loop`); they differ only in how they measure,
advance, log and diagnose.

A real rig's imperfections are options, all off by default: disturbances (load torques,
pushes on the platform, payload steps; `physics.disturbances`) and sensors (encoder,
measurement delay, PWM levels; `physics.sensors`). Coulomb friction comes with `Params`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy import signal

from maryland_mj.controllers.base import Controller, Observation

from .physics import actuator
from .physics.actuator import CALLBACK_MOTORS, python_motor_callbacks
from .physics.disturbances import (
    DisturbanceSchedule,
    check_disturbances,
    check_payload,
    noise_bytes,
    schedule,
)
from .physics.dynamics import inverse_dynamics, lagrangian
from .physics.kinematics import forward
from .physics.layout import joint_layout, state_from_platform
from .physics.model import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    VARIANTS,
    default_physics,
    integrator_option,
    load_model,
    platform_mass,
)
from .physics.params import Params
from .physics.sensors import check_sensors, quantise_angle, voltage_step
from .physics.trajectories import Trajectory, check_reachable, get_trajectory

__all__ = [
    "DEFAULT_CONTROL_PERIOD",
    "INTEGRATORS",
    "MOTORS",
    "NOISE_KEYS",
    "PLANTS",
    "SimulationDiverged",
    "SimulationResult",
    "check_model_compiles",
    "check_noise",
    "check_plant_params",
    "check_run_settings",
    "resolve_physics",
    "simulate",
    "steps_per_period",
]

PLANTS = {
    "mujoco": "coupled mechanism simulated by MuJoCo (closed loops, full dynamics)",
    "decoupled": "the paper's model: each motor alone, the oracle's desired load torque as input",
}
"""Plants `simulate` can run."""

EXACT = "exact"
"""`SimulationResult.integrator` of the decoupled plant (exact zero-order hold, no choice)."""

MOTORS = {name: actuator.MOTORS[name] for name in ("python", "python_interpreted", "native")}
"""Motor realisations of the MuJoCo plant (the decoupled plant has its own exact motor)."""

NOISE_KEYS = {
    "theta": "standard deviation of the angle noise (rad)",
    "omega": "standard deviation of the speed noise (rad/s)",
    "seed": "seed of the noise generator (integer)",
}
"""Keys of `simulate(noise=...)`."""

CLOSURE_LIMIT_M = 1e-3
"""A loop-closure violation beyond this means the mechanism came apart: divergence."""

CHECK_EVERY = 100
"""Control periods between two divergence checks of the MuJoCo state."""

_BAD_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "bad acceleration (NaN/inf or huge qacc)",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad qpos (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad qvel (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADCTRL: "bad ctrl (NaN/inf)",
}


class SimulationDiverged(RuntimeError):
    """A run that went unstable; carries the time (s) and the reason. No numbers come with it.

    `messages` are MuJoCo's own warnings of the run (they go here, not to MUJOCO_LOG.TXT).
    """

    def __init__(self, time: float, reason: str, messages: tuple[str, ...] = ()) -> None:
        detail = f" ({messages[0]})" if messages else ""
        super().__init__(f"simulation diverged at t={time:.4f} s: {reason}{detail}")
        self.time = time
        self.reason = reason
        self.messages = messages


@contextlib.contextmanager
def mujoco_messages(messages: list[str] | None = None) -> Iterator[list[str]]:
    """Collect MuJoCo's warnings in a list (a new one, or `messages`), not on stdout and
    in MUJOCO_LOG.TXT.

    MuJoCo's warning hook is process-global: the previous one is restored on exit.
    """
    messages = [] if messages is None else messages
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


@dataclass(frozen=True)
class SimulationResult:
    """One run, sampled at the control period: N samples t_k = k·Tc, both ends included.

    Per-joint series have shape (N, 3), limbs (motors) 1, 2, 3.
    """

    t: NDArray[np.float64]
    """Sample times (s), shape (N,)."""
    theta: NDArray[np.float64]
    """Input-link angles θ (rad), as the plant has them (noise-free)."""
    theta_des: NDArray[np.float64]
    """Desired angles θ_d (rad)."""
    omega: NDArray[np.float64]
    """Input-link speeds θ̇ (rad/s)."""
    omega_des: NDArray[np.float64]
    """Desired speeds θ̇_d (rad/s)."""
    voltage: NDArray[np.float64]
    """Motor voltages as applied, after clipping to ±V_max (V)."""
    current: NDArray[np.float64]
    """Armature currents i (A)."""
    torque: NDArray[np.float64]
    """Obtained motor torque Kt·i (N·m)."""
    torque_des: NDArray[np.float64]
    """Desired motor torque τ_oracle(desired motion) + Jm θ̈_d + Bm θ̇_d (N·m)."""
    platform: NDArray[np.float64]
    """Platform position (m); FK(θ) for the decoupled plant (NaN where it has none)."""
    platform_des: NDArray[np.float64]
    """Desired platform position (m)."""
    closure_violation: NDArray[np.float64]
    """Largest loop-closure residual (m), shape (N,); zero for the decoupled plant."""
    tilt: NDArray[np.float64]
    """Platform rotation angle (rad), shape (N,); zero for the decoupled plant."""
    controller: str
    """The controller's name."""
    trajectory: str
    """The trajectory's name."""
    plant: str
    """One of `PLANTS`."""
    motor: str
    """One of `MOTORS`, or "decoupled"."""
    variant: str
    """Mass distribution of the MuJoCo model ("lumped" for the decoupled plant)."""
    dt: float
    """Physics step (s)."""
    control_period: float
    """Control period Tc (s)."""
    params: Params
    """The plant's parameters."""
    switch_times: tuple[float, ...] = ()
    """Instants where the desired pose jumps (s), within the run."""
    controller_config: dict[str, Any] = field(default_factory=dict)
    """`controller.describe()`."""
    wall_time_s: float = 0.0
    """Wall time of the closed loop (s), references excluded."""
    physics_steps: int = 0
    """Physics steps taken."""
    qpos: NDArray[np.float64] | None = None
    """MuJoCo generalised positions at each sample, (N, nq); None for the decoupled plant."""
    messages: tuple[str, ...] = ()
    """MuJoCo's warnings during the run (none in a healthy run)."""
    integrator: str = DEFAULT_INTEGRATOR
    """MuJoCo's integrator (one of `INTEGRATORS`), or `EXACT` for the decoupled plant."""
    disturbances: tuple[dict[str, Any], ...] = ()
    """The run's disturbances, checked (`physics.disturbances`); empty: none."""
    disturbance_starts: tuple[int, ...] = ()
    """Per disturbance, the sample index where it starts acting."""
    sensors: dict[str, Any] = field(default_factory=dict)
    """The run's sensor setting, checked (`physics.sensors`); empty: the ideal rig."""

    def config(self) -> dict[str, Any]:
        """Everything needed to reproduce the run (JSON-serialisable)."""
        return {
            "controller": self.controller,
            "controller_config": self.controller_config,
            "trajectory": self.trajectory,
            "plant": self.plant,
            "motor": self.motor,
            "variant": self.variant,
            "dt": self.dt,
            "integrator": self.integrator,
            "control_period": self.control_period,
            "duration": float(self.t[-1]),
            "params": self.params.to_dict(),
            **({"disturbances": list(self.disturbances)} if self.disturbances else {}),
            **({"sensors": self.sensors} if self.sensors else {}),
        }


# ----------------------------------------------------------------------------- settings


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
        # (a period that is no positive number is refused by check_run_settings)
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


def check_run_settings(
    *,
    plant: str,
    motor: str,
    variant: str,
    dt: float,
    control_period: float,
    duration: float | None,
    noise: Mapping[str, float] | None = None,
    integrator: str | None = None,
    disturbances: list[Mapping[str, Any]] | None = None,
    sensors: Mapping[str, Any] | None = None,
) -> int:
    """Validate the settings of a run before anything is simulated (one place for all).

    `disturbances` and `sensors` are checked against the run (times inside it, a delay
    of whole control periods) when `duration` is given.

    Returns
    -------
    int
        Physics steps per control period.

    Raises
    ------
    ValueError
        The first setting that is unknown or out of range, named.
    """
    for what, value, known in (
        ("plant", plant, PLANTS),
        ("motor", motor, MOTORS),
        ("model variant", variant, VARIANTS),
    ):
        if not isinstance(value, str) or value not in known:
            raise ValueError(f"unknown {what} {value!r}; choose one of {sorted(known)}")
    integrator, dt = resolve_physics(motor, integrator, dt, control_period)
    check_integrator(integrator, plant=plant, motor=motor)
    if duration is not None:
        _positive_seconds("duration", duration)
    check_noise(noise)
    n_sub = steps_per_period(dt, control_period)
    checked = check_disturbances(disturbances, duration, plant=plant, control_period=control_period)
    if duration is not None:
        check_run_size(duration, control_period, n_sub, noise_bytes(checked, control_period))
    check_sensors(sensors, control_period, duration)
    return n_sub


def check_integrator(integrator: str, *, plant: str = "mujoco", motor: str = "python") -> None:
    """Raise ValueError for an unknown integrator, or one this plant and motor cannot use.

    The decoupled plant is integrated exactly (only the motor's default is accepted
    there); the native motor refuses RK4 (`actuator.check_integrator`).
    """
    option = integrator_option(integrator)
    if plant == "decoupled" and integrator != default_physics(motor)[0]:
        raise ValueError(
            f"integrator {integrator!r} applies to the MuJoCo plant only; the decoupled "
            "plant is integrated exactly"
        )
    if plant == "mujoco":
        actuator.check_integrator(motor, option)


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


def check_model_compiles(params: Params, variant: str = "lumped") -> None:
    """Refuse parameters MuJoCo will not compile (a body lighter than its minimum mass, a
    rod's inertia that breaks A + B >= C, ...), as `maryland-bench model` does, before any
    run: the mechanism is compiled once per parameter set and variant.

    Raises
    ------
    ValueError
        MuJoCo's compiler error, in one line.
    """
    error = _compile_error(params, variant)
    if error is not None:
        raise ValueError(f"MuJoCo cannot compile the model for these parameters: {error}")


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


# ----------------------------------------------------------------------------- references


@dataclass(frozen=True)
class _Reference:
    """The desired motion and what it asks of the motors, at the control instants."""

    t: NDArray[np.float64]
    p: NDArray[np.float64]
    theta: NDArray[np.float64]
    omega: NDArray[np.float64]
    alpha: NDArray[np.float64]
    torque_des: NDArray[np.float64]
    voltage_ff: NDArray[np.float64]


def _reference(traj: Trajectory, t: NDArray, prm: Params) -> _Reference:
    p, v, a = traj(t)
    oracle = lagrangian(p, v, a, prm)  # the joint motion comes with it
    motor = prm.motor
    torque_des = oracle.torque + motor.jm * oracle.theta_ddot + motor.bm * oracle.theta_dot
    voltage_ff = motor.ra * torque_des / motor.kt + motor.kv * oracle.theta_dot
    return _Reference(
        t, p, oracle.theta, oracle.theta_dot, oracle.theta_ddot, torque_des, voltage_ff
    )


class _ControllerView:
    """What the controller is shown per sample, as lists of rows (lists index faster).

    The desired motion comes from the true trajectory; the torque and feed-forward
    voltage from the controller's own (nominal) model; measurement noise, the encoder,
    the speed measurement and the delay (`physics.sensors`) act on the plant's θ and θ̇
    here, and only here.
    """

    def __init__(
        self,
        ref: _Reference,
        nominal: _Reference,
        noise: Mapping | None,
        sensors: Mapping[str, Any] | None = None,
        control_period: float = 0.0,
    ) -> None:
        self.t = ref.t.tolist()
        self.theta, self.omega, self.alpha = list(ref.theta), list(ref.omega), list(ref.alpha)
        self.torque, self.voltage = list(nominal.torque_des), list(nominal.voltage_ff)
        self.noise_theta = self.noise_omega = None
        if noise:
            rng = np.random.default_rng(int(noise.get("seed", 0)))
            n = ref.t.size
            sd_theta, sd_omega = float(noise.get("theta", 0.0)), float(noise.get("omega", 0.0))
            self.noise_theta = list(sd_theta * rng.standard_normal((n, 3)))
            self.noise_omega = list(sd_omega * rng.standard_normal((n, 3)))
        sensors = sensors or {}
        self.counts = sensors.get("encoder_counts")
        self.difference = sensors.get("velocity") == "difference"
        self.delay = sensors.get("delay_periods", 0)
        self.rig = bool(self.counts or self.difference or self.delay)
        self.control_period = control_period
        self.measured: list[tuple[NDArray, NDArray]] = []  # what the sensors gave, per sample

    def _measure(self, k: int, theta: NDArray, omega: NDArray) -> tuple[NDArray, NDArray]:
        """The rig's sensors on sample k; returns the measurement of sample k − delay."""
        if self.counts:
            theta = quantise_angle(theta, self.counts)
        if self.difference:
            # Backward difference of what the encoder gave; the rig starts at rest.
            previous = self.measured[k - 1][0] if k else theta
            omega = (theta - previous) / self.control_period
        self.measured.append((theta, omega))
        return self.measured[max(k - self.delay, 0)]

    def observe(self, obs: Observation, k: int, theta: NDArray, omega: NDArray) -> None:
        """Fill `obs` in place with sample k: measured θ, θ̇ (noisy, quantised, delayed as
        set) and the references."""
        if self.noise_theta is not None:
            theta = theta + self.noise_theta[k]
            omega = omega + self.noise_omega[k]
        if self.rig:
            theta, omega = self._measure(k, theta, omega)
        obs.theta, obs.omega = theta, omega
        obs.t = self.t[k]
        obs.theta_des = self.theta[k]
        obs.omega_des = self.omega[k]
        obs.alpha_des = self.alpha[k]
        obs.torque_des = self.torque[k]
        obs.voltage_ff = self.voltage[k]


def clip_voltage(volt, obs: Observation, v_max: float, who: str) -> NDArray:
    """A controller's (or a policy's) voltage, checked and clipped to ±v_max.

    Raises
    ------
    ValueError
        Not three values, or non-finite while the observed state is finite (`who`
        names the source).
    SimulationDiverged
        Non-finite because the state already is.
    """
    if not isinstance(volt, np.ndarray) or volt.shape != (3,):
        volt = np.asarray(volt, dtype=float)
        if volt.shape != (3,):
            raise ValueError(f"{who} returned voltage of shape {volt.shape}, not (3,)")
    values = volt.tolist()  # plain floats: far cheaper than NumPy reductions on 3 items
    if not (max(values) <= v_max and min(values) >= -v_max):  # also catches NaN
        if not np.isfinite(volt).all():
            if not (np.isfinite(obs.theta).all() and np.isfinite(obs.omega).all()):
                raise SimulationDiverged(obs.t, "state became NaN/inf")
            raise ValueError(f"{who} returned non-finite voltage {values}")
        volt = np.minimum(np.maximum(volt, -v_max), v_max)
    return volt


# ----------------------------------------------------------------------------- plants


def _as_slice(index: NDArray) -> slice | NDArray:
    """`index` as a slice when evenly spaced (a view instead of a copy), else itself."""
    index = np.asarray(index)
    steps = np.diff(index)
    if index.size and (steps.size == 0 or (steps[0] > 0 and (steps == steps[0]).all())):
        step = int(steps[0]) if steps.size else 1
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


class _MujocoPlant:
    """The coupled mechanism: MuJoCo steps, logs of qpos, qvel, current and closure residual."""

    def __init__(
        self,
        prm: Params,
        ref: _Reference,
        n_sub: int,
        dt: float,
        motor: str,
        variant: str,
        integrator: str = DEFAULT_INTEGRATOR,
        disturbances: DisturbanceSchedule | None = None,
    ):
        self.prm, self.t, self.n_sub, self.motor = prm, ref.t, n_sub, motor
        self.model = load_model(
            prm, variant=variant, motor=motor, timestep=dt, integrator=integrator
        )
        # After an RK4 step MuJoCo's efc_pos belongs to the last Runge-Kutta stage, not to
        # the state reached: the residual is recomputed at the logged state then. Decided
        # here, from the integrator as resolved, and read by whoever steps this plant (a
        # batch), so that no caller decides it again from an unresolved argument.
        self.remeasure = integrator == "RK4"
        self.disturbances = disturbances
        self._pushed = False  # a disturbance force was applied in the last period
        if disturbances is not None:
            self._platform = joint_layout(self.model).platform_body
            self._mass0 = float(self.model.body_mass[self._platform])
            self._inertia0 = self.model.body_inertia[self._platform].copy()
        # A diverging run must be reported, not silently reset to qpos0 by MuJoCo.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        self.layout = joint_layout(self.model)
        qpos0, _, _ = state_from_platform(self.model, ref.p[0])
        self.data.qpos[:] = qpos0
        mujoco.mj_forward(self.model, self.data)
        n, model, data = ref.t.size, self.model, self.data
        self.nres = 3 * model.neq
        self.qpos_log = np.empty((n, model.nq))
        self.qvel_log = np.empty((n, model.nv))
        self.current = np.empty((n, 3))
        self.residual = np.empty((n, self.nres))
        self.checked = 0  # samples before this one have passed the divergence checks
        # Views of MjData arrays that never move (the efc ones do), fetched once.
        self._qpos, self._qvel, self._act, self._ctrl = data.qpos, data.qvel, data.act, data.ctrl
        self._qfrc, self._xfrc = data.qfrc_applied, data.xfrc_applied
        self._warnings = data.warning.number
        self._theta = _as_slice(self.layout.input_qpos)
        self._hook = None
        self._omega = _as_slice(self.layout.input_dof)

    def running(self) -> contextlib.AbstractContextManager:
        """The Python motor's callback, installed for this run's MjData only (built once)."""
        if self.motor not in CALLBACK_MOTORS:
            return contextlib.nullcontext()
        if self._hook is None:
            compiled = CALLBACK_MOTORS[self.motor]
            self._hook = python_motor_callbacks(
                self.model, self.data, self.prm.motor, compiled=compiled
            )
        return self._hook

    def record(self, k: int) -> tuple[NDArray, NDArray]:
        """Log sample k; return the measured (θ, θ̇) as views of the log (never rewritten)."""
        qpos, qvel = self.qpos_log[k], self.qvel_log[k]
        qpos[:] = self._qpos
        qvel[:] = self._qvel
        self.current[k] = self._act
        self.residual[k] = self.closure_residual()
        return qpos[self._theta], qvel[self._omega]

    def closure_residual(self) -> NDArray:
        """The loop closures' residuals (m), as MuJoCo's constraint rows have them."""
        if self.remeasure:  # harmless: mj_step recomputes every position stage anyway
            mujoco.mj_fwdPosition(self.model, self.data)
        # efc arrays live on MuJoCo's arena and move between steps: fetch them each time.
        return self.data.efc_pos[: self.nres]

    def current_at(self, k: int) -> NDArray:
        """The motor currents logged at sample k (A)."""
        return self.current[k]

    def advance(self, k: int, volt: NDArray) -> None:
        """Hold `volt` for one control period; check for divergence every CHECK_EVERY."""
        self.drive(k, volt)
        mujoco.mj_step(self.model, self.data, self.n_sub)
        self.stepped(k)

    def drive(self, k: int, volt: NDArray) -> None:
        """Set the inputs of period k: the voltage, and the disturbances if any."""
        self._ctrl[:] = volt
        if self.disturbances is not None:
            self._disturb(k)

    def stepped(self, k: int) -> None:
        """Period k has been stepped: check for divergence every CHECK_EVERY periods."""
        if k % CHECK_EVERY == 0:
            self.check(k)

    def _disturb(self, k: int) -> None:
        """Set the disturbances of period k: motor load torques, platform force, payload."""
        d, model = self.disturbances, self.model
        added = d.payload.get(k)
        if added is not None:
            # Mass and inertia are read by every step (MuJoCo's composite inertia), so a
            # change acts from this period on; the disk's inertia scales with its mass.
            mass = self._mass0 + added
            model.body_mass[self._platform] = mass
            model.body_inertia[self._platform] = self._inertia0 * (mass / self._mass0)
        torque, force = d.motor_torque[k], d.platform_force[k]
        if self._pushed or torque.any() or force.any():
            self._qfrc[self._omega] = torque
            self._xfrc[self._platform, :3] = force
            self._pushed = bool(torque.any() or force.any())

    def check(self, k: int) -> None:
        """Raise SimulationDiverged at the first bad sample up to k (earlier ones passed)."""
        start, t = self.checked, self.t
        window = slice(start, k + 1)
        qpos, residual = self.qpos_log[window], self.residual[window]
        for code, what in _BAD_WARNINGS.items():
            if self._warnings[code] > 0:
                bad = ~np.isfinite(qpos).all(axis=1)
                when = t[start + int(np.argmax(bad))] if bad.any() else self.now()
                raise SimulationDiverged(float(when), f"MuJoCo warning: {what}")
        finite = np.isfinite(qpos).all(axis=1) & np.isfinite(residual).all(axis=1)
        if not finite.all():
            raise SimulationDiverged(
                float(t[start + int(np.argmin(finite))]), "state became NaN/inf"
            )
        worst = np.abs(residual).max(axis=1)
        if worst.max() > CLOSURE_LIMIT_M:
            first = int(np.argmax(worst > CLOSURE_LIMIT_M))
            raise SimulationDiverged(
                float(t[start + first]),
                f"loop-closure violation {worst[first]:.3g} m exceeds {CLOSURE_LIMIT_M} m "
                "(the constraint solver lost the mechanism)",
            )
        self.checked = k

    def now(self) -> float:
        """MuJoCo's time of the run (s)."""
        return self.data.time

    def series(self) -> dict[str, NDArray]:
        layout = self.layout
        pose = self.qpos_log[:, layout.platform_qpos : layout.platform_qpos + 7]
        tilt = 2.0 * np.arcsin(np.clip(np.linalg.norm(pose[:, 4:7], axis=1), 0.0, 1.0))
        return {
            "qpos": self.qpos_log,
            "theta": self.qpos_log[:, layout.input_qpos],
            "omega": self.qvel_log[:, layout.input_dof],
            "current": self.current,
            "torque": self.prm.motor.kt * self.current,
            "platform": pose[:, :3].copy(),
            "closure_violation": np.abs(self.residual).max(axis=1),
            "tilt": tilt,
        }


def _motor_discretisation(prm: Params, dt: float) -> tuple[NDArray, NDArray]:
    """Exact ZOH matrices of x = (i, ω, θ), u = (V, τ_load): x⁺ = Ad x + Bd u (eq. 17)."""
    m = prm.motor
    a = np.array(
        [
            [-m.ra / m.la, -m.kv / m.la, 0.0],
            [m.kt / m.jm, -m.bm / m.jm, 0.0],
            [0.0, 1.0, 0.0],
        ]
    )
    b = np.array([[1.0 / m.la, 0.0], [0.0, -1.0 / m.jm], [0.0, 0.0]])
    ad, bd, _, _, _ = signal.cont2discrete((a, b, np.eye(3), np.zeros((3, 2))), dt, method="zoh")
    return ad, bd


class _DecoupledPlant:
    """Each motor alone, driven by the oracle's load along the desired motion (exact ZOH)."""

    def __init__(
        self,
        prm: Params,
        ref: _Reference,
        traj: Trajectory,
        n_sub: int,
        dt: float,
        disturbances: DisturbanceSchedule | None = None,
    ):
        self.prm = prm
        ad, bd = _motor_discretisation(prm, dt)
        n = ref.t.size
        # One control period at once: x_{k+1} = Φ x_k + Γ V_k + w_k, with Φ = Ad^n, Γ the
        # voltage column summed over the n steps, and w_k the load torque's effect — the
        # load (the oracle along the *desired* motion, at every physics step) is
        # exogenous, so all w_k are computed before the loop.
        powers = [np.linalg.matrix_power(ad, j) for j in range(n_sub + 1)]
        self.phit = powers[n_sub].T
        self.gamma_v = sum(powers[n_sub - 1 - j] @ bd[:, 0] for j in range(n_sub))
        gamma_tau = np.stack([powers[n_sub - 1 - j] @ bd[:, 1] for j in range(n_sub)])
        fine = np.arange((n - 1) * n_sub + 1) * dt
        p, v, a = traj(fine)
        load = inverse_dynamics(p, v, a, prm)[:-1].reshape(n - 1, n_sub, 3)
        self.w = np.einsum("kjl,js->kls", load, gamma_tau)  # (period, joint, state)
        if disturbances is not None:  # a load torque on the shaft: minus the load, held
            self.w -= np.einsum("kl,s->kls", disturbances.motor_torque, gamma_tau.sum(axis=0))
        self.x = np.zeros((3, 3))  # rows: joints; columns: i, ω, θ
        self.x[:, 2] = ref.theta[0]
        self._spare, self._drive = np.empty((3, 3)), np.empty((3, 3))  # no allocation per step
        self.t = ref.t
        self.log = np.empty((n, 3, 3))  # x at every sample

    def running(self) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def record(self, k: int) -> tuple[NDArray, NDArray]:
        row = self.log[k]
        row[:] = self.x
        return row[:, 2], row[:, 1]

    def current_at(self, k: int) -> NDArray:
        """The motor currents logged at sample k (A)."""
        return self.log[k, :, 0]

    def advance(self, k: int, volt: NDArray) -> None:
        # x Φ + V Γ + w, summed in that order (as one expression would), in place.
        x = np.dot(self.x, self.phit, self._spare)
        x += np.multiply(volt[:, None], self.gamma_v, self._drive)
        x += self.w[k]
        self._spare, self.x = self.x, x

    def check(self, k: int) -> None:
        finite = np.isfinite(self.log[: k + 1, :, 2]).all(axis=1)
        if not finite.all():
            first = int(np.argmin(finite))
            raise SimulationDiverged(float(self.t[first]), "state became NaN/inf")

    def series(self) -> dict[str, NDArray]:
        n = self.t.size
        current, omega, theta = (np.ascontiguousarray(self.log[:, :, j]) for j in range(3))
        return {
            "theta": theta,
            "omega": omega,
            "current": current,
            "torque": self.prm.motor.kt * current,
            "platform": forward(theta, self.prm, invalid="nan"),
            "closure_violation": np.zeros(n),
            "tilt": np.zeros(n),
        }


class _Running:
    """`ClosedLoop.running`: the warning collector and the plant's motor hook, as one block."""

    __slots__ = ("hook", "loop", "previous")

    def __init__(self, loop: ClosedLoop) -> None:
        self.loop, self.hook = loop, loop.plant.running()

    def __enter__(self) -> None:
        self.previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.loop.messages.append)
        try:
            self.hook.__enter__()
        except BaseException:
            mujoco.set_mju_user_warning(self.previous)
            raise

    def __exit__(self, kind, exc, traceback) -> bool:
        try:
            self.hook.__exit__(kind, exc, traceback)
        finally:
            mujoco.set_mju_user_warning(self.previous)
        if isinstance(exc, SimulationDiverged):  # carry MuJoCo's own words along
            raise SimulationDiverged(exc.time, exc.reason, tuple(self.loop.messages)) from None
        return False


class ClosedLoop:
    """One run, one control period at a time: the one code path of `simulate` and the env.

    Validates the settings, computes the references, builds the plant; then per control
    period k: `observe` logs sample k and returns what the controller sees, `apply` takes
    the voltage for the period (checked, clipped to ±V_max, held for Tc/dt physics steps).
    Stepping needs `running()`: it installs the process-global MuJoCo hooks (the Python
    motor's callback, the warning collector) for this run, and restores them on exit, so
    several runs can be stepped in turn in one process. `result` is the finished run.

    Parameters
    ----------
    trajectory, plant, motor, duration, params, dt, control_period, variant, nominal_params, noise
        As for `simulate` (which has a controller besides).
    integrator : str
    disturbances, sensors
        As for `simulate`.

    Raises
    ------
    TypeError, ValueError
        As `simulate`'s, before anything is simulated.
    """

    mujoco_plant: type = _MujocoPlant
    """The MuJoCo plant's class (a batch of runs steps its own)."""

    def __init__(
        self,
        trajectory: str | Trajectory = "paper",
        *,
        plant: str = "mujoco",
        motor: str = "python",
        duration: float | None = None,
        params: Params | None = None,
        dt: float | None = None,
        control_period: float = DEFAULT_CONTROL_PERIOD,
        variant: str = "lumped",
        nominal_params: Params | None = None,
        noise: Mapping[str, float] | None = None,
        integrator: str | None = None,
        disturbances: list[Mapping[str, Any]] | None = None,
        sensors: Mapping[str, Any] | None = None,
    ) -> None:
        if params is not None and not isinstance(params, Params):
            raise TypeError(f"params must be maryland_mj.Params, got {type(params).__name__}")
        self.params = prm = Params() if params is None else params
        self.trajectory = traj = get_trajectory(trajectory)
        if duration is None:
            duration = traj.duration
        integrator, dt = resolve_physics(motor, integrator, dt, control_period)
        self.n_sub = check_run_settings(
            plant=plant,
            motor=motor,
            variant=variant,
            dt=dt,
            control_period=control_period,
            duration=duration,
            noise=noise,
            integrator=integrator,
            disturbances=disturbances,
            sensors=sensors,
        )
        self.disturbances = check_disturbances(
            disturbances, duration, plant=plant, control_period=control_period
        )
        check_plant_params(plant, prm, variant, self.disturbances)
        self.sensors = check_sensors(sensors, control_period, duration)
        self.duration, self.dt, self.control_period = float(duration), dt, control_period
        self.integrator = integrator if plant == "mujoco" else EXACT
        self.plant_name, self.motor, self.variant = plant, motor, variant
        self.t = sample_times(self.duration, control_period)
        check_reachable(traj, physics_times(self.t.size, self.n_sub, dt), prm)
        self.ref = _reference(traj, self.t, prm)
        nominal = self.ref if nominal_params is None else _reference(traj, self.t, nominal_params)
        self.view = _ControllerView(self.ref, nominal, noise, self.sensors, control_period)
        self.v_max = prm.motor.v_max
        bits = self.sensors.get("pwm_bits")
        self.pwm_step = voltage_step(self.v_max, bits) if bits else None
        pushes = schedule(self.disturbances, self.t, control_period) if self.disturbances else None
        self.disturbance_starts = pushes.start if pushes is not None else ()
        self.started = time.perf_counter()
        self.plant = (
            self.mujoco_plant(prm, self.ref, self.n_sub, dt, motor, variant, integrator, pushes)
            if plant == "mujoco"
            else _DecoupledPlant(prm, self.ref, traj, self.n_sub, dt, pushes)
        )
        self.voltage = np.empty((self.t.size, 3))
        self.messages: list[str] = []
        self.obs = Observation()
        self.theta: NDArray | None = None  # the plant's angles at the sample observed last
        self.k = 0
        self.last = self.t.size - 1

    def running(self) -> _Running:
        """This run's MuJoCo hooks installed (motor callback, warnings), restored after.

        Cheap to enter again and again (an environment enters it once per step).
        """
        return _Running(self)

    def observe(self) -> Observation:
        """Log sample k and return the observation at t_k (the same object, refilled)."""
        theta, omega = self.plant.record(self.k)
        self.theta = theta  # the plant's own angles at sample k, for `errors`
        self.view.observe(self.obs, self.k, theta, omega)
        return self.obs

    def errors(self) -> tuple[NDArray, NDArray]:
        """θ_d − θ (rad) and Tm_des − Kt·i (N·m) at the sample observed last (call it after
        `observe`), from the plant's own state, without measurement noise: what the SSE
        metrics sum."""
        k = self.k - 1 if self.finished else self.k
        return (
            self.ref.theta[k] - self.theta,
            self.ref.torque_des[k] - self.params.motor.kt * self.plant.current_at(k),
        )

    def apply(self, volt, who: str = "controller") -> NDArray:
        """Hold the voltage for control period k, checked and clipped; return it as applied.

        After the last sample nothing is stepped: the run is complete (`finished`).
        """
        try:
            volt = clip_voltage(volt, self.obs, self.v_max, who)
        except SimulationDiverged:
            self.plant.check(self.k)  # names the cause when the plant can
            raise
        if self.pwm_step is not None:  # the amplifier's levels; ±V_max is one of them
            volt = np.round(volt / self.pwm_step) * self.pwm_step
        k = self.k
        self.voltage[k] = volt
        if k == self.last:
            self.plant.check(k)
            self.k = k + 1
        else:
            self.plant.advance(k, volt)
            self.k = k + 1
        return volt

    @property
    def finished(self) -> bool:
        """Every sample has been observed and given its voltage."""
        return self.k > self.last

    def result(self, controller: Controller) -> SimulationResult:
        """The finished run (its logs; the controller named in it)."""
        if not self.finished:
            raise RuntimeError(f"the run is at sample {self.k} of {self.t.size}: not finished")
        ref, traj = self.ref, self.trajectory
        mujoco_plant = self.plant_name == "mujoco"
        return SimulationResult(
            t=self.t,
            theta_des=ref.theta,
            omega_des=ref.omega,
            torque_des=ref.torque_des,
            platform_des=ref.p,
            voltage=self.voltage,
            controller=controller.name,
            controller_config=controller.describe(),
            trajectory=traj.name,
            plant=self.plant_name,
            motor=self.motor if mujoco_plant else "decoupled",
            variant=self.variant if mujoco_plant else "lumped",
            dt=self.dt,
            control_period=self.control_period,
            params=self.params,
            switch_times=tuple(s for s in traj.switch_times if s <= self.duration),
            physics_steps=self.last * self.n_sub,
            **self.plant.series(),
            messages=tuple(self.messages),
            wall_time_s=time.perf_counter() - self.started,
            integrator=self.integrator,
            disturbances=self.disturbances,
            disturbance_starts=self.disturbance_starts,
            sensors=self.sensors,
        )


# ----------------------------------------------------------------------------- simulate


def simulate(
    controller: Controller,
    trajectory: str | Trajectory = "paper",
    *,
    plant: str = "mujoco",
    motor: str = "python",
    duration: float | None = None,
    params: Params | None = None,
    dt: float | None = None,
    control_period: float = DEFAULT_CONTROL_PERIOD,
    variant: str = "lumped",
    nominal_params: Params | None = None,
    noise: Mapping[str, float] | None = None,
    integrator: str | None = None,
    disturbances: list[Mapping[str, Any]] | None = None,
    sensors: Mapping[str, Any] | None = None,
) -> SimulationResult:
    """Run a controller on a trajectory in a plant (see the module docstring).

    Parameters
    ----------
    controller : controllers.Controller
        Reset once, then updated exactly once per control period.
    trajectory : str or Trajectory
        A name from `trajectories.TRAJECTORIES` or a `Trajectory` object.
    plant : str
        One of `PLANTS`.
    motor : str
        One of `MOTORS` (MuJoCo plant only).
    duration : float, optional
        Run length (s); default the trajectory's.
    params : Params, optional
        The plant (default: `Params()`).
    dt : float, optional
        Physics step (s); default the motor's (`resolve_physics`: 1 ms with the python
        motor, 0.5 ms with the native one).
    control_period : float
        Controller period Tc (s), a whole multiple of dt; default 1 ms.
    variant : str
        Mass distribution of the MuJoCo model, one of `model.VARIANTS`.
    nominal_params : Params, optional
        What the controller believes: its feed-forward ``obs.torque_des`` and
        ``obs.voltage_ff`` are computed from these (default: the plant's), for plant
        mismatch studies.
    noise : mapping, optional
        Seeded Gaussian measurement noise on what the controller sees, keys
        `NOISE_KEYS`: {"theta": σ (rad), "omega": σ (rad/s), "seed": int}.
    integrator : str, optional
        MuJoCo's integrator, one of `INTEGRATORS` (MuJoCo plant only); default the
        motor's: "RK4" (positions, velocities and motor currents to 4th order; the
        accuracy criterion of docs/accuracy.md) with the python motor, "implicitfast"
        with the native one, which refuses RK4.
    disturbances : list of mappings, optional
        Load torques on the motors, forces on the platform, payload steps, each a table
        {"kind", "shape", "time", "value", ...} (`physics.disturbances`; N·m, N or N·s
        in the world frame, kg); the decoupled plant takes only "motor_torque".
    sensors : mapping, optional
        The rig's encoder, speed measurement, delay and PWM amplifier, keys
        `physics.sensors.SENSOR_KEYS` (default: ideal sensors and amplifier).

    Returns
    -------
    SimulationResult

    Raises
    ------
    TypeError
        `controller` is not a `maryland_mj.controllers.Controller`.
    ValueError
        Bad settings or an unreachable trajectory (before simulating); a controller
        that returns a voltage of the wrong shape or a non-finite one from a finite state.
    SimulationDiverged
        The run went unstable (NaN state, MuJoCo's bad-state warnings, or a loop-closure
        violation beyond `CLOSURE_LIMIT_M`).
    """
    if not isinstance(controller, Controller):
        raise TypeError(
            f"controller must be a controllers.Controller, got {type(controller).__name__}"
        )
    loop = ClosedLoop(
        trajectory,
        plant=plant,
        motor=motor,
        duration=duration,
        params=params,
        dt=dt,
        control_period=control_period,
        variant=variant,
        nominal_params=nominal_params,
        noise=noise,
        integrator=integrator,
        disturbances=disturbances,
        sensors=sensors,
    )
    controller.reset(control_period, loop.v_max)
    who = f"controller {controller.name!r}"
    observe, apply, update = loop.observe, loop.apply, controller.update  # looked up once
    with loop.running():
        for _ in range(loop.t.size):
            apply(update(observe()), who)
    return loop.result(controller)
