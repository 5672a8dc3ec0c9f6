"""`maryland-bench`: the project's command line (also `python -m maryland_mj`)."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

from . import __version__


def _cmd_model(args: argparse.Namespace) -> int:
    """Check the MuJoCo model against the Lagrangian oracle and time raw stepping."""
    import mujoco

    from .dynamics import inverse_dynamics, mujoco_inverse_dynamics
    from .model import VARIANTS, load_model, model_params
    from .params import Params

    params = Params.from_file(args.params) if args.params else Params()
    model = load_model(params, variant=args.variant)
    prm = model_params(model)
    t = np.linspace(0.0, 15.0, 61)
    # The paper's trajectory (SPEC §5), evaluated segment by segment.
    first, second = t <= 5, (t > 5) & (t <= 10)
    third = ~(first | second)
    p, v, a = np.zeros((3, t.size, 3))
    p[first, 2], v[first, 2], a[first, 2] = 0.35 + t[first] ** 2 / 1000, t[first] / 500, 1 / 500
    ts = t[second]
    p[second] = np.stack([0.06 * np.cos(ts), 0.06 * np.sin(ts), np.full_like(ts, 0.35)], -1)
    v[second] = np.stack([-0.06 * np.sin(ts), 0.06 * np.cos(ts), 0 * ts], -1)
    a[second] = np.stack([-0.06 * np.cos(ts), -0.06 * np.sin(ts), 0 * ts], -1)
    p[third, 2], v[third, 2], a[third, 2] = 0.35 - t[third] ** 2 / 1000, -t[third] / 500, -1 / 500
    oracle = inverse_dynamics(p, v, a, prm)
    mj = mujoco_inverse_dynamics(model, p, v, a)
    rel = np.abs(mj - oracle).max() / np.abs(oracle).max()
    print(f"maryland-mj {__version__}, mujoco {mujoco.__version__}")
    print(f"model variant: {args.variant} ({VARIANTS[args.variant]})")
    print(
        f"oracle load torque on the paper trajectory: {oracle.min():.4f} .. {oracle.max():.4f} N·m"
    )
    print(f"MuJoCo inverse dynamics vs oracle: max relative difference {rel:.2e}")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[:] = inverse_dynamics(np.array(prm.home), np.zeros(3), np.zeros(3), prm)
    steps = int(2.0 / model.opt.timestep)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    elapsed = time.perf_counter() - start
    closure = np.abs(data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]).max()
    print(
        f"held at home for 2 s: closure violation {closure:.2e} m; {steps / elapsed:,.0f} steps/s"
    )
    ok = rel < 1e-5 if args.variant == "lumped" else True
    return 0 if ok else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="maryland-bench",
        description="Trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "model",
        help="check the MuJoCo model against the Lagrangian oracle",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--variant", default="lumped", choices=["lumped", "uniform", "massive_bars"])
    p.add_argument("--params", default=None, help="TOML/JSON parameter file (default: SPEC values)")
    p.set_defaults(func=_cmd_model)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as exc:
        print(f"maryland-bench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
