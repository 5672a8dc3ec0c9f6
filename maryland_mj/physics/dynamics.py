"""Inverse dynamics of the manipulator: the Lagrangian oracle (eqs. 6–16, docs/model.md §4)
and the same torques computed by MuJoCo itself, so each checks the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from .kinematics import limb_state, to_world
from .layout import joint_layout, model_params, state_from_platform
from .params import Params

__all__ = [
    "InverseDynamics",
    "closure_jacobian",
    "forward_dynamics",
    "inverse_dynamics",
    "joint_space_model",
    "joint_space_torque",
    "joint_space_voltage",
    "lagrangian",
    "mujoco_inverse_dynamics",
]

# Singular values below this fraction of the largest count as zero in the closure
# Jacobian (its exact null space has dimension 3: the mechanism's degrees of freedom).
_NULL_RCOND = 1e-10


@dataclass(frozen=True)
class InverseDynamics:
    """The oracle's result; arrays of shape (..., 3), limbs 1, 2, 3."""

    torque: NDArray[np.float64]
    """Load torque τ_i at input axis i (N·m), eqs. 14–16."""
    multipliers: NDArray[np.float64]
    """Lagrange multipliers λ_i of the constraints Γ_i (N/m)."""
    theta: NDArray[np.float64]
    """Input angles (rad)."""
    theta_dot: NDArray[np.float64]
    """Input rates (rad/s)."""
    theta_ddot: NDArray[np.float64]
    """Input accelerations (rad/s²)."""


def lagrangian(
    p: ArrayLike,
    v: ArrayLike,
    a: ArrayLike,
    params: Params | None = None,
    external_force: ArrayLike | None = None,
) -> InverseDynamics:
    """Solve the lumped Lagrange equations (8) with multipliers for a platform motion.

    Platform rows: (m_p + 3m_b)(p̈ + g e_z) + Σ_i λ_i ∂Γ_i/∂p = F_ext, solved for λ;
    input rows: τ_i = I θ̈_i + (½m_a + m_b) g a cos θ_i + λ_i ∂Γ_i/∂θ_i, with
    I = I_m + m_a a²/3 + m_b a², Γ_i = |C_i − B_i|² − b², ∂Γ_i/∂p = 2 R_i u_i and
    ∂Γ_i/∂θ_i = 2a (c_x sin θ_i − c_z cos θ_i) (limb frame; the geometric sign).

    Parameters
    ----------
    p, v, a : array_like, shape (..., 3)
        Platform position (m), velocity (m/s), acceleration (m/s²).
    params : Params, optional
        Geometry and masses (default: `Params()`).
    external_force : array_like, shape (..., 3), optional
        Force on the platform (N), world frame.

    Returns
    -------
    InverseDynamics
    """
    params = Params() if params is None else params
    p = np.asarray(p, dtype=float)
    v = np.broadcast_to(np.asarray(v, dtype=float), p.shape)
    a = np.broadcast_to(np.asarray(a, dtype=float), p.shape)
    force = np.zeros(p.shape) if external_force is None else np.asarray(external_force, float)
    ls = limb_state(p, v, a, params)
    theta, c, u = ls.theta, ls.geometry.c, ls.geometry.u
    dgamma_dp = 2.0 * to_world(u)  # (..., limb, xyz)
    dgamma_dtheta = 2.0 * params.a * (c[..., 0] * np.sin(theta) - c[..., 2] * np.cos(theta))
    gravity = np.array([0.0, 0.0, params.g])
    rhs = force - params.moving_mass * (a + gravity)
    # Σ_i λ_i ∂Γ_i/∂p = rhs: columns of the 3×3 matrix are ∂Γ_i/∂p.
    lam = np.linalg.solve(np.swapaxes(dgamma_dp, -1, -2), rhs[..., None])[..., 0]
    tau = (
        params.input_inertia * ls.theta_ddot
        + (0.5 * params.m_a + params.m_b) * params.g * params.a * np.cos(theta)
        + lam * dgamma_dtheta
    )
    return InverseDynamics(
        torque=tau,
        multipliers=lam,
        theta=theta,
        theta_dot=ls.theta_dot,
        theta_ddot=ls.theta_ddot,
    )


def inverse_dynamics(
    p: ArrayLike, v: ArrayLike, a: ArrayLike, params: Params | None = None
) -> NDArray[np.float64]:
    """The oracle's load torques to move the platform along (p, ṗ, p̈).

    Eqs. 14–16 with the geometric `r − h` (docs/model.md §4).

    Parameters
    ----------
    p, v, a : array_like, shape (..., 3)
        Platform position (m), velocity (m/s), acceleration (m/s²).
    params : Params, optional
        Geometry and masses (default: `Params()`).

    Returns
    -------
    ndarray, shape (..., 3)
        τ_i (N·m) at the input axes, limbs 1, 2, 3; the rotor's own Jm θ̈ + Bm θ̇ is not
        included.
    """
    return lagrangian(p, v, a, params).torque


def forward_dynamics(
    p: ArrayLike, v: ArrayLike, motor_torque: ArrayLike, params: Params | None = None
) -> NDArray[np.float64]:
    """The oracle solved for the platform acceleration under given motor torques.

    The torque at motor shaft i that a platform motion needs, τ_i(p, ṗ, p̈) + Jm θ̈_i +
    Bm θ̇_i (`lagrangian` plus the rotor, as the runner's desired torque), is affine in
    p̈: evaluated at p̈ = 0 and at the three unit accelerations it gives T = T₀ + A p̈,
    solved here for p̈. An independent forward-dynamics model of the lumped plant: with
    the motor's La di/dt = V − Ra i − Kv θ̇ and Kt i as `motor_torque` it is an ODE for
    (p, ṗ, i) that a general-purpose integrator can solve to any accuracy.

    Parameters
    ----------
    p, v : array_like, shape (..., 3)
        Platform position (m) and velocity (m/s).
    motor_torque : array_like, shape (..., 3)
        Torque of each motor on its input axis (N·m), limbs 1, 2, 3.
    params : Params, optional
        Geometry, masses and rotor (default: `Params()`).

    Returns
    -------
    ndarray, shape (..., 3)
        Platform acceleration p̈ (m/s²).
    """
    params = Params() if params is None else params
    p = np.asarray(p, dtype=float)
    v = np.broadcast_to(np.asarray(v, dtype=float), p.shape)
    torque = np.broadcast_to(np.asarray(motor_torque, dtype=float), p.shape)
    probes = np.concatenate([np.zeros((1, 3)), np.eye(3)])  # p̈ = 0, e_x, e_y, e_z
    shape = (*p.shape[:-1], 4, 3)
    oracle = lagrangian(
        np.broadcast_to(p[..., None, :], shape),
        np.broadcast_to(v[..., None, :], shape),
        np.broadcast_to(probes, shape),
        params,
    )
    motor = params.motor
    total = oracle.torque + motor.jm * oracle.theta_ddot + motor.bm * oracle.theta_dot
    bias = total[..., 0, :]
    # Row j of `gain` is the torque's response to a unit acceleration along axis j.
    gain = total[..., 1:, :] - bias[..., None, :]
    return np.linalg.solve(np.swapaxes(gain, -1, -2), (torque - bias)[..., None])[..., 0]


def closure_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> NDArray[np.float64]:
    """Jacobian (3·neq, nv) of the connect constraints' residual site1 − site2 at data.qpos.

    Requires `mj_kinematics` and `mj_comPos` (or `mj_forward`) to have run.
    """
    rows = []
    jac1 = np.zeros((3, model.nv))
    jac2 = np.zeros((3, model.nv))
    for k in range(model.neq):
        if (
            model.eq_type[k] != mujoco.mjtEq.mjEQ_CONNECT
            or model.eq_objtype[k] != mujoco.mjtObj.mjOBJ_SITE
        ):
            raise ValueError(f"equality {k} is not a site connect constraint")
        mujoco.mj_jacSite(model, data, jac1, None, int(model.eq_obj1id[k]))
        mujoco.mj_jacSite(model, data, jac2, None, int(model.eq_obj2id[k]))
        rows.append(jac1 - jac2)
    return np.vstack(rows)


def mujoco_inverse_dynamics(
    model: mujoco.MjModel,
    p: ArrayLike,
    v: ArrayLike,
    a: ArrayLike,
    *,
    include_motor: bool = False,
) -> NDArray[np.float64]:
    """The input torques that MuJoCo's own dynamics needs for the motion (p, ṗ, p̈).

    For each sample: a consistent (qpos, qvel, qacc) from `state_from_platform`;
    `mj_inverse` with constraints disabled gives the tree's generalised force
    f = M q̈ + c − passive; the actuated torques τ solve Nᵀ S τ = Nᵀ f, with N a
    basis of the null space of the loop-closure Jacobian (the constraint forces Jᵀλ
    drop out).

    Parameters
    ----------
    model : mujoco.MjModel
        A model from `load_model`.
    p, v, a : array_like, shape (..., 3)
        Platform position (m), velocity (m/s), acceleration (m/s²).
    include_motor : bool
        Keep the rotor's Jm θ̈ + Bm θ̇ (armature and damping). False leaves the load
        torque, comparable with `inverse_dynamics`.

    Returns
    -------
    ndarray, shape (..., 3)
        τ_i (N·m), limbs 1, 2, 3.

    Raises
    ------
    RuntimeError
        The closure Jacobian does not leave exactly 3 degrees of freedom.
    """
    params = model_params(model)
    p = np.asarray(p, dtype=float)
    shape = p.shape
    p = p.reshape(-1, 3)
    v = np.broadcast_to(np.asarray(v, dtype=float), shape).reshape(-1, 3)
    a = np.broadcast_to(np.asarray(a, dtype=float), shape).reshape(-1, 3)
    layout = joint_layout(model)
    data = mujoco.MjData(model)
    saved = model.opt.disableflags
    out = np.empty((p.shape[0], 3))
    select = np.zeros((model.nv, 3))
    select[layout.input_dof, np.arange(3)] = 1.0
    try:
        model.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        for n in range(p.shape[0]):
            qpos, qvel, qacc = state_from_platform(model, p[n], v[n], a[n])
            data.qpos[:], data.qvel[:], data.qacc[:] = qpos, qvel, qacc
            mujoco.mj_inverse(model, data)
            null = scipy.linalg.null_space(closure_jacobian(model, data), rcond=_NULL_RCOND)
            if null.shape[1] != 3:
                raise RuntimeError(f"closure Jacobian has a {null.shape[1]}-dim null space, not 3")
            tau = np.linalg.solve(null.T @ select, null.T @ data.qfrc_inverse)
            if not include_motor:
                tau -= (
                    params.motor.jm * qacc[layout.input_dof]
                    + params.motor.bm * qvel[layout.input_dof]
                )
            out[n] = tau
    finally:
        model.opt.disableflags = saved
    return out.reshape(shape)


def joint_space_model(
    theta: ArrayLike, theta_dot: ArrayLike, params: Params | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The oracle in joint space: T = M θ̈ + h at the motor shafts, for input angles.

    The platform position is forward kinematics of θ, its velocity solves J ṗ = θ̇; the
    load torque τ(p, ṗ, p̈) and the input accelerations θ̈(p, ṗ, p̈) are both affine in
    p̈, so `lagrangian` at p̈ = 0 and at the three unit accelerations gives them as
    τ₀ + A p̈ and θ̈₀ + G p̈: the load's joint-space inertia is A G⁻¹, its bias (gravity,
    velocity terms) τ₀ − A G⁻¹ θ̈₀. The rotor adds Jm θ̈ + Bm θ̇.

    Parameters
    ----------
    theta, theta_dot : array_like, shape (3,)
        Input angles (rad) and rates (rad/s), limbs 1, 2, 3.
    params : Params, optional
        Geometry, masses and rotor (default: `Params()`).

    Returns
    -------
    inertia : ndarray, shape (3, 3)
        M (kg·m²): the torque per unit input acceleration, rotor included.
    bias : ndarray, shape (3,)
        h (N·m): the torque at θ̈ = 0, the rotor's damping Bm θ̇ included.

    Raises
    ------
    ValueError
        Angles that admit no platform position.
    """
    from .kinematics import forward, jacobian

    params = Params() if params is None else params
    theta_dot = np.asarray(theta_dot, dtype=float)
    p = forward(np.asarray(theta, dtype=float), params)
    v = np.linalg.solve(jacobian(p, params), theta_dot)
    probes = np.concatenate([np.zeros((1, 3)), np.eye(3)])  # p̈ = 0, e_x, e_y, e_z
    oracle = lagrangian(np.broadcast_to(p, (4, 3)), np.broadcast_to(v, (4, 3)), probes, params)
    # Row j: the response to a unit platform acceleration along axis j.
    accel_gain = oracle.theta_ddot[1:] - oracle.theta_ddot[0]
    torque_gain = oracle.torque[1:] - oracle.torque[0]
    load_inertia = np.linalg.solve(accel_gain, torque_gain).T  # A G⁻¹
    motor = params.motor
    inertia = load_inertia + motor.jm * np.eye(3)
    bias = oracle.torque[0] - load_inertia @ oracle.theta_ddot[0] + motor.bm * theta_dot
    return inertia, bias


def joint_space_torque(
    theta: ArrayLike,
    theta_dot: ArrayLike,
    theta_ddot: ArrayLike,
    params: Params | None = None,
) -> NDArray[np.float64]:
    """Motor-shaft torques (N·m), shape (3,), for a motion of the input angles (rad,
    rad/s, rad/s²): M θ̈ + h of `joint_space_model`, the rotor included."""
    inertia, bias = joint_space_model(theta, theta_dot, params)
    return inertia @ np.asarray(theta_ddot, dtype=float) + bias


def joint_space_voltage(params: Params | None = None):
    """A `maryland_mj.controllers.ctc.JointModel` of the oracle, in volts (steady electrics).

    With V = Ra/Kt · T + Kv θ̇ (as the runner makes `Observation.voltage_ff` from the
    desired torque) and T = M θ̈ + h (`joint_space_model`): V = (Ra/Kt) M θ̈ + (Ra/Kt) h
    + Kv θ̇. Angles that admit no platform position raise ValueError (the run fails,
    named).

    Parameters
    ----------
    params : Params, optional
        The model the controller believes (default: the nominal `Params()`).

    Returns
    -------
    callable
        (θ, θ̇) → (inertia (3, 3) in V·s²/rad, bias (3,) in V), pure NumPy.
    """
    params = Params() if params is None else params
    motor = params.motor
    scale = motor.ra / motor.kt

    def model(theta, theta_dot):
        inertia, bias = joint_space_model(theta, theta_dot, params)
        return scale * inertia, scale * bias + motor.kv * np.asarray(theta_dot, dtype=float)

    return model
