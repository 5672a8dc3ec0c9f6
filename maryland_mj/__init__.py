"""maryland-mj: trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.

Rebuilds Dumlu & Erenturk, IEEE Trans. Ind. Electron. 61(7), 2014: the 3-DOF
Tsai–Stamper manipulator driven by three PMDC motors under PID and PI^λD^μ control.

Names are loaded on first use, so `maryland_mj.params` (plain constants, used by
`controllers.design`) can be imported without MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "MotorParams": "params",
    "Params": "params",
    "load_model": "model",
    "model_params": "model",
    "simulate": "simulation",
    "SimulationDiverged": "simulation",
    "SimulationResult": "simulation",
}
_SUBMODULES = {"dynamics", "kinematics"}

__all__ = sorted([*_EXPORTS, *_SUBMODULES, "__version__"])


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
