"""Where things are in a compiled model: names, qpos/qvel addresses, stored parameters.

The MJCF names every element with its limb (1, 2, 3 — the motors' numbers in every
output) and its kind, menagerie style: body ``limb1_input_link``, joint
``limb1_input_joint``, site ``limb1_knee_site``, actuator ``limb1_motor``. This module
is the one place that spells those names; `state_from_platform` turns a platform pose
into the MuJoCo state of the whole mechanism.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kinematics import limb_state
from .params import MotorParams, Params

__all__ = [
    "LIMBS",
    "LIMB_PARTS",
    "JointLayout",
    "body_name",
    "joint_layout",
    "joint_name",
    "model_params",
    "model_variant",
    "state_from_platform",
]

LIMBS = (1, 2, 3)
"""Limb numbers; limb i sits at φ_i = 0°, 120°, 240° and drives motor i."""

LIMB_PARTS = ("input", "bar", "rod_a", "rod_b")
"""The hinged parts of one limb, in tree order: input link, knee bar, the two rods."""

PLATFORM_BODY = "platform"
PLATFORM_JOINT = "platform_joint"
PARAMS_TEXT = "maryland_params"
"""Name of the custom text element holding the `Params` a model was built from."""


def body_name(limb: int, part: str) -> str:
    """Body of a limb part, e.g. ``limb1_input_link``."""
    return f"limb{limb}_{part}_link"


def joint_name(limb: int, part: str) -> str:
    """Hinge of a limb part, e.g. ``limb1_input_joint``."""
    return f"limb{limb}_{part}_joint"


def _stored(model: mujoco.MjModel) -> dict:
    tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, PARAMS_TEXT)
    if tid < 0:
        raise ValueError(
            "this MjModel was not built by maryland_mj.load_model (no stored parameters)"
        )
    start = int(model.text_adr[tid])
    raw = bytes(model.text_data[start : start + int(model.text_size[tid]) - 1])
    return json.loads(raw.decode())


def model_params(model: mujoco.MjModel) -> Params:
    """The `Params` a model was built from (stored in it by `load_model`).

    Raises
    ------
    ValueError
        The model was not built by `load_model`.
    """
    data = _stored(model)["params"]
    motor = MotorParams(**data.pop("motor"))
    return Params(**data, motor=motor)


def model_variant(model: mujoco.MjModel) -> str:
    """The mass-distribution variant a model was built with (see `model.VARIANTS`)."""
    return _stored(model)["variant"]


@dataclass(frozen=True)
class JointLayout:
    """Addresses in qpos/qvel of the model's joints.

    ``joints[i][part]`` = (qpos address, dof address) of limb i + 1's `part`, for part
    in `LIMB_PARTS`.
    """

    joints: tuple[dict[str, tuple[int, int]], ...]
    platform_qpos: int
    platform_dof: int
    input_qpos: NDArray[np.int64]
    input_dof: NDArray[np.int64]
    platform_body: int


def joint_layout(model: mujoco.MjModel) -> JointLayout:
    """Where each limb joint and the platform's free joint sit in qpos and qvel."""
    joints = []
    for limb in LIMBS:
        entry = {}
        for part in LIMB_PARTS:
            jid = model.joint(joint_name(limb, part)).id
            entry[part] = (int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid]))
        joints.append(entry)
    free = model.joint(PLATFORM_JOINT).id
    return JointLayout(
        joints=tuple(joints),
        platform_qpos=int(model.jnt_qposadr[free]),
        platform_dof=int(model.jnt_dofadr[free]),
        input_qpos=np.array([j["input"][0] for j in joints]),
        input_dof=np.array([j["input"][1] for j in joints]),
        platform_body=int(model.body(PLATFORM_BODY).id),
    )


def state_from_platform(
    model: mujoco.MjModel,
    p: ArrayLike,
    v: ArrayLike | None = None,
    a: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The MuJoCo state of the whole mechanism for a level platform moving as (p, ṗ, p̈).

    Every loop is closed: the equality constraints' residual is zero, J·qvel = 0 and
    J·qacc = −J̇·qvel.

    Parameters
    ----------
    model : mujoco.MjModel
        A model from `load_model` (its joint layout and stored `Params` are used).
    p, v, a : array_like, shape (3,)
        Platform position (m), velocity (m/s) and acceleration (m/s²); v and a default
        to zero.

    Returns
    -------
    qpos : ndarray, shape (nq,)
    qvel, qacc : ndarray, shape (nv,)

    Raises
    ------
    ValueError
        p is not one position, or is unreachable.
    """
    params = model_params(model)
    p = np.asarray(p, dtype=float)
    if p.shape != (3,):
        raise ValueError(f"state_from_platform takes one position of shape (3,), got {p.shape}")
    ls = limb_state(p, v, a, params)
    v = np.zeros(3) if v is None else np.asarray(v, dtype=float)
    a = np.zeros(3) if a is None else np.asarray(a, dtype=float)
    layout = joint_layout(model)
    qpos = np.array(model.qpos0, dtype=float)
    qvel = np.zeros(model.nv)
    qacc = np.zeros(model.nv)
    qpos[layout.platform_qpos : layout.platform_qpos + 7] = [*p, 1.0, 0.0, 0.0, 0.0]
    qvel[layout.platform_dof : layout.platform_dof + 6] = [*v, 0.0, 0.0, 0.0]
    qacc[layout.platform_dof : layout.platform_dof + 6] = [*a, 0.0, 0.0, 0.0]
    motion = {
        "input": (ls.theta, ls.theta_dot, ls.theta_ddot),
        "bar": (ls.bar, ls.bar_dot, ls.bar_ddot),
        "rod_a": (ls.rod, ls.rod_dot, ls.rod_ddot),
        "rod_b": (ls.rod, ls.rod_dot, ls.rod_ddot),
    }
    for i, joints in enumerate(layout.joints):
        for part, (angle, rate, accel) in motion.items():
            qadr, dadr = joints[part]
            qpos[qadr], qvel[dadr], qacc[dadr] = angle[i], rate[i], accel[i]
    return qpos, qvel, qacc
