"""Load the MJCF model of the manipulator with every number taken from `Params`.

`models/maryland.xml` is written at the default parameters for readability;
`load_model` rewrites lengths, masses, inertias, joint references, the keyframe and
the motor constants from `Params` through `mujoco.MjSpec`, and stores the
parameters in the model (a custom text element) so that `model_params(model)`
gives back exactly the numbers it was built from.
"""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .actuator import MOTORS, add_motors
from .kinematics import LIMB_ANGLES, limb_state
from .params import MotorParams, Params

__all__ = [
    "VARIANTS",
    "JointLayout",
    "joint_layout",
    "load_model",
    "load_spec",
    "model_file",
    "model_params",
]

VARIANTS = {
    "lumped": "rod mass split to the ends, massless bars: the oracle's model (SPEC §2), exact",
    "uniform": "rods as uniform bars (inertia m_b b²/12 about their middle), massless bars",
    "massive_bars": "uniform rods and parallelogram bars of mass Params.bar_mass each",
}
"""Mass distributions offered by `load_model(variant=...)`."""

LIMB_PARTS = ("input", "bar", "rod_a", "rod_b")
"""The hinge joints of one limb, in tree order (joint name is f'limb{i}_{part}')."""

PARAMS_TEXT = "maryland_params"

# Axial inertia of slender parts and the near-zero mass of the bars: MuJoCo needs
# positive values; these are 1e-5..1e-9 of the real inertias, far below test tolerances.
_AXIAL_INERTIA = 1e-8
_GHOST_MASS = 1e-9
_GHOST_INERTIA = 1e-12


def model_file(name: str = "maryland.xml") -> Path:
    """Path of an MJCF file shipped in `models/` (works from a wheel or a checkout).

    `models/` is installed as the data-only package `maryland_mj.models` (a namespace
    package: its search locations are real folders, in a wheel and in an editable install).
    """
    try:
        spec = importlib.util.find_spec("maryland_mj.models")
    except ModuleNotFoundError:
        spec = None
    folders = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    folders.append(Path(__file__).resolve().parents[1] / "models")  # an uninstalled checkout
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"model file {name!r} not found in {[str(f) for f in folders]}")


def _axisangle(axis: tuple[float, float, float], angle: float) -> list[float]:
    return [*axis, float(angle)]


def load_spec(
    params: Params | None = None,
    *,
    variant: str = "lumped",
    scene: bool = False,
    timestep: float | None = None,
    motor: str = "torque",
) -> mujoco.MjSpec:
    """The model as an editable `mujoco.MjSpec`, with `params` written in (see `load_model`)."""
    prm = Params() if params is None else params
    if not isinstance(prm, Params):
        raise TypeError(f"params must be maryland_mj.Params, got {type(prm).__name__}")
    if motor not in MOTORS:
        raise ValueError(f"unknown motor {motor!r}; choose one of {sorted(MOTORS)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown model variant {variant!r}; choose one of {sorted(VARIANTS)}")
    spec = mujoco.MjSpec.from_file(str(model_file("scene.xml" if scene else "maryland.xml")))
    if timestep is not None:
        if not timestep > 0:
            raise ValueError(f"timestep must be > 0 s, got {timestep!r}")
        spec.option.timestep = float(timestep)

    home = limb_state(np.array(prm.home), params=prm)
    a, b, w = prm.a, prm.b, prm.w
    rod_transverse = prm.m_b * b**2 / (4.0 if variant == "lumped" else 12.0)
    for i in range(3):
        phi = float(LIMB_ANGLES[i])
        spec.frame(f"limb{i}").alt.euler = [0.0, 0.0, phi]
        spec.frame(f"limb{i}_frame").alt.euler = [0.0, 0.0, phi]
        spec.frame(f"platform_limb{i}").alt.euler = [0.0, 0.0, phi]
        spec.geom(f"limb{i}_motor").pos = [prm.h, 0.0, 0.0]

        inp = spec.body(f"limb{i}_input")
        inp.pos = [prm.h, 0.0, 0.0]
        inp.alt.axisangle = _axisangle((0, -1, 0), home.theta[i])
        inp.mass, inp.ipos = prm.m_a, [a / 2.0, 0.0, 0.0]
        inp.inertia = [_AXIAL_INERTIA, prm.m_a * a**2 / 12.0, prm.m_a * a**2 / 12.0]
        joint = spec.joint(f"limb{i}_input")
        joint.ref = float(home.theta[i])
        # Rotor inertia Jm (plus any extra I_m) and motor damping Bm on the input axis.
        joint.armature = prm.motor.jm + prm.i_m
        joint.damping = [prm.motor.bm, 0.0, 0.0]
        spec.geom(f"limb{i}_input").fromto = [0, 0, 0, a, 0, 0]
        spec.site(f"limb{i}_knee").pos = [a, 0.0, 0.0]

        bar = spec.body(f"limb{i}_bar")
        bar.pos = [a, 0.0, 0.0]
        bar.alt.axisangle = _axisangle((0, -1, 0), home.bar[i])
        spec.joint(f"limb{i}_bar").ref = float(home.bar[i])
        spec.geom(f"limb{i}_bar").fromto = [0, -w, 0, 0, w, 0]
        if variant == "massive_bars":
            bar.mass = prm.bar_mass
            bar.inertia = [
                prm.bar_mass * (2 * w) ** 2 / 12.0,
                _AXIAL_INERTIA,
                prm.bar_mass * (2 * w) ** 2 / 12.0,
            ]
        else:
            bar.mass, bar.inertia = _GHOST_MASS, [_GHOST_INERTIA] * 3

        for side, sign in (("a", 1.0), ("b", -1.0)):
            rod = spec.body(f"limb{i}_rod_{side}")
            rod.pos = [0.0, sign * w, 0.0]
            rod.alt.axisangle = _axisangle((0, 0, 1), home.rod[i])
            spec.joint(f"limb{i}_rod_{side}").ref = float(home.rod[i])
            rod.mass, rod.ipos = prm.m_b, [b / 2.0, 0.0, 0.0]
            rod.inertia = [_AXIAL_INERTIA, rod_transverse, rod_transverse]
            spec.geom(f"limb{i}_rod_{side}").fromto = [0, 0, 0, b, 0, 0]
            spec.site(f"limb{i}_rod_{side}_tip").pos = [b, 0.0, 0.0]
            spec.site(f"limb{i}_c_{side}").pos = [prm.r, sign * w, 0.0]

    platform = spec.body("platform")
    platform.pos = list(prm.home)
    # The platform-side bars are rigid with the platform: their mass rides on it.
    platform.mass = prm.m_p + (3.0 * prm.bar_mass if variant == "massive_bars" else 0.0)
    radius_sq = (prm.r + prm.w) ** 2  # a disk of radius r + w, reaching the rods' far ends
    platform.inertia = [platform.mass * radius_sq / 4.0] * 2 + [platform.mass * radius_sq / 2.0]
    spec.geom("platform").size = [prm.r + prm.w, 0.005, 0.0]
    spec.geom("base_plate").size = [prm.h + 0.04, 0.005, 0.0]

    spec.option.gravity = [0.0, 0.0, -prm.g]
    key = spec.key("home")
    qpos = []
    for i in range(3):
        qpos += [home.theta[i], home.bar[i], home.rod[i], home.rod[i]]
    key.qpos = [*qpos, *prm.home, 1.0, 0.0, 0.0, 0.0]

    add_motors(spec, prm.motor, motor)
    spec.add_text(name=PARAMS_TEXT, data=json.dumps({"params": prm.to_dict(), "variant": variant}))
    return spec


def load_model(
    params: Params | None = None,
    *,
    variant: str = "lumped",
    scene: bool = False,
    timestep: float | None = None,
    motor: str = "torque",
) -> mujoco.MjModel:
    """Compile the manipulator for `params` (defaults: SPEC §1).

    variant: mass distribution, one of `VARIANTS` ("lumped" matches the oracle
    exactly). scene: include floor, light and camera (`models/scene.xml`).
    timestep: override the 0.5 ms default (s). motor: the input actuators, one of
    `actuator.MOTORS` — "torque" (ctrl in N·m, as the MJCF file is written),
    "python" (DC motor through a Python callback) or "native" (MuJoCo's <dcmotor>);
    for the DC motors ctrl is the voltage (V) and the activation the current (A).
    Loop closures are equality constraints; qpos0 and the keyframe "home" are the
    home pose.
    """
    spec = load_spec(params, variant=variant, scene=scene, timestep=timestep, motor=motor)
    return spec.compile()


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
    """The `Params` a model was built from."""
    data = _stored(model)["params"]
    motor = MotorParams(**data.pop("motor"))
    return Params(**data, motor=motor)


def model_variant(model: mujoco.MjModel) -> str:
    """The mass-distribution variant a model was built with."""
    return _stored(model)["variant"]


@dataclass(frozen=True)
class JointLayout:
    """Addresses in qpos/qvel of the model's joints.

    joints[i][part] = (qpos address, dof address) for part in LIMB_PARTS.
    """

    joints: tuple[dict[str, tuple[int, int]], ...]
    platform_qpos: int
    platform_dof: int
    input_qpos: np.ndarray
    input_dof: np.ndarray
    platform_body: int


def joint_layout(model: mujoco.MjModel) -> JointLayout:
    """Where each limb joint and the platform's free joint sit in qpos and qvel."""
    joints = []
    for i in range(3):
        entry = {}
        for part in LIMB_PARTS:
            jid = model.joint(f"limb{i}_{part}").id
            entry[part] = (int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid]))
        joints.append(entry)
    free = model.joint("platform").id
    return JointLayout(
        joints=tuple(joints),
        platform_qpos=int(model.jnt_qposadr[free]),
        platform_dof=int(model.jnt_dofadr[free]),
        input_qpos=np.array([j["input"][0] for j in joints]),
        input_dof=np.array([j["input"][1] for j in joints]),
        platform_body=int(model.body("platform").id),
    )
