"""The closed-loop runner: a controller, a trajectory, a plant (SPEC §3–§5).

`simulate` is the one place where control laws and physics meet. Per control
period Tc: read θ, θ̇ at t_k, call `controller.update` exactly once, clip the
voltage to ±V_max, hold it for Tc while the plant advances Tc/dt physics steps.

Plants:
- "mujoco": the coupled mechanism in MuJoCo (loop closures, full dynamics), motors
  as the Python callback ("python") or MuJoCo's <dcmotor> ("native");
- "decoupled": the paper's independent-joint model — each motor alone (Jm, Bm,
  eq. 17) with the oracle's load torque along the *desired* motion as an exogenous
  input, integrated exactly (zero-order hold) at dt.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from controllers.base import Controller, Observation

from .actuator import python_motor_callbacks
from .dynamics import inverse_dynamics, lagrangian
from .kinematics import forward, state_from_platform
from .model import joint_layout, load_model
from .params import Params
from .trajectories import Trajectory, check_reachable, get_trajectory

__all__ = ["PLANTS", "SimulationDiverged", "SimulationResult", "simulate"]

PLANTS = {
    "mujoco": "coupled mechanism simulated by MuJoCo (closed loops, full dynamics)",
    "decoupled": "the paper's model: each motor alone, the oracle's desired load torque as input",
}

CLOSURE_LIMIT_M = 1e-3
"""A loop-closure violation beyond this means the mechanism came apart: divergence."""

_BAD_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "bad acceleration (NaN/inf or huge qacc)",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad qpos (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad qvel (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADCTRL: "bad ctrl (NaN/inf)",
}


class SimulationDiverged(RuntimeError):
    """A run that went unstable; carries the time (s) and the reason. No numbers come with it."""

    def __init__(self, time: float, reason: str) -> None:
        super().__init__(f"simulation diverged at t={time:.4f} s: {reason}")
        self.time = time
        self.reason = reason


@dataclass(frozen=True)
class SimulationResult:
    """A run, sampled at the control period. Per-joint series have shape (N, 3), limb order.

    t (s); theta, theta_des (rad); omega, omega_des (rad/s); voltage (V, as applied,
    after clipping); current (A); torque = Kt·i (N·m); torque_des = τ_oracle(desired)
    + Jm θ̈_d + Bm θ̇_d (N·m); platform, platform_des (N, 3) (m); closure_violation (N,)
    largest loop-closure residual (m); tilt (N,) platform rotation angle (rad). For the
    decoupled plant, platform is FK(θ) and closure_violation, tilt are zero.
    """

    t: NDArray[np.float64]
    theta: NDArray[np.float64]
    theta_des: NDArray[np.float64]
    omega: NDArray[np.float64]
    omega_des: NDArray[np.float64]
    voltage: NDArray[np.float64]
    current: NDArray[np.float64]
    torque: NDArray[np.float64]
    torque_des: NDArray[np.float64]
    platform: NDArray[np.float64]
    platform_des: NDArray[np.float64]
    closure_violation: NDArray[np.float64]
    tilt: NDArray[np.float64]
    controller: str
    trajectory: str
    plant: str
    motor: str
    variant: str
    dt: float
    control_period: float
    params: Params
    switch_times: tuple[float, ...] = ()
    controller_config: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    physics_steps: int = 0
    qpos: NDArray[np.float64] | None = None
    """(N, nq) MuJoCo generalised positions at each sample (None for the decoupled plant)."""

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
            "control_period": self.control_period,
            "duration": float(self.t[-1]),
            "params": self.params.to_dict(),
        }


@dataclass(frozen=True)
class _Reference:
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


def steps_per_period(dt: float, control_period: float) -> int:
    """Physics steps per control period; ValueError unless a whole number >= 1."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    if not control_period > 0:
        raise ValueError(f"control_period must be > 0 s, got {control_period!r}")
    ratio = control_period / dt
    n_sub = round(ratio)
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * ratio:
        raise ValueError(
            f"control_period={control_period!r} s must be a whole multiple of dt={dt!r} s"
        )
    return n_sub


def simulate(
    controller: Controller,
    trajectory: str | Trajectory = "paper",
    *,
    plant: str = "mujoco",
    motor: str = "python",
    duration: float | None = None,
    params: Params | None = None,
    dt: float = 0.0005,
    control_period: float = 0.001,
    variant: str = "lumped",
    model_params: Params | None = None,
    noise: dict[str, float] | None = None,
) -> SimulationResult:
    """Run `controller` on `trajectory` in `plant`; see the module docstring.

    duration defaults to the trajectory's (s). dt is the physics step (s) and
    control_period the controller's (s), a whole multiple of dt. `params` is the plant;
    `model_params` what the controller believes (its feed-forward obs.torque_des and
    obs.voltage_ff; default: the plant's), for plant-mismatch studies. `noise` adds
    seeded Gaussian measurement noise to what the controller sees:
    {"theta": σ (rad), "omega": σ (rad/s), "seed": int}. Raises ValueError for bad input
    (before simulating) and SimulationDiverged when the run goes unstable.
    """
    if not isinstance(controller, Controller):
        raise TypeError(
            f"controller must be a controllers.Controller, got {type(controller).__name__}"
        )
    if plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r}; choose one of {sorted(PLANTS)}")
    if motor not in ("python", "native"):
        raise ValueError(f"unknown motor {motor!r}; choose 'python' or 'native'")
    prm = Params() if params is None else params
    traj = get_trajectory(trajectory)
    duration = traj.duration if duration is None else float(duration)
    if not duration > 0 or not math.isfinite(duration):
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    n_sub = steps_per_period(dt, control_period)
    n = math.floor(duration / control_period + 1e-9) + 1
    t = np.arange(n) * control_period
    fine = np.arange((n - 1) * n_sub + 1) * dt
    check_reachable(traj, fine, prm)
    ref = _reference(traj, t, prm)
    believed = ref if model_params is None else _reference(traj, t, model_params)
    measurement_noise = _noise(noise, n)
    controller.reset(control_period, prm.motor.v_max)

    start = time.perf_counter()
    feed = _Feed(ref, believed, measurement_noise)
    if plant == "mujoco":
        rec = _run_mujoco(controller, ref, feed, prm, n_sub, dt, motor, variant)
    else:
        rec = _run_decoupled(controller, ref, feed, traj, prm, n_sub, dt)
    wall = time.perf_counter() - start
    return SimulationResult(
        t=t,
        theta_des=ref.theta,
        omega_des=ref.omega,
        torque_des=ref.torque_des,
        platform_des=ref.p,
        controller=controller.name,
        controller_config=controller.describe(),
        trajectory=traj.name,
        plant=plant,
        motor=motor if plant == "mujoco" else "decoupled",
        variant=variant if plant == "mujoco" else "lumped",
        dt=dt,
        control_period=control_period,
        params=prm,
        switch_times=tuple(s for s in traj.switch_times if s <= duration),
        wall_time_s=wall,
        physics_steps=(n - 1) * n_sub,
        **rec,
    )


def _noise(noise: dict[str, float] | None, n: int):
    """Seeded measurement noise (θ, θ̇) per sample, or None."""
    if not noise:
        return None
    unknown = set(noise) - {"theta", "omega", "seed"}
    if unknown:
        raise ValueError(f"unknown noise setting(s) {sorted(unknown)}; use theta, omega, seed")
    sd_theta, sd_omega = float(noise.get("theta", 0.0)), float(noise.get("omega", 0.0))
    if not (sd_theta >= 0 and sd_omega >= 0):
        raise ValueError(f"noise standard deviations must be >= 0, got {noise}")
    rng = np.random.default_rng(int(noise.get("seed", 0)))
    return sd_theta * rng.standard_normal((n, 3)), sd_omega * rng.standard_normal((n, 3))


class _Feed:
    """Per-sample references as lists of rows, so the loop indexes lists, not arrays.

    The controller's view: desired motion (from the true trajectory), its model's torque
    and feed-forward voltage, and the measurement noise to add to θ and θ̇.
    """

    def __init__(self, ref: _Reference, believed: _Reference, noise=None) -> None:
        self.t = ref.t.tolist()
        self.theta, self.omega, self.alpha = list(ref.theta), list(ref.omega), list(ref.alpha)
        self.torque, self.voltage = list(believed.torque_des), list(believed.voltage_ff)
        self.noise_theta = None if noise is None else list(noise[0])
        self.noise_omega = None if noise is None else list(noise[1])


def _apply(controller: Controller, feed: _Feed, k: int, obs: Observation, v_max: float):
    """Fill obs with the references at sample k, call the controller once, clip its voltage."""
    obs.t = feed.t[k]
    obs.theta_des = feed.theta[k]
    obs.omega_des = feed.omega[k]
    obs.alpha_des = feed.alpha[k]
    obs.torque_des = feed.torque[k]
    obs.voltage_ff = feed.voltage[k]
    volt = controller.update(obs)
    if not isinstance(volt, np.ndarray) or volt.shape != (3,):
        volt = np.asarray(volt, dtype=float)
        if volt.shape != (3,):
            raise ValueError(
                f"controller {controller.name!r} returned voltage of shape {volt.shape}, not (3,)"
            )
    values = volt.tolist()  # plain floats: far cheaper than NumPy reductions on 3 items
    if not (max(values) <= v_max and min(values) >= -v_max):  # also catches NaN
        if not np.isfinite(volt).all():
            if not (np.isfinite(obs.theta).all() and np.isfinite(obs.omega).all()):
                raise SimulationDiverged(obs.t, "state became NaN/inf")
            raise ValueError(f"controller {controller.name!r} returned non-finite voltage {values}")
        volt = np.minimum(np.maximum(volt, -v_max), v_max)
    return volt


def _run_mujoco(controller, ref, feed, prm, n_sub, dt, motor, variant) -> dict[str, NDArray]:
    model = load_model(prm, variant=variant, motor=motor, timestep=dt)
    # A diverging run must be reported, not silently reset to qpos0 by MuJoCo.
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    data = mujoco.MjData(model)
    layout = joint_layout(model)
    qpos0, _, _ = state_from_platform(model, ref.p[0])
    data.qpos[:] = qpos0
    mujoco.mj_forward(model, data)
    n = ref.t.size
    nres = 3 * model.neq
    qpos_log = np.empty((n, model.nq))
    qvel_log = np.empty((n, model.nv))
    current = np.empty((n, 3))
    voltage = np.empty((n, 3))
    residual = np.empty((n, nres))
    # efc arrays live on MuJoCo's arena and move between steps: fetch them each time.
    qpos, qvel, act, ctrl = data.qpos, data.qvel, data.act, data.ctrl
    iq, iv = layout.input_qpos, layout.input_dof
    obs = Observation()
    v_max = prm.motor.v_max
    check_every, checked = 100, 0
    noisy = feed.noise_theta is not None
    step = mujoco.mj_step
    callbacks = (
        python_motor_callbacks(model, data, prm.motor)
        if motor == "python"
        else contextlib.nullcontext()
    )
    with callbacks:
        for k in range(n):
            qpos_log[k] = qpos
            qvel_log[k] = qvel
            current[k] = act
            residual[k] = data.efc_pos[:nres]
            obs.theta = qpos[iq]
            obs.omega = qvel[iv]
            if noisy:
                obs.theta = obs.theta + feed.noise_theta[k]
                obs.omega = obs.omega + feed.noise_omega[k]
            try:
                volt = _apply(controller, feed, k, obs, v_max)
            except SimulationDiverged:
                _check_mujoco(data, ref.t, checked, k, qpos_log, residual)  # names the cause
                raise
            voltage[k] = volt
            if k == n - 1:
                break
            ctrl[:] = volt
            step(model, data, n_sub)
            if k % check_every == 0:
                _check_mujoco(data, ref.t, checked, k, qpos_log, residual)
                checked = k
    _check_mujoco(data, ref.t, checked, n - 1, qpos_log, residual)
    pose = qpos_log[:, layout.platform_qpos : layout.platform_qpos + 7]
    tilt = 2.0 * np.arcsin(np.clip(np.linalg.norm(pose[:, 4:7], axis=1), 0.0, 1.0))
    return {
        "qpos": qpos_log,
        "theta": qpos_log[:, iq],
        "omega": qvel_log[:, iv],
        "voltage": voltage,
        "current": current,
        "torque": prm.motor.kt * current,
        "platform": pose[:, :3].copy(),
        "closure_violation": np.abs(residual).max(axis=1),
        "tilt": tilt,
    }


def _check_mujoco(data, t, start, k, qpos_log, residual) -> None:
    """Raise SimulationDiverged at the first bad sample in start..k (earlier ones were checked)."""
    window = slice(start, k + 1)
    for code, what in _BAD_WARNINGS.items():
        if data.warning[code].number > 0:
            bad = ~np.isfinite(qpos_log[window]).all(axis=1)
            when = t[start + int(np.argmax(bad))] if bad.any() else data.time
            raise SimulationDiverged(float(when), f"MuJoCo warning: {what}")
    finite = np.isfinite(qpos_log[window]).all(axis=1) & np.isfinite(residual[window]).all(axis=1)
    if not finite.all():
        first = start + int(np.argmin(finite))
        raise SimulationDiverged(float(t[first]), "state became NaN/inf")
    worst = np.abs(residual[window]).max(axis=1)
    if worst.max() > CLOSURE_LIMIT_M:
        first = int(np.argmax(worst > CLOSURE_LIMIT_M))
        raise SimulationDiverged(
            float(t[start + first]),
            f"loop-closure violation {worst[first]:.3g} m exceeds {CLOSURE_LIMIT_M} m "
            "(the constraint solver lost the mechanism)",
        )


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
    aug = np.zeros((5, 5))
    aug[:3, :3], aug[:3, 3:] = a, b
    phi = expm(aug * dt)
    return phi[:3, :3], phi[:3, 3:]


def _run_decoupled(controller, ref, feed, traj, prm, n_sub, dt) -> dict[str, NDArray]:
    ad, bd = _motor_discretisation(prm, dt)
    n = ref.t.size
    # One control period at once: x_{k+1} = Φ x_k + Γ V_k + w_k, with Φ = Ad^n, Γ the
    # voltage column summed over the n steps, and w_k the load torque's effect — the load
    # (the oracle along the *desired* motion, at every physics step) is exogenous, so all
    # w_k are computed before the loop.
    powers = [np.linalg.matrix_power(ad, j) for j in range(n_sub + 1)]
    phi = powers[n_sub]
    gamma_v = sum(powers[n_sub - 1 - j] @ bd[:, 0] for j in range(n_sub))
    gamma_tau = np.stack([powers[n_sub - 1 - j] @ bd[:, 1] for j in range(n_sub)])  # (n_sub, 3)
    fine = np.arange((n - 1) * n_sub + 1) * dt
    p, v, a = traj(fine)
    load = inverse_dynamics(p, v, a, prm)[:-1].reshape(n - 1, n_sub, 3)
    w = np.einsum("kjl,js->kls", load, gamma_tau)  # (period, joint, state)
    phit = phi.T
    x = np.zeros((3, 3))  # rows: joints; columns: i, ω, θ
    x[:, 2] = ref.theta[0]
    theta = np.empty((n, 3))
    omega = np.empty((n, 3))
    voltage = np.empty((n, 3))
    current = np.empty((n, 3))
    obs = Observation()
    v_max = prm.motor.v_max
    noisy = feed.noise_theta is not None
    for k in range(n):
        current[k], omega[k], theta[k] = x[:, 0], x[:, 1], x[:, 2]
        obs.theta, obs.omega = theta[k], omega[k]
        if noisy:
            obs.theta = obs.theta + feed.noise_theta[k]
            obs.omega = obs.omega + feed.noise_omega[k]
        volt = _apply(controller, feed, k, obs, v_max)
        voltage[k] = volt
        if k == n - 1:
            break
        x = x @ phit + volt[:, None] * gamma_v + w[k]
    if not np.isfinite(theta).all():
        first = int(np.argmin(np.isfinite(theta).all(axis=1)))
        raise SimulationDiverged(float(ref.t[first]), "state became NaN/inf")
    platform = forward(theta, prm, invalid="nan")
    return {
        "theta": theta,
        "omega": omega,
        "voltage": voltage,
        "current": current,
        "torque": prm.motor.kt * current,
        "platform": platform,
        "closure_violation": np.zeros(n),
        "tilt": np.zeros(n),
    }
