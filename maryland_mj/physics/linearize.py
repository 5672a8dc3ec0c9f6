"""Linearisations about the home pose: of the MuJoCo plant, and of the joint-space oracle.

`linearize_home`: `mujoco.mjd_transitionFD` differentiates one physics step — mechanism,
loop closures, gravity and the DC motors with their current — at the equilibrium where
each motor holds the oracle's static torque. The result is a discrete-time python-control
`StateSpace` from the three voltages (V) to the three input angles (rad) and speeds
(rad/s), limbs 1, 2, 3; python-control closes the loop around it (for loop design checks).

`linearize_joint_space`: the joint-space oracle in volts (`dynamics.joint_space_voltage`,
steady electrics) differentiated at home: a continuous model on the state (θ, θ̇) alone,
what a controller measures. Its six poles are the slow (mechanical) poles of
`linearize_home`'s; the fast ones it leaves out are the motors' electrical poles
(−Ra/La) and the soft loop closures'.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import mujoco
import numpy as np

from .dynamics import joint_space_voltage
from .kinematics import inverse
from .layout import joint_layout
from .model import load_model
from .motor_callbacks import python_motor_callbacks
from .params import Params

__all__ = [
    "LINEARIZATION",
    "DesignModel",
    "closed_loop_spectral_radius",
    "design_model",
    "linearize_home",
    "linearize_joint_space",
]

# The soft loop closures leave a residual acceleration of ~2e-3 (1e-7 m of sag) at home.
_EQUILIBRIUM_QACC = 0.1


LINEARIZATION = ("implicitfast", 0.0005)
"""(integrator, step in s) of `linearize_home`: mjd_transitionFD does not take RK4."""


def linearize_home(params: Params | None = None, *, eps: float = 1e-6) -> control.StateSpace:
    """The discrete linear model V → (θ, θ̇) about the home pose.

    Parameters
    ----------
    params : Params, optional
        The plant (default: `Params()`).
    eps : float
        Finite-difference step of `mjd_transitionFD`.

    Returns
    -------
    control.StateSpace
        Sampled at `LINEARIZATION`'s step (s); inputs: the three voltages (V); outputs
        0–2: θ (rad), outputs 3–5: θ̇ (rad/s), limbs 1, 2, 3.

    Raises
    ------
    RuntimeError
        The home pose held by the oracle's torques is not an equilibrium.
    """
    params = Params() if params is None else params
    # mjd_transitionFD differentiates one mj_step and refuses RK4: the linear model is
    # implicitfast's at 0.5 ms (the dynamics it samples are the same; the step is short
    # against every time constant of the plant).
    integrator, timestep = LINEARIZATION
    model = load_model(params, motor="python", integrator=integrator, timestep=timestep)
    data = mujoco.MjData(model)
    layout = joint_layout(model)
    # The home key holds the pose: ctrl = holding voltage, act = holding current.
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    nx = 2 * model.nv + model.na
    a = np.zeros((nx, nx))
    b = np.zeros((nx, model.nu))
    with python_motor_callbacks(model, data, params.motor):
        mujoco.mj_forward(model, data)
        if np.abs(data.qacc).max() > _EQUILIBRIUM_QACC:
            raise RuntimeError(
                f"home pose is not an equilibrium: |qacc| = {np.abs(data.qacc).max()}"
            )
        mujoco.mjd_transitionFD(model, data, eps, True, a, b, None, None)
    # MuJoCo's state is (qpos tangent, qvel, act): θ̇ sits nv columns after θ.
    c = np.zeros((6, nx))
    c[np.arange(3), layout.input_dof] = 1.0
    c[np.arange(3, 6), model.nv + layout.input_dof] = 1.0
    return control.ss(a, b, c, np.zeros((6, model.nu)), dt=model.opt.timestep)


def linearize_joint_space(
    params: Params | None = None, *, eps: float = 1e-6, pose: np.ndarray | None = None
) -> control.StateSpace:
    """The oracle's continuous linear model V → (θ, θ̇) about the home pose (or `pose`).

    The oracle gives V = M_V(θ) θ̈ + h_V(θ, θ̇) (`dynamics.joint_space_voltage`: the load
    and the rotor, back EMF, steady electrics). About home, at rest and with the holding
    voltage, δV = M_V δθ̈ + (∂h_V/∂θ) δθ + (∂h_V/∂θ̇) δθ̇, so
    ẋ = [[0, I], [−M_V⁻¹ ∂h_V/∂θ, −M_V⁻¹ ∂h_V/∂θ̇]] x + [[0], [M_V⁻¹]] δV on x = (δθ, δθ̇);
    the derivatives are central differences (the velocity terms, quadratic in θ̇, cancel
    in them exactly). Gravity makes home unstable at a held voltage: A has poles in the
    right half plane.

    Parameters
    ----------
    params : Params, optional
        The plant (default: `Params()`).
    eps : float
        Finite-difference step (rad, rad/s).
    pose : array_like, shape (3,), optional
        The platform position (m) to linearise about, at rest with its holding voltage
        (default: home).

    Returns
    -------
    control.StateSpace
        Continuous time; states and outputs 0–2: θ (rad), 3–5: θ̇ (rad/s); inputs: the
        three voltages (V), limbs 1, 2, 3.
    """
    params = Params() if params is None else params
    model = joint_space_voltage(params)
    where = np.array([0.0, 0.0, params.home_height]) if pose is None else np.asarray(pose, float)
    home = inverse(where, params)
    rest = np.zeros(3)
    inertia, _ = model(home, rest)
    steps = eps * np.eye(3)
    stiffness = np.column_stack(
        [(model(home + d, rest)[1] - model(home - d, rest)[1]) / (2 * eps) for d in steps]
    )
    damping = np.column_stack([(model(home, d)[1] - model(home, -d)[1]) / (2 * eps) for d in steps])
    inverse_inertia = np.linalg.inv(inertia)
    a = np.block(
        [
            [np.zeros((3, 3)), np.eye(3)],
            [-inverse_inertia @ stiffness, -inverse_inertia @ damping],
        ]
    )
    b = np.vstack([np.zeros((3, 3)), inverse_inertia])
    return control.ss(a, b, np.eye(6), np.zeros((6, 3)))


def closed_loop_spectral_radius(controller, params: Params | None = None) -> float:
    """Largest |pole| of the linearised closed loop with one controller copy per joint.

    Parameters
    ----------
    controller : controllers.linear.LinearController
        Realised at the physics step; it sees the regulation error e = −θ (position) or
        −θ̇ (speed) about the equilibrium.
    params : Params, optional
        The plant (default: `Params()`).

    Returns
    -------
    float
        Spectral radius of the closed loop's state matrix; < 1 means locally stable.
    """
    plant = linearize_home(params)
    a_c, b_c, c_c, d_c, _ = controller.realisation(plant.dt)
    joint = control.ss(
        np.atleast_2d(a_c),
        np.asarray(b_c).reshape(-1, 1),
        np.asarray(c_c).reshape(1, -1),
        d_c,
        dt=plant.dt,
    )
    seen = slice(3, 6) if controller.error_signal == "speed" else slice(0, 3)
    loop = control.series(control.append(joint, joint, joint), plant[seen, :])
    closed = control.feedback(loop, np.eye(3))
    return float(np.abs(closed.poles()).max())


@dataclass(frozen=True)
class DesignModel:
    """What a model-based controller is designed from, at one pose (`design_model`)."""

    pose: np.ndarray
    """Platform position (m)."""
    theta: np.ndarray
    """Input angles there (rad), limbs 1, 2, 3."""
    inertia: np.ndarray
    """M(θ) (kg·m²), 3 × 3: the motor-shaft torque per unit input acceleration, rotors in."""
    gravity: np.ndarray
    """Gravity's torque at the motor shafts at rest (N·m), what holding the pose takes."""
    holding_voltage: np.ndarray
    """Ra/Kt · gravity (V): the voltage that holds the pose (steady electrics)."""
    b0: np.ndarray
    """Per joint, Kt / (Ra M_ii) (rad/s² per V): the input gain an ADRC or a per-joint
    design assumes (the joint's own inertia, the coupling left out)."""
    linear: control.StateSpace
    """`linearize_joint_space` at the pose: continuous, V → (θ, θ̇)."""
    motor: dict
    """The motor constants (`MotorParams`: ra Ω, la H, kt N·m/A, kv V·s/rad, jm kg·m²,
    bm N·m·s/rad, v_max V, friction N·m)."""

    def to_dict(self) -> dict:
        """Plain JSON-ready values (the linear model as its A, B, C, D)."""
        ss = self.linear
        return {
            "pose_m": self.pose.tolist(),
            "theta_rad": self.theta.tolist(),
            "inertia_kg_m2": self.inertia.tolist(),
            "gravity_torque_nm": self.gravity.tolist(),
            "holding_voltage_v": self.holding_voltage.tolist(),
            "b0_rad_s2_per_v": self.b0.tolist(),
            "linear": {
                "A": np.asarray(ss.A).tolist(),
                "B": np.asarray(ss.B).tolist(),
                "C": np.asarray(ss.C).tolist(),
                "D": np.asarray(ss.D).tolist(),
                "states": ["theta1", "theta2", "theta3", "omega1", "omega2", "omega3"],
                "inputs": ["V1", "V2", "V3"],
                "poles": [[float(z.real), float(z.imag)] for z in ss.poles()],
            },
            "motor": self.motor,
        }


def design_model(pose: np.ndarray | None = None, params: Params | None = None) -> DesignModel:
    """The plant as a model-based design needs it, at a pose (default: home).

    From the Lagrangian oracle (`dynamics.joint_space_model`): M(θ) and the gravity torque
    at rest, the holding voltage, the per-joint input gain b0 = Kt/(Ra M_ii) and the
    linear model about the pose (`linearize_joint_space`, a python-control `StateSpace`),
    with the motor constants. ``maryland-bench plant`` prints it.

    Parameters
    ----------
    pose : array_like, shape (3,), optional
        Platform position (m); default: home.
    params : Params, optional
        The plant (default: `Params()`).

    Raises
    ------
    ValueError
        A pose outside the workspace.
    """
    from .dynamics import joint_space_model

    params = Params() if params is None else params
    where = np.array([0.0, 0.0, params.home_height]) if pose is None else np.asarray(pose, float)
    theta = inverse(where, params)
    inertia, gravity = joint_space_model(theta, np.zeros(3), params)
    motor = params.motor
    return DesignModel(
        pose=where,
        theta=np.asarray(theta, float),
        inertia=inertia,
        gravity=gravity,
        holding_voltage=motor.ra / motor.kt * gravity,
        b0=motor.kt / (motor.ra * np.diag(inertia)),
        linear=linearize_joint_space(params, pose=where),
        motor={k: getattr(motor, k) for k in motor.__dataclass_fields__},
    )
