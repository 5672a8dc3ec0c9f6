"""Control laws for the Maryland manipulator: independent joint control (paper Fig. 4).

A controller maps an `Observation` (measured and desired joint motion) to three motor
voltages. Controllers never import MuJoCo; `maryland_mj.simulate` is where they meet
the plant. See `maryland_mj.controllers.base` for the interface and how to write your own.
"""

from . import fractional
from .base import ERROR_SIGNALS, Controller, JointController, Observation
from .fopid import FOPID
from .pid import PID
from .policy import PolicyController
from .presets import paper_fopid, paper_pid
from .residual import ResidualPolicy

__all__ = [
    "ERROR_SIGNALS",
    "FOPID",
    "PID",
    "Controller",
    "JointController",
    "Observation",
    "PolicyController",
    "ResidualPolicy",
    "fractional",
    "paper_fopid",
    "paper_pid",
]
