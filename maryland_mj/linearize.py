"""Linearisation of the MuJoCo plant about the home pose (for loop design checks).

`mujoco.mjd_transitionFD` differentiates one physics step — mechanism, loop closures,
gravity and the DC motors with their current — at the equilibrium where each motor
holds the oracle's static torque. The result is a discrete-time python-control
`StateSpace` from the three voltages (V) to the three input angles (rad), in limb order.
"""

from __future__ import annotations

import control
import mujoco
import numpy as np

from .actuator import python_motor_callbacks
from .dynamics import inverse_dynamics
from .kinematics import state_from_platform
from .model import joint_layout, load_model
from .params import Params

__all__ = ["linearize_home"]


def linearize_home(params: Params | None = None, *, eps: float = 1e-6) -> control.StateSpace:
    """Discrete (dt = the model's timestep) linear model V → θ about the home pose."""
    prm = Params() if params is None else params
    model = load_model(prm, motor="python")
    data = mujoco.MjData(model)
    layout = joint_layout(model)
    qpos, _, _ = state_from_platform(model, np.array(prm.home))
    data.qpos[:] = qpos
    hold = inverse_dynamics(np.array(prm.home), np.zeros(3), np.zeros(3), prm)
    data.act[:] = hold / prm.motor.kt
    data.ctrl[:] = prm.motor.ra * data.act
    nx = 2 * model.nv + model.na
    a = np.zeros((nx, nx))
    b = np.zeros((nx, model.nu))
    with python_motor_callbacks(model, data, prm.motor):
        mujoco.mj_forward(model, data)
        # The soft loop closures leave a residual acceleration of ~2e-3 (1e-7 m of sag).
        if np.abs(data.qacc).max() > 0.1:
            raise RuntimeError(
                f"home pose is not an equilibrium: |qacc| = {np.abs(data.qacc).max()}"
            )
        mujoco.mjd_transitionFD(model, data, eps, True, a, b, None, None)
    c = np.zeros((3, nx))
    c[np.arange(3), layout.input_dof] = 1.0
    return control.ss(a, b, c, np.zeros((3, model.nu)), dt=model.opt.timestep)


def closed_loop_spectral_radius(controller, params: Params | None = None) -> float:
    """Largest |eigenvalue| of the linearised closed loop: three copies of `controller`
    (a `controllers.linear.LinearController`, realised at the physics step) around the
    MuJoCo plant at home, on the controller's error signal. < 1 means locally stable.
    """
    from scipy.linalg import block_diag

    plant = linearize_home(params)
    dt = plant.dt
    a_c, b_c, c_c, d_c, _ = controller.realisation(dt)
    a_c, b_c, c_c = (
        np.atleast_2d(a_c),
        np.asarray(b_c).reshape(-1, 1),
        np.asarray(c_c).reshape(1, -1),
    )
    ac, bc = block_diag(*[a_c] * 3), block_diag(*[b_c] * 3)
    cc, dc = block_diag(*[c_c] * 3), np.eye(3) * d_c
    nv = (plant.nstates - 3) // 2
    y = plant.C.copy()  # θ rows (position error)
    if controller.error_signal == "speed":
        y = np.roll(y, nv, axis=1)  # θ̇ sits nv columns after θ in MuJoCo's state
    # e = −y (regulation about the equilibrium); u = cc z + dc e.
    top = np.hstack([plant.A - plant.B @ dc @ y, plant.B @ cc])
    bottom = np.hstack([-bc @ y, ac])
    return float(np.abs(np.linalg.eigvals(np.vstack([top, bottom]))).max())
