"""Commands that look at the model and at recordings: model, view (native or --web)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ..physics.model import VARIANTS
from .common import serve_recording
from .options import FORMATTER, add_serve_options

ORACLE_AGREEMENT = 1e-5
"""`model` fails when MuJoCo's inverse dynamics of the lumped model is further off."""

CLOSURE_AT_HOME = 1e-6
"""`model` fails when the loop closures held at home open wider than this (m)."""


def _hold_at_home(model, seconds: float = 2.0) -> tuple[float, float, list[str]]:
    """Step the model held by its home key: largest closure violation (m), steps/s, warnings."""
    import mujoco

    from ..simulation import mujoco_messages

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    steps = int(seconds / model.opt.timestep)
    with mujoco_messages() as messages:
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        elapsed = time.perf_counter() - start
    closure = np.abs(data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]).max()
    return float(closure), steps / elapsed, list(messages)


def cmd_model(args: argparse.Namespace) -> int:
    """Check the MuJoCo model against the Lagrangian oracle and time raw stepping."""
    import mujoco

    from .. import __version__
    from ..physics.dynamics import inverse_dynamics, mujoco_inverse_dynamics
    from ..physics.layout import model_params
    from ..physics.model import load_model
    from ..physics.params import Params
    from ..physics.trajectories import PaperTrajectory

    params = Params.from_file(args.params) if args.params else Params()
    model = load_model(params, variant=args.variant)
    params = model_params(model)
    p, v, a = PaperTrajectory()(np.linspace(0.0, 15.0, 61))
    oracle = inverse_dynamics(p, v, a, params)
    mj = mujoco_inverse_dynamics(model, p, v, a)
    rel = np.abs(mj - oracle).max() / np.abs(oracle).max()
    print(f"maryland-mj {__version__}, mujoco {mujoco.__version__}")
    print(f"model variant: {args.variant} ({VARIANTS[args.variant]})")
    print(
        f"oracle load torque on the paper trajectory: {oracle.min():.4f} .. {oracle.max():.4f} N·m"
    )
    print(f"MuJoCo inverse dynamics vs oracle: max relative difference {rel:.2e}")
    closure, rate, warnings = _hold_at_home(model)
    print(f"held at home for 2 s: closure violation {closure:.2e} m; {rate:,.0f} steps/s")
    for message in warnings:
        print(f"MuJoCo warning: {message}")
    healthy = not warnings and np.isfinite(closure) and closure < CLOSURE_AT_HOME
    agrees = rel < ORACLE_AGREEMENT or args.variant != "lumped"
    if not healthy:
        print("FAILED: the model is not stable held at home")
    return 0 if (agrees and healthy) else 1


def cmd_view(args: argparse.Namespace) -> int:
    """Open a saved Rerun recording in the viewer, or serve it to a browser (--web)."""
    from ..bench.viewing import view

    if args.web:
        return serve_recording(args, args.file)
    view(args.file)
    return 0


def cmd_plant(args: argparse.Namespace) -> int:
    """Print (and write) what a model-based controller is designed from, at a pose."""
    from ..bench.outputs import write_json
    from ..physics.linearize import design_model
    from ..physics.params import Params

    params = Params.from_file(args.params) if args.params else Params()
    pose = None
    if args.pose is not None:
        try:
            pose = np.array([float(v) for v in args.pose.split(",")])
        except ValueError:
            pose = np.array([])
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"--pose must be three numbers x,y,z in m, got {args.pose!r}")
    if args.json is not None:
        from ..bench.outputs import check_output_folder

        check_output_folder(Path(args.json).parent, "--json's folder")
    model = design_model(pose, params)
    ss = model.linear
    np.set_printoptions(precision=5, suppress=False, linewidth=100)
    print(f"pose {model.pose} m; input angles {model.theta} rad")
    print(f"M(theta) (kg m^2):\n{model.inertia}")
    print(f"gravity torque at rest (N m): {model.gravity}")
    print(f"holding voltage (V): {model.holding_voltage}")
    print(f"b0 = Kt/(Ra M_ii) (rad/s^2 per V): {model.b0}")
    print(f"motor: {model.motor}")
    print("linear model V -> (theta, omega), continuous (python-control StateSpace):")
    print(f"A =\n{np.asarray(ss.A)}\nB =\n{np.asarray(ss.B)}")
    print(f"poles (1/s): {np.sort_complex(ss.poles())}")
    if args.json is not None:
        write_json(Path(args.json), model.to_dict())
        print(f"wrote {args.json}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add model, plant and view to the subcommands."""
    p = sub.add_parser(
        "model",
        help="check the MuJoCo model against the Lagrangian oracle",
        formatter_class=FORMATTER,
    )
    p.add_argument("--variant", default="lumped", choices=list(VARIANTS))
    p.add_argument("--params", default=None, help="TOML/JSON parameter file (default: Params())")
    p.set_defaults(func=cmd_model)

    p = sub.add_parser(
        "plant",
        help="the plant for model-based design at a pose: M, gravity, b0, the linear model",
        formatter_class=FORMATTER,
        description="Python: maryland_mj.physics.linearize.design_model(pose, params).",
    )
    p.add_argument("--pose", default=None, help="platform position x,y,z in m (default: home)")
    p.add_argument("--params", default=None, help="TOML/JSON parameter file (default: Params())")
    p.add_argument("--json", default=None, metavar="FILE.json", help="also write it as JSON")
    p.set_defaults(func=cmd_plant)

    p = sub.add_parser(
        "view",
        help="open a saved Rerun recording (--web: in a browser, no display needed)",
        formatter_class=FORMATTER,
    )
    p.add_argument("file", help="recording (.rrd)")
    p.add_argument(
        "--web",
        action="store_true",
        help="serve it with Rerun's web viewer until Ctrl-C instead of opening a window",
    )
    add_serve_options(p)
    p.set_defaults(func=cmd_view)
