"""Load the MJCF model of the manipulator with every number taken from `Params`.

`maryland_mj/models/maryland.xml` is written at the default parameters for readability;
`load_model` rewrites lengths, masses, inertias, joint references, the `home` key and
the motor constants from `Params` through `mujoco.MjSpec`, and stores the parameters
in the model (a custom text element) so that `model_params(model)` gives back exactly
the numbers it was built from.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from ..documents import shipped_file
from .actuator import ACTUATORS, add_motors, holding_controls
from .dynamics import inverse_dynamics
from .kinematics import LIMB_ANGLES, LimbState, limb_state
from .layout import LIMBS, PARAMS_TEXT, PLATFORM_BODY, body_name, joint_name
from .params import Params

__all__ = [
    "DEFAULT_INTEGRATOR",
    "DEFAULT_TIMESTEP",
    "INTEGRATORS",
    "NATIVE_MOTOR_PHYSICS",
    "SOLVERS",
    "VARIANTS",
    "default_physics",
    "integrator_option",
    "load_mjspec",
    "load_model",
    "model_file",
    "solver_option",
]

VARIANTS = {
    "lumped": "rod mass split to the ends, massless bars: the oracle's model (docs/model.md §4)",
    "uniform": "rods as uniform bars (inertia m_b b²/12 about their middle), massless bars",
    "massive_bars": "uniform rods and parallelogram bars of mass Params.bar_mass each",
}
"""Mass distributions offered by `load_model(variant=...)`."""

INTEGRATORS = {
    "implicitfast": "semi-implicit Euler, damping and actuator derivatives implicit",
    "Euler": "semi-implicit Euler, joint damping implicit",
    "implicit": "implicitfast plus the Coriolis derivatives (dense, asymmetric)",
    "RK4": "explicit 4th-order Runge-Kutta of positions, velocities and motor currents (default)",
}
"""MuJoCo's integrators, by their MJCF names, offered by `load_model(integrator=...)`."""

SOLVERS = {
    "Newton": "exact Newton on the constraint problem (MuJoCo's default)",
    "CG": "nonlinear conjugate gradient on the same problem",
    "PGS": "projected Gauss-Seidel on the dual problem",
}
"""MuJoCo's constraint solvers (the loop closures), by their MJCF names (`load_model`)."""

DEFAULT_INTEGRATOR = "RK4"
"""The integrator of every run with the python motor unless told (`default_physics`)."""

DEFAULT_TIMESTEP = 0.001
"""The physics step of every run with the python motor unless told (s): one RK4 step per
1 ms control period, the cheapest setting that meets the accuracy criterion of
docs/accuracy.md on every built-in controller and trajectory (`study convergence`)."""

NATIVE_MOTOR_PHYSICS = ("implicitfast", 0.0005)
"""(integrator, step in s) of a run with MuJoCo's native ``<dcmotor>``, which refuses RK4:
first order in the step, its own documented setting (docs/accuracy.md)."""


def default_physics(motor: str) -> tuple[str, float]:
    """(integrator, physics step in s) a run with this motor gets unless told.

    Parameters
    ----------
    motor : str
        One of `actuator.ACTUATORS`.

    Returns
    -------
    tuple of (str, float)
        `NATIVE_MOTOR_PHYSICS` for "native", else (`DEFAULT_INTEGRATOR`, `DEFAULT_TIMESTEP`).
    """
    return NATIVE_MOTOR_PHYSICS if motor == "native" else (DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP)


# Axial inertia of slender parts and the near-zero mass of the bars: MuJoCo needs
# positive values; these are 1e-5..1e-9 of the real inertias, far below test tolerances.
_AXIAL_INERTIA = 1e-8
_GHOST_MASS = 1e-9
_GHOST_INERTIA = 1e-12
# Visual sizes that follow the geometry: the base plate reaches 4 cm beyond the hinges.
_BASE_MARGIN = 0.04
_PLATE_HALF_THICKNESS = 0.005
# Coulomb friction (frictionloss) is a soft constraint in MuJoCo: under a steady torque
# below breakaway the joint creeps at v ≈ τ·R/b. The default softness (time constant
# 20 ms, impedance 0.9) creeps ~4 mrad/s at 0.05 N·m here; 2 ms (≥ 2 steps of the
# default 0.5 ms) and impedance 0.9999 bring that under 1 µrad/s, so a stuck shaft stays
# stuck as real dry friction holds it. Only used where the friction is > 0.
_FRICTION_SOLREF = [0.002, 1.0]
_FRICTION_SOLIMP = [0.9999, 0.9999, 0.001, 0.5, 2.0]


def _set_friction(joint: mujoco.MjsJoint, torque: float) -> None:
    """Coulomb friction `torque` (N·m) on a hinge, with the stiff softness above."""
    joint.frictionloss = torque
    if torque > 0:
        joint.solref_friction = _FRICTION_SOLREF
        joint.solimp_friction = _FRICTION_SOLIMP


def _enum_option(what: str, name: str, names: dict, enum: type, prefix: str):
    """MuJoCo's enum member `prefix` + NAME of a name in the registry `names`."""
    if not isinstance(name, str) or name not in names:
        raise ValueError(f"unknown {what} {name!r}; choose one of {list(names)}")
    return getattr(enum, f"{prefix}{name.upper()}")


def solver_option(name: str) -> mujoco.mjtSolver:
    """MuJoCo's enum of a constraint solver named as in `SOLVERS` (MJCF spelling).

    Raises
    ------
    ValueError
        Not one of `SOLVERS` (named, with the choices).
    """
    return _enum_option("solver", name, SOLVERS, mujoco.mjtSolver, "mjSOL_")


def integrator_option(name: str) -> mujoco.mjtIntegrator:
    """MuJoCo's enum of an integrator named as in `INTEGRATORS` (MJCF spelling).

    Raises
    ------
    ValueError
        Not one of `INTEGRATORS` (named, with the choices).
    """
    return _enum_option("integrator", name, INTEGRATORS, mujoco.mjtIntegrator, "mjINT_")


def model_file(name: str = "maryland.xml") -> Path:
    """Path of an MJCF file shipped in `maryland_mj/models/` (works from a wheel or a checkout).

    Raises
    ------
    FileNotFoundError
        No such file in any of the places searched.
    """
    return shipped_file("models", name)


def _axisangle(axis: tuple[float, float, float], angle: float) -> list[float]:
    return [*axis, float(angle)]


def _write_limb(
    mjspec: mujoco.MjSpec, i: int, limb: int, params: Params, home: LimbState, variant: str
):
    """Frames, bodies, hinges, inertias, geoms and sites of limb `limb` (index i)."""
    phi = float(LIMB_ANGLES[i])
    a, b, w = params.a, params.b, params.w
    for frame in (f"limb{limb}_frame", f"limb{limb}_base_frame", f"limb{limb}_platform_frame"):
        mjspec.frame(frame).alt.euler = [0.0, 0.0, phi]
    mjspec.geom(f"limb{limb}_motor_visual").pos = [params.h, 0.0, 0.0]

    link = mjspec.body(body_name(limb, "input"))
    link.pos = [params.h, 0.0, 0.0]
    link.alt.axisangle = _axisangle((0, -1, 0), home.theta[i])
    link.mass, link.ipos = params.m_a, [a / 2.0, 0.0, 0.0]
    link.inertia = [_AXIAL_INERTIA, params.m_a * a**2 / 12.0, params.m_a * a**2 / 12.0]
    joint = mjspec.joint(joint_name(limb, "input"))
    joint.ref = float(home.theta[i])
    # Rotor inertia Jm (plus any extra I_m) and motor damping Bm on the input axis.
    joint.armature = params.motor.jm + params.i_m
    joint.damping = [params.motor.bm, 0.0, 0.0]
    # Coulomb friction at the shaft; MuJoCo adds a friction-loss constraint only when > 0.
    _set_friction(joint, params.motor.friction)
    mjspec.geom(f"limb{limb}_input_visual").fromto = [0, 0, 0, a, 0, 0]
    mjspec.site(f"limb{limb}_knee_site").pos = [a, 0.0, 0.0]

    bar = mjspec.body(body_name(limb, "bar"))
    bar.pos = [a, 0.0, 0.0]
    bar.alt.axisangle = _axisangle((0, -1, 0), home.bar[i])
    mjspec.joint(joint_name(limb, "bar")).ref = float(home.bar[i])
    _set_friction(mjspec.joint(joint_name(limb, "bar")), params.passive_friction)
    mjspec.geom(f"limb{limb}_bar_visual").fromto = [0, -w, 0, 0, w, 0]
    if variant == "massive_bars":
        bar.mass = params.bar_mass
        across = params.bar_mass * (2 * w) ** 2 / 12.0
        bar.inertia = [across, _AXIAL_INERTIA, across]
    else:
        bar.mass, bar.inertia = _GHOST_MASS, [_GHOST_INERTIA] * 3

    rod_transverse = params.m_b * b**2 / (4.0 if variant == "lumped" else 12.0)
    for side, sign in (("a", 1.0), ("b", -1.0)):
        rod = mjspec.body(body_name(limb, f"rod_{side}"))
        rod.pos = [0.0, sign * w, 0.0]
        rod.alt.axisangle = _axisangle((0, 0, 1), home.rod[i])
        mjspec.joint(joint_name(limb, f"rod_{side}")).ref = float(home.rod[i])
        _set_friction(mjspec.joint(joint_name(limb, f"rod_{side}")), params.passive_friction)
        rod.mass, rod.ipos = params.m_b, [b / 2.0, 0.0, 0.0]
        rod.inertia = [_AXIAL_INERTIA, rod_transverse, rod_transverse]
        mjspec.geom(f"limb{limb}_rod_{side}_visual").fromto = [0, 0, 0, b, 0, 0]
        mjspec.site(f"limb{limb}_rod_{side}_tip_site").pos = [b, 0.0, 0.0]
        mjspec.site(f"limb{limb}_platform_{side}_site").pos = [params.r, sign * w, 0.0]


def platform_mass(params: Params, variant: str = "lumped") -> float:
    """Mass of the model's platform body (kg): m_p, plus the bars in "massive_bars".

    The platform-side bars are rigid with the platform: their mass rides on it.
    """
    return params.m_p + (3.0 * params.bar_mass if variant == "massive_bars" else 0.0)


def _write_platform(mjspec: mujoco.MjSpec, params: Params, variant: str) -> None:
    platform = mjspec.body(PLATFORM_BODY)
    platform.pos = list(params.home)
    platform.mass = platform_mass(params, variant)
    radius_sq = (params.r + params.w) ** 2  # a disk of radius r + w, reaching the rods' far ends
    platform.inertia = [platform.mass * radius_sq / 4.0] * 2 + [platform.mass * radius_sq / 2.0]
    mjspec.geom("platform_visual").size = [params.r + params.w, _PLATE_HALF_THICKNESS, 0.0]
    mjspec.geom("base_visual").size = [params.h + _BASE_MARGIN, _PLATE_HALF_THICKNESS, 0.0]


def _write_home_key(mjspec: mujoco.MjSpec, params: Params, home: LimbState, motor: str) -> None:
    """The home pose, and the controls (and motor currents) that hold it there."""
    key = mjspec.key("home")
    qpos = []
    for i in range(len(LIMBS)):
        qpos += [home.theta[i], home.bar[i], home.rod[i], home.rod[i]]
    key.qpos = [*qpos, *params.home, 1.0, 0.0, 0.0, 0.0]
    hold = inverse_dynamics(np.array(params.home), np.zeros(3), np.zeros(3), params)
    ctrl, act = holding_controls(params.motor, motor, hold)
    key.ctrl = ctrl.tolist()
    if act is not None:
        key.act = act.tolist()


def load_mjspec(
    params: Params | None = None,
    *,
    variant: str = "lumped",
    scene: bool = False,
    timestep: float | None = None,
    motor: str = "torque",
    integrator: str | None = None,
    solver: str | None = None,
) -> mujoco.MjSpec:
    """The model as an editable `mujoco.MjSpec`, with `params` written in.

    Takes the same arguments as `load_model`, which compiles it.
    """
    params = Params() if params is None else params
    if not isinstance(params, Params):
        raise TypeError(f"params must be maryland_mj.Params, got {type(params).__name__}")
    if motor not in ACTUATORS:
        raise ValueError(f"unknown motor {motor!r}; choose one of {sorted(ACTUATORS)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown model variant {variant!r}; choose one of {sorted(VARIANTS)}")
    default_integrator, default_step = default_physics(motor)
    timestep = default_step if timestep is None else timestep
    option = integrator_option(default_integrator if integrator is None else integrator)
    mjspec = mujoco.MjSpec.from_file(str(model_file("scene.xml" if scene else "maryland.xml")))
    if not timestep > 0:
        raise ValueError(f"timestep must be > 0 s, got {timestep!r}")
    mjspec.option.timestep = float(timestep)
    # Before the motors: how they integrate their current depends on it.
    mjspec.option.integrator = option
    if solver is not None:
        mjspec.option.solver = solver_option(solver)
    for closure in mjspec.equalities:  # critically damped, time constant from the params
        closure.solref = [params.closure_time_constant, 1.0]
    mjspec.option.gravity = [0.0, 0.0, -params.g]
    home = limb_state(np.array(params.home), params=params)
    for i, limb in enumerate(LIMBS):
        _write_limb(mjspec, i, limb, params, home, variant)
    _write_platform(mjspec, params, variant)
    add_motors(mjspec, params.motor, motor)
    _write_home_key(mjspec, params, home, motor)
    mjspec.add_text(
        name=PARAMS_TEXT, data=json.dumps({"params": params.to_dict(), "variant": variant})
    )
    return mjspec


def load_model(
    params: Params | None = None,
    *,
    variant: str = "lumped",
    scene: bool = False,
    timestep: float | None = None,
    motor: str = "torque",
    integrator: str | None = None,
    solver: str | None = None,
) -> mujoco.MjModel:
    """Compile the manipulator for a parameter set.

    Loop closures are equality constraints; qpos0 and the keyframe ``home`` are the
    home pose, and the key's ctrl (and act, for the DC motors) hold it there.

    Parameters
    ----------
    params : Params, optional
        Geometry, masses and motor (default: `Params()`, docs/model.md §2).
    variant : str
        Mass distribution, one of `VARIANTS`; "lumped" matches the oracle exactly.
    scene : bool
        Include floor, light and camera (`maryland_mj/models/scene.xml`).
    timestep : float, optional
        Physics step (s); default the motor's, `default_physics`.
    motor : str
        The input actuators, one of `actuator.ACTUATORS`: "torque" (ctrl in N·m, as the
        MJCF file is written), "python" (DC motor through a Python callback) or "native"
        (MuJoCo's ``<dcmotor>``). For the DC motors ctrl is the voltage (V) and the
        activation the current (A).
    integrator : str, optional
        One of `INTEGRATORS`; default the motor's, `default_physics`. "RK4" also
        integrates the python motor's current by RK4 (`actuator.add_motors`); the
        native motor refuses it.
    solver : str, optional
        MuJoCo's constraint solver, one of `SOLVERS`; default MuJoCo's (Newton).

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    TypeError
        `params` is not a `Params`.
    ValueError
        Unknown variant, motor or integrator, a non-positive timestep, or the native
        motor with RK4.
    """
    mjspec = load_mjspec(
        params,
        variant=variant,
        scene=scene,
        timestep=timestep,
        motor=motor,
        integrator=integrator,
        solver=solver,
    )
    return mjspec.compile()
