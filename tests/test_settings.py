"""`RunSettings`: every field is accepted by every entry point and reaches the run.

In the spirit of python-control's kwargs_test: `VALUES` holds a non-default value for
every field, so a new field without an entry here fails `test_every_field_has_a_value`;
each entry point is then checked to take each field and hand it to the run it makes
(Python: `simulate`, `ClosedLoop`, `simulate_batch`, the Gymnasium environment,
`RunConfig`; files: sweep files, tuning protocols; the command line: every command
that runs simulations).
"""

import dataclasses
import json
import re

import numpy as np
import pytest

from maryland_mj import cli, simulate
from maryland_mj.bench.runs import RunConfig, execute
from maryland_mj.controllers import PID
from maryland_mj.experiments import sweep_file
from maryland_mj.experiments.tuning import Protocol
from maryland_mj.physics.params import Params
from maryland_mj.simulation import ClosedLoop, RunSettings, simulate_batch

HEAVY = Params().replace(m_p=1.25 * Params().m_p)

VALUES = {
    "plant": "decoupled",
    "motor": "native",
    "variant": "uniform",
    "duration": 0.04,
    "dt": 0.0005,
    "integrator": "implicitfast",
    "solver": "CG",
    "control_period": 0.002,
    "params": HEAVY,
    "nominal_params": HEAVY,
    "noise": {"theta": 1e-4, "omega": 0.0, "seed": 3},
    "disturbances": (
        {"kind": "motor_torque", "shape": "step", "time": 0.01, "value": [0.01, 0.0, 0.0]},
    ),
    "sensors": {"encoder_counts": 1024},
}
"""A value other than the default for every field (valid with the others at theirs)."""

FIELDS = [f.name for f in dataclasses.fields(RunSettings)]
SHORT = {"duration": 0.04}  # every run here is 40 ms at rest at home


def _short(name: str) -> dict:
    return {**SHORT, name: VALUES[name]}


def _same(settings: RunSettings, name: str) -> None:
    """`settings` carry the field as `RunSettings` itself makes it."""
    expected = RunSettings(**_short(name))
    assert getattr(settings, name) == getattr(expected, name), name
    if name != "duration":
        assert getattr(settings, name) != getattr(RunSettings(), name), f"{name} stayed default"


def pid():
    return PID(kp=300.0, ki=3000.0, kd=10.0, error="position")


def test_every_field_has_a_value():
    assert sorted(VALUES) == sorted(FIELDS)


def test_the_solver_reaches_mujoco():
    """An option is a field plus its physics: the constraint solver ends up in the model."""
    import mujoco

    loop = ClosedLoop("hold", duration=0.01, solver="PGS")
    assert loop.plant.model.opt.solver == mujoco.mjtSolver.mjSOL_PGS
    assert ClosedLoop("hold", duration=0.01).plant.model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    with pytest.raises(ValueError, match="unknown solver 'LU'"):
        RunSettings(solver="LU")
    with pytest.raises(ValueError, match="solver applies to the MuJoCo plant only"):
        RunSettings(plant="decoupled", solver="CG")


def test_defaults_and_resolution():
    s = RunSettings()
    assert (s.plant, s.motor, s.integrator, s.dt, s.control_period) == (
        "mujoco",
        "python",
        "RK4",
        0.001,
        0.001,
    )
    native = s.replace(motor="native")  # the defaulted physics follows the motor
    assert (native.integrator, native.dt) == ("implicitfast", 0.0005)
    kept = RunSettings(dt=0.00025).replace(motor="native", integrator="implicitfast")
    assert kept.dt == 0.00025  # a given step is kept
    assert RunSettings.from_dict(native.to_dict()) == native


@pytest.mark.parametrize(
    ("changes", "error", "message"),
    [
        ({"plant": "rigid"}, ValueError, "unknown plant 'rigid'"),
        ({"dt": 0.0003}, ValueError, "whole multiple of dt"),
        ({"motor": "native", "integrator": "RK4"}, ValueError, "RK4"),
        ({"noise": {"sigma": 1}}, ValueError, "unknown noise setting"),
        ({"params": [1, 2]}, TypeError, "params must be maryland_mj.Params"),
        ({"sensors": {"encoder_counts": 0}}, ValueError, "encoder_counts"),
        ({"disturbances": [{"kind": "push"}]}, ValueError, "disturbance 1: missing"),
        ({"speed": 1}, TypeError, "unknown run setting(s) ['speed']"),
    ],
)
def test_bad_settings_are_refused_on_construction(changes, error, message):
    with pytest.raises(error, match=re.escape(message)):
        RunSettings.of(**changes)


@pytest.mark.parametrize("name", FIELDS)
def test_simulate_and_closed_loop_take_every_field(name):
    result = simulate(pid(), "hold", **_short(name))
    _same(result.settings, name)
    _same(ClosedLoop("hold", RunSettings(**SHORT), **{name: VALUES[name]}).settings, name)
    assert np.isfinite(result.voltage).all()


@pytest.mark.parametrize("name", FIELDS)
def test_simulate_batch_takes_every_field(name):
    shared, own = simulate_batch([pid(), pid()], "hold", runs=[{}, {}], **_short(name))
    assert not isinstance(shared, Exception), shared
    _same(shared.settings, name)
    assert np.array_equal(shared.voltage, own.voltage)


@pytest.mark.parametrize("name", FIELDS)
def test_the_environment_takes_every_field(name):
    menv = pytest.importorskip("maryland_mj.env")
    env = menv.MarylandTrackingEnv("hold", **_short(name))
    _same(env.settings, name)
    env.reset(seed=0)
    _, _, _, _, _ = env.step(np.zeros(3))


@pytest.mark.parametrize("name", FIELDS)
def test_run_configs_keep_every_field_through_their_files(name):
    config = RunConfig.of("stiff_pid", "hold", **_short(name))
    again = RunConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
    record = execute(again)
    assert record.status == "ok", record.reason
    _same(record.result.settings, name)


def _toml(value) -> str:
    if isinstance(value, Params):
        return _toml(value.to_dict())
    if isinstance(value, dict):
        items = ", ".join(f"{k} = {_toml(v)}" for k, v in value.items() if v is not None)
        return "{" + items + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(value)


@pytest.mark.parametrize("name", FIELDS)
def test_sweep_files_take_every_field(tmp_path, name):
    lines = [
        'controllers = ["stiff_pid"]',
        'trajectory = "hold"',
        *(f"{k} = {_toml(v)}" for k, v in _short(name).items()),
    ]
    path = tmp_path / "sweep.toml"
    path.write_text("\n".join(lines) + "\n")
    (case,) = sweep_file.load_sweep_file(path).cases
    _same(case.config.settings, name)


@pytest.mark.parametrize("name", FIELDS)
def test_tuning_protocols_take_every_field(name):
    protocol = Protocol(cost="torque", trajectory="hold", settings=RunSettings(**_short(name)))
    protocol.validate()
    again = Protocol.from_dict(json.loads(json.dumps(protocol.to_dict())))
    _same(again.settings, name)


def _argv(name: str, tmp_path) -> list[str]:
    """The command-line form of VALUES[name]."""
    value = VALUES[name]
    flag = "--" + name.replace("_", "-")
    if isinstance(value, Params):
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(value.to_dict()))
        return [flag, str(path)]
    if name == "sensors":
        return ["--encoder-counts", str(value["encoder_counts"])]
    if name == "disturbances":
        return [arg for d in value for arg in ("--disturbance", json.dumps(d))]
    if isinstance(value, dict):
        return [flag, json.dumps(value)]
    return [flag, str(value)]


COMMANDS = {
    "paper": [],
    "compare": ["--controllers", "pid"],
    "tuned": [],
    "tune": [],
}
"""Every command that takes run settings, with what else it needs."""


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("name", FIELDS)
def test_every_command_offers_every_field(tmp_path, command, name):
    from maryland_mj.cli.options import run_settings

    if command == "paper" and name == "plant":
        pytest.skip("the paper's study runs both plants")
    argv = [command, *COMMANDS[command], "--duration", "0.04", *_argv(name, tmp_path)]
    args = cli.build_parser().parse_args(argv)
    if command == "compare" and name == "plant":
        assert args.plant == VALUES["plant"]  # compare's own list of plants
        return
    _same(run_settings(args), name)
