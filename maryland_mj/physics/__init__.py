"""The physics layer: parameters, the MuJoCo model, kinematics, dynamics, motors, trajectories.

Data flows one way through the package: `params` → `kinematics` (pure NumPy) →
`layout` (names and addresses in a compiled model) → `dynamics` (the Lagrangian oracle
and MuJoCo's inverse dynamics) → `actuator` (the PMDC motor as a MuJoCo actuator) →
`motor_callbacks` (its current's slope run inside MuJoCo's step) → `model` (the MJCF with
`Params` written in) → `linearize`. `trajectories` give the platform motions the
benchmark tracks; `disturbances` and `sensors` describe a real rig's imperfections (pushes,
loads, payload; encoder, delay, PWM). Nothing here knows about controllers or benchmarks.
"""

from . import (
    actuator,
    disturbances,
    dynamics,
    kinematics,
    layout,
    model,
    motor_callbacks,
    params,
    sensors,
    trajectories,
)
from .layout import joint_layout, model_params, model_variant, state_from_platform
from .model import VARIANTS, load_mjspec, load_model, model_file
from .params import MotorParams, Params

__all__ = [
    "VARIANTS",
    "MotorParams",
    "Params",
    "actuator",
    "disturbances",
    "dynamics",
    "joint_layout",
    "kinematics",
    "layout",
    "linearize",
    "load_mjspec",
    "load_model",
    "model",
    "model_file",
    "model_params",
    "model_variant",
    "motor_callbacks",
    "params",
    "sensors",
    "state_from_platform",
    "trajectories",
]


def __getattr__(name: str):
    # `linearize` loads on first use: it imports python-control (and with it SciPy's
    # signal), 1.5 s that a command checking its input should not wait for.
    if name == "linearize":
        import importlib

        return importlib.import_module(".linearize", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
