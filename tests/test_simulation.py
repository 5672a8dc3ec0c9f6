import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from maryland_mj import Params, SimulationDiverged, cli, load_model, simulate
from maryland_mj.controllers import PID, Controller, paper_fopid
from maryland_mj.physics.dynamics import inverse_dynamics
from maryland_mj.physics.trajectories import Circle


def stiff_pid():
    """A stiff position PID (V/rad, V/(rad·s), V·s/rad) that tracks the paper trajectory."""
    return PID(kp=300.0, ki=3000.0, kd=10.0, error="position")


@pytest.fixture(scope="module")
def paper_run():
    return simulate(stiff_pid(), "paper")


def test_result_shapes_and_sampling(paper_run):
    r = paper_run
    n = 15001
    assert r.t.shape == (n,) and r.t[-1] == pytest.approx(15.0)
    for name in (
        "theta",
        "theta_des",
        "omega",
        "omega_des",
        "voltage",
        "current",
        "torque",
        "torque_des",
        "platform",
        "platform_des",
    ):
        assert getattr(r, name).shape == (n, 3), name
    assert r.closure_violation.shape == r.tilt.shape == (n,)
    assert r.physics_steps == 15000  # one RK4 step of 1 ms per control period (the default)
    np.testing.assert_allclose(r.torque, Params().motor.kt * r.current)
    assert np.abs(r.voltage).max() <= 36.0


def test_stiff_position_pid_tracks_paper_trajectory(paper_run):
    r = paper_run
    t = r.t
    # After the start (currents begin at zero) and away from the two jumps of the
    # desired pose, the stiff PID holds the platform to the path.
    settled = (t > 2.0) & ~((t > 5.0) & (t < 6.0)) & ~((t > 10.0) & (t < 11.0))
    angle_error = np.abs(r.theta - r.theta_des).max(axis=1)
    assert np.rad2deg(angle_error[settled]).max() < 0.1
    cart = np.linalg.norm(r.platform - r.platform_des, axis=1)
    assert cart[settled].max() < 5e-4
    # Loop closures and platform tilt (docs/metrics.md), default physics (RK4 at 1 ms):
    # tilt below 1e-5 rad throughout (measured 3.3e-6); the closure 1.7e-8 m away from the
    # jumps of the desired pose and 1.2e-7 m in the saturated transients after them (the
    # closures' own compliance, time constant 4 ms: docs/accuracy.md).
    assert r.tilt.max() < 1e-5
    calm = ~((t > 5.0) & (t < 6.0)) & ~((t > 10.0) & (t < 11.0))
    assert r.closure_violation[calm].max() < 5e-8
    assert r.closure_violation.max() < 2e-7


def test_torque_des_is_oracle_plus_rotor(paper_run):
    r = paper_run
    params = Params()
    p, v, a = (np.array(x) for x in _paper_samples(r.t[::500]))
    tau = inverse_dynamics(p, v, a)
    from maryland_mj.physics.kinematics import limb_state

    ls = limb_state(p, v, a)
    expected = tau + params.motor.jm * ls.theta_ddot + params.motor.bm * ls.theta_dot
    np.testing.assert_allclose(r.torque_des[::500], expected, rtol=1e-12)


def _paper_samples(t):
    from maryland_mj.physics.trajectories import PaperTrajectory

    return PaperTrajectory()(t)


@pytest.mark.parametrize("plant", ["mujoco", "decoupled"])
def test_holding_current_equals_oracle_torque_over_kt(plant):
    r = simulate(stiff_pid(), "hold", duration=3.0, plant=plant)
    tau = inverse_dynamics(np.array([0, 0, 0.35]), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(r.current[-1], tau / Params().motor.kt, rtol=1e-6)
    assert np.abs(r.omega[-1]).max() < 1e-6


def test_python_and_native_motor_agree_in_closed_loop():
    # At the native motor's own setting (implicitfast, 0.5 ms: it refuses RK4).
    py = simulate(
        stiff_pid(), "helix", duration=4.0, motor="python", integrator="implicitfast", dt=0.0005
    )
    nat = simulate(stiff_pid(), "helix", duration=4.0, motor="native")
    # Measured: 2e-6 rad and 4e-4 A over the run.
    assert np.abs(py.theta - nat.theta).max() < 1e-5
    assert np.abs(py.current - nat.current).max() < 2e-3
    assert py.closure_violation.max() < 1e-6


SERIES = ("theta", "omega", "voltage", "current", "torque", "platform", "closure_violation", "tilt")


@pytest.mark.parametrize("controller", [stiff_pid, paper_fopid], ids=["stiff_pid", "fopid"])
def test_compiled_and_interpreted_motor_are_bit_identical_in_closed_loop(controller):
    # Through the jump of the desired pose at t = 5 s, where the stiff PID saturates.
    runs = [
        simulate(controller(), "paper", duration=5.5, motor=motor)
        for motor in ("python", "python_interpreted")
    ]
    assert runs[1].motor == "python_interpreted"
    if controller is stiff_pid:
        assert np.abs(runs[0].voltage).max() == Params().motor.v_max
    for name in (*SERIES, "qpos"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name), name)


class SteppingForeignData(Controller):
    """Steps a second MjData of the same kind of model once, during its tenth update."""

    name = "stepping_foreign_data"

    def __init__(self):
        self.model = load_model(motor="python")
        self.other = mujoco.MjData(self.model)
        self.updates = 0
        self.slope = None

    def update(self, obs):
        self.updates += 1
        if self.updates == 10:
            self.other.ctrl[:] = 10.0
            mujoco.mj_forward(self.model, self.other)
            self.slope = self.other.act_dot.copy()
            mujoco.mj_step(self.model, self.other)
        return np.zeros(3)


def test_runner_refuses_a_foreign_mjdata_stepped_inside_the_run():
    ctrl = SteppingForeignData()
    with pytest.raises(RuntimeError, match="different MjData"):
        simulate(ctrl, "hold", duration=0.05)
    # Its current's slope was NaN, never silently computed from the run's MjData.
    assert np.isnan(ctrl.slope).all()
    assert mujoco.get_mjcb_act_dyn() is None


def test_decoupled_plant_matches_mujoco_when_tracking_is_good():
    """With good tracking the coupled load ≈ the oracle's along the desired motion."""
    traj = Circle(radius=0.04, omega=1.0, duration=4.0)
    mj = simulate(stiff_pid(), traj, plant="mujoco")
    dec = simulate(stiff_pid(), traj, plant="decoupled")
    late = mj.t > 2.0
    scale = np.abs(mj.torque_des).max()
    assert np.abs(mj.torque - dec.torque)[late].max() < 0.05 * scale
    assert np.abs(mj.torque - mj.torque_des)[late].max() < 0.05 * scale


class Counting(Controller):
    name = "counting"

    def __init__(self):
        self.calls = []

    def update(self, obs):
        self.calls.append(obs.t)
        return np.zeros(3)


@pytest.mark.parametrize(("dt", "period"), [(0.0005, 0.001), (0.0005, 0.005), (0.001, 0.001)])
def test_controller_updates_once_per_control_period(dt, period):
    ctrl = Counting()
    r = simulate(ctrl, "hold", duration=0.2, dt=dt, control_period=period)
    assert len(ctrl.calls) == r.t.size == round(0.2 / period) + 1
    np.testing.assert_allclose(np.diff(ctrl.calls), period, rtol=1e-9)
    assert r.physics_steps == round(0.2 / dt)


class Runaway(Controller):
    """Positive feedback on speed: drives the mechanism apart when the supply allows."""

    name = "runaway"

    def update(self, obs):
        return 1e4 * (obs.omega + 1.0)


def test_divergence_is_reported_with_time_and_reason():
    params = Params().replace(motor={"v_max": 1e6})
    with pytest.raises(SimulationDiverged, match=r"diverged at t=\d+\.\d+ s: ") as info:
        simulate(Runaway(), "hold", duration=2.0, params=params)
    assert 0.0 < info.value.time < 2.0
    assert info.value.reason


def test_bad_input_is_rejected_before_simulating():
    with pytest.raises(ValueError, match="whole multiple of dt"):
        simulate(stiff_pid(), "hold", duration=0.1, dt=0.001, control_period=0.0007)
    with pytest.raises(ValueError, match="unknown plant"):
        simulate(stiff_pid(), plant="rigid")
    with pytest.raises(ValueError, match="duration must be > 0"):
        simulate(stiff_pid(), duration=-1.0)
    with pytest.raises(ValueError, match=r"leaves the workspace at t="):
        simulate(stiff_pid(), Circle(radius=0.5))
    with pytest.raises(TypeError, match=r"controllers\.Controller"):
        simulate(lambda obs: np.zeros(3))

    class Bad(Controller):
        def update(self, obs):
            return np.zeros(2)

    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        simulate(Bad(), "hold", duration=0.01)

    class NaNs(Controller):
        def update(self, obs):
            return np.full(3, np.nan)

    with pytest.raises(ValueError, match="non-finite voltage"):
        simulate(NaNs(), "hold", duration=0.01)


def test_same_run_twice_is_identical():
    a = simulate(stiff_pid(), "helix", duration=1.0)
    b = simulate(stiff_pid(), "helix", duration=1.0)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.current, b.current)


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "lots"])
def test_a_memory_limit_that_is_no_limit_is_refused(tmp_path, capsys, monkeypatch, value):
    """MARYLAND_MAX_RUN_GIB=nan would compare False with every size: no limit at all."""
    from maryland_mj import cli

    monkeypatch.setenv("MARYLAND_MAX_RUN_GIB", value)
    out = tmp_path / "o"
    assert cli.main(["compare", "--controllers", "stiff_pid", "--out", str(out), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        f"maryland-bench: error: MARYLAND_MAX_RUN_GIB={value!r} is not a number of GiB > 0"
    ]
    assert not out.exists()


# --------------------------------------------------- parameters MuJoCo will not compile


def _never(*args, **kwargs):
    raise AssertionError("the work started before the parameters were checked")


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    ("lines", "command", "message"),
    [
        ("m_a = 1e-13", ["paper"], "inertia must satisfy A + B >= C"),
        ("m_p = 1e-20\nm_b = 0.5", ["compare", "--controllers", "pid"], "larger than mjMINVAL"),
    ],
)
def test_parameters_mujoco_refuses_are_bad_input(
    tmp_path, capsys, monkeypatch, lines, command, message
):
    from maryland_mj import cli
    from maryland_mj.bench import runs

    monkeypatch.setattr(runs, "simulate", _never)
    path = tmp_path / "p.toml"
    path.write_text(lines + "\n")
    out = tmp_path / "out"
    argv = [*command, "--params", str(path), "--out", str(out), "--quiet", "--jobs", "1"]
    assert cli.main(argv) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"maryland-bench: error: parameter file {path}: MuJoCo cannot compile")
    assert message in line
    assert not out.exists()


def test_a_sweep_over_parameters_mujoco_refuses_is_bad_input(tmp_path, capsys, monkeypatch):
    from maryland_mj import cli
    from maryland_mj.bench import runs

    monkeypatch.setattr(runs, "simulate", _never)
    path = tmp_path / "s.toml"
    path.write_text('controllers = ["pid"]\nduration = 0.2\n[grid]\n"params.m_b" = [0.05, 1e-11]\n')
    out = tmp_path / "out"
    argv = ["sweep", str(path), "--out", str(out), "--quiet", "--executor", "sequential"]
    assert cli.main(argv) == 2
    assert "inertia must satisfy A + B >= C" in _one_error_line(capsys)
    assert not out.exists()


def test_simulate_refuses_parameters_mujoco_refuses_and_the_decoupled_plant_takes_them():
    light = Params(m_p=1e-18)
    with pytest.raises(ValueError, match=r"MuJoCo cannot compile the model .* mjMINVAL"):
        simulate(stiff_pid(), "hold", params=light, duration=0.01)
    result = simulate(stiff_pid(), "hold", params=light, duration=0.01, plant="decoupled")
    assert np.isfinite(result.theta).all()


# ------------------------------------------- a run too long for memory, from every command


def _long_sweep(tmp_path, duration):
    path = tmp_path / "long.toml"
    path.write_text(f'controllers = ["pid"]\nduration = {duration}\n')
    return ["sweep", str(path), "--executor", "sequential"]


def _long_baseline(tmp_path, duration):
    import json

    repo = Path(__file__).resolve().parents[1]
    doc = json.loads((repo / "benchmarks" / "baseline.json").read_text())
    doc["runs"] = doc["runs"][:2]  # mujoco runs
    doc["runs"][1]["config"]["duration"] = float(duration)
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(doc))
    return ["check", "--baseline", str(path), "--jobs", "1"]


@pytest.mark.parametrize("duration", ["4200", "3e8"])
@pytest.mark.parametrize(
    "command",
    [
        lambda tmp, d: ["compare", "--controllers", "pid,fopid", "--duration", d, "--jobs", "1"],
        lambda tmp, d: ["tuned", "--gains", "maryland_mj/tuned/tuned_speed.json", "--duration", d],
        lambda tmp, d: ["study", "friction", "--duration", d, "--executor", "sequential"],
        _long_sweep,
        _long_baseline,
    ],
    ids=["compare", "tuned", "study", "sweep", "check"],
)
def test_a_run_too_long_for_memory_is_one_line_from_every_command(
    tmp_path, capsys, monkeypatch, command, duration
):
    from maryland_mj import cli
    from maryland_mj.bench import runs

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    monkeypatch.setattr(runs, "simulate", _never)
    out = tmp_path / "out"
    argv = [*command(tmp_path, duration), "--quiet"]
    argv += [] if argv[0] == "check" else ["--out", str(out)]
    assert cli.main(argv) == 2
    line = _one_error_line(capsys)
    where = {"check": f"baseline file {argv[2]}: run ", "sweep": f"{argv[1]}: run "}
    where["study"] = "run 'friction_"  # the file and the run are named
    assert line.startswith("maryland-bench: error: " + where.get(argv[0], "a run of")), line
    assert f"a run of {float(duration):g} s at 0.001 s control period needs about" in line
    assert line.endswith("over the limit of 4 GiB (set MARYLAND_MAX_RUN_GIB to change it)")
    assert not out.exists()


def test_a_run_too_long_for_memory_is_refused(tmp_path, capsys, monkeypatch, bad_input):
    out = tmp_path / "o"
    bad_input(
        capsys,
        ["compare", "--controllers", "pid", "--out", str(out), "--quiet", "--duration", "1e6"],
        "over the limit of 4 GiB (set MARYLAND_MAX_RUN_GIB",
    )
    monkeypatch.setenv("MARYLAND_MAX_RUN_GIB", "0.001")
    bad_input(
        capsys,
        ["compare", "--controllers", "pid", "--out", str(out), "--quiet"],
        "a run of 15 s at 0.001 s control period needs about",
    )


# ----------------------------------------------------- MuJoCo's messages, documented errors


def test_mujoco_messages_go_to_the_reason_and_a_log_not_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    params = tmp_path / "p.toml"
    params.write_text("[motor]\nv_max = 1e7\n")
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            "PID(kp=1e4)",
            "--params",
            str(params),
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--duration",
            "0.5",
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 1
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["status"] == "failed" and "The simulation is unstable" in run["reason"]
    assert "The simulation is unstable" in (out / "mujoco.log").read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_simulate_raises_what_it_documents():
    with pytest.raises(TypeError, match=r"params must be maryland_mj\.Params"):
        simulate(PID(), "hold", params={"a": 0.2})
    with pytest.raises(ValueError, match="control_period must be > 0 s and finite"):
        simulate(PID(), "hold", control_period=float("inf"))
    with pytest.raises(ValueError, match="duration must be a number of seconds"):
        simulate(PID(), "hold", duration="long")
    with pytest.raises(ValueError, match="unknown trajectory"):
        simulate(PID(), ["hold"])
    with pytest.raises(ValueError, match="PID kp must be a number, got 'a'"):
        PID(kp="a")
