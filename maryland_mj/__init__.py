"""maryland-mj: trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.

Rebuilds Dumlu & Erenturk, IEEE Trans. Ind. Electron. 61(7), 2014: the 3-DOF
Tsai–Stamper manipulator driven by three PMDC motors under PID and PI^λD^μ control.

The package is layered; data flows one way:

- `maryland_mj.physics` — parameters, the MJCF model, kinematics, dynamics (the
  Lagrangian oracle and MuJoCo's inverse dynamics), the DC motor, trajectories;
- `maryland_mj.controllers` — the control laws (they import neither MuJoCo nor the other layers);
- `maryland_mj.simulation` — the closed-loop runner, where the controllers meet the physics;
- `maryland_mj.bench` — runs by name, metrics, tables, figures, Rerun recordings, the
  regression baseline;
- `maryland_mj.experiments` — the sweep engine, robustness studies, fair tuning;
- `maryland_mj.cli` — the `maryland-bench` command.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# Without a screen, MuJoCo's renderer (the environment's rgb_array frames) cannot use its
# default GLFW context; MuJoCo reads MUJOCO_GL once, when it is first imported, so the
# choice is made here, before any layer imports it: EGL renders offscreen (Mesa's EGL
# with llvmpipe on a machine without a GPU). A user's own MUJOCO_GL is kept.
if (
    _sys.platform.startswith("linux")
    and not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY"))
    and "mujoco" not in _sys.modules
):
    _os.environ.setdefault("MUJOCO_GL", "egl")

# The names below load on first use (PEP 562), so that `import maryland_mj.controllers`
# (control laws, no MuJoCo) does not pull in the physics and MuJoCo.
_LAZY = {
    "MotorParams": "physics",
    "Params": "physics",
    "dynamics": "physics",
    "kinematics": "physics",
    "load_model": "physics",
    "model_params": "physics",
    "state_from_platform": "physics",
    "trajectories": "physics",
    "SimulationDiverged": "simulation",
    "SimulationResult": "simulation",
    "RunSettings": "simulation",
    "simulate": "simulation",
    "simulate_batch": "simulation",
    "score_controller": "bench.score",
}

__all__ = [
    "MotorParams",
    "Params",
    "RunSettings",
    "SimulationDiverged",
    "SimulationResult",
    "__version__",
    "dynamics",
    "kinematics",
    "load_model",
    "model_params",
    "score_controller",
    "simulate",
    "simulate_batch",
    "state_from_platform",
    "trajectories",
]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
