"""maryland-mj: trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.

Rebuilds Dumlu & Erenturk, IEEE Trans. Ind. Electron. 61(7), 2014: the 3-DOF
Tsai–Stamper manipulator driven by three PMDC motors under PID and PI^λD^μ control.
"""

from . import dynamics, kinematics
from .model import load_model, model_params
from .params import MotorParams, Params
from .simulation import SimulationDiverged, SimulationResult, simulate

__version__ = "0.1.0"

__all__ = [
    "MotorParams",
    "Params",
    "SimulationDiverged",
    "SimulationResult",
    "__version__",
    "dynamics",
    "kinematics",
    "load_model",
    "model_params",
    "simulate",
]
