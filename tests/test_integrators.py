"""MuJoCo's integrators, RK4 above all: the motor's current and the mechanism integrated
together to 4th order, checked against references that share no code with MuJoCo."""

import json

import mujoco
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from maryland_mj import MotorParams, Params, cli, load_model, simulate
from maryland_mj.bench.runs import RunConfig
from maryland_mj.controllers import PID
from maryland_mj.controllers.base import Observation
from maryland_mj.experiments.convergence import (
    CONVERGENCE_REFERENCE,
    CONVERGENCE_SETTINGS,
    REFERENCE_CHECK,
)
from maryland_mj.physics.actuator import rotor_model
from maryland_mj.physics.dynamics import forward_dynamics, lagrangian
from maryland_mj.physics.kinematics import limb_state
from maryland_mj.physics.model import DEFAULT_INTEGRATOR, INTEGRATORS, integrator_option
from maryland_mj.physics.motor_callbacks import python_motor_callbacks
from maryland_mj.physics.trajectories import TRAJECTORIES, get_trajectory, joint_reference
from maryland_mj.simulation import ClosedLoop

MOTOR = MotorParams()
RK4 = mujoco.mjtIntegrator.mjINT_RK4
IMPLICITFAST = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def stiff_pid():
    """A stiff position PID (V/rad, V/(rad·s), V·s/rad) that tracks the paper trajectory."""
    return PID(kp=300.0, ki=3000.0, kd=10.0, error="position")


def voltage(t):
    """A demanding voltage profile (V) within ±V_max: a 3 Hz sine over a step."""
    return 22.0 * np.sin(2 * np.pi * 3 * t) + (12.0 if t > 0.1 else -5.0)


def rotor_errors(integrator, h, seconds=0.2):
    """Largest error of the free rotor's current (A) and speed (rad/s) against the exact
    solution of eq. (17) with the voltage held over each step (matrix exponential)."""
    m = MOTOR
    a = np.array([[-m.ra / m.la, -m.kv / m.la], [m.kt / m.jm, -m.bm / m.jm]])
    block = np.zeros((3, 3))
    block[:2, :2], block[0, 2] = a * h, h / m.la
    step = scipy.linalg.expm(block)  # x⁺ = Φ x + Γ V, exact for V held
    model = rotor_model(m, "python", timestep=h, integrator=integrator)
    data = mujoco.MjData(model)
    exact = np.zeros(2)
    worst = np.zeros(2)
    with python_motor_callbacks(model, data, m):
        for _ in range(round(seconds / h)):
            volt = voltage(data.time)
            data.ctrl[0] = volt
            mujoco.mj_step(model, data)
            exact = step[:2, :2] @ exact + step[:2, 2] * volt
            worst = np.maximum(worst, np.abs([data.act[0] - exact[0], data.qvel[0] - exact[1]]))
    return worst


def test_rk4_integrates_the_motor_current_to_fourth_order():
    default = rotor_errors(IMPLICITFAST, 5e-4)
    coarse, fine = rotor_errors(RK4, 5e-4), rotor_errors(RK4, 2.5e-4)
    # Measured at 0.5 ms: implicitfast 2.2e-3 A, 4.2e-2 rad/s (first order: halves with
    # h); RK4 2.1e-6 A, 2.9e-7 rad/s, 17x smaller at half the step (4th order).
    assert default[1] > 2e-2
    assert (coarse < [1e-5, 2e-6]).all()
    assert (coarse / fine > 12).all()
    # actearly under RK4 would give each stage the current of one whole step ahead
    # (first order again): the motor refuses such a model.
    model = rotor_model(MOTOR, "python", integrator=RK4)
    model.actuator_actearly[:] = True
    with pytest.raises(ValueError, match="needs actearly off"):
        python_motor_callbacks(model, mujoco.MjData(model), MOTOR)


def test_compiled_and_interpreted_motor_are_bit_identical_under_rk4():
    runs = [
        simulate(stiff_pid(), "paper", duration=0.3, motor=motor, integrator="RK4")
        for motor in ("python", "python_interpreted")
    ]
    for name in ("theta", "omega", "current", "closure_violation", "qpos"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name), name)
    assert runs[0].integrator == "RK4" and runs[0].config()["integrator"] == "RK4"


def test_the_model_carries_the_integrator_and_the_motor_follows():
    assert integrator_option(DEFAULT_INTEGRATOR) == load_model().opt.integrator == RK4
    for name in INTEGRATORS:
        model = load_model(motor="python", integrator=name)
        assert model.opt.integrator == integrator_option(name)
        # Each Runge-Kutta stage takes its torque from its own current.
        assert model.actuator_actearly.all() == (name != "RK4")
    with pytest.raises(ValueError, match=r"motor 'native' .* not integrated consistently by RK4"):
        load_model(motor="native", integrator="RK4")
    with pytest.raises(ValueError, match="unknown integrator 'rk4'"):
        load_model(integrator="rk4")
    with pytest.raises(ValueError, match="applies to the MuJoCo plant only"):
        simulate(stiff_pid(), "hold", plant="decoupled", integrator="Euler")
    with pytest.raises(ValueError, match="motor 'native'"):
        ClosedLoop("hold", motor="native", integrator="RK4")


def closure_from_sites(result, samples):
    """Largest |site1 − site2| of the loop closures at logged samples (m), from qpos alone."""
    model = load_model(result.params, motor="python")
    data = mujoco.MjData(model)
    out = []
    for k in samples:
        data.qpos[:] = result.qpos[k]
        mujoco.mj_kinematics(model, data)
        gap = data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]
        out.append(np.abs(gap).max())
    return np.array(out)


def test_rk4_holds_the_loop_closure_throughout_the_paper_trajectory():
    r = simulate(stiff_pid(), "paper", integrator="RK4")
    # The whole 15 s, jumps of the desired pose and saturated transients included.
    # Measured: 1.2e-7 m, the closures' own compliance (solref 4 ms; the same at 1/8 of
    # the step); implicitfast at 0.5 ms: 6e-6 m (tests/test_simulation.py).
    assert r.closure_violation.max() <= 2e-7
    assert np.abs(r.voltage).max() == Params().motor.v_max  # the jumps saturate
    # The logged residual is the one of the logged state (not of a Runge-Kutta stage).
    worst = int(np.argmax(r.closure_violation))
    samples = [0, worst, 5001, 10001, r.t.size - 1]
    np.testing.assert_allclose(
        closure_from_sites(r, samples), r.closure_violation[samples], rtol=1e-9, atol=1e-15
    )


def reference_run(trajectory, duration, control_period=1e-3):
    """The same loop (stiff PID, voltage held per period) on the oracle's forward dynamics
    (`forward_dynamics`, the lumped plant, rigid closures) integrated by DOP853 at rtol
    1e-10: θ (rad) and i (A) at the control instants."""
    params = Params()
    m = params.motor

    def rhs(t, y, volt):
        p, v, i = y[:3], y[3:6], y[6:]
        speed = limb_state(p, v, None, params).theta_dot
        acc = forward_dynamics(p, v, m.kt * i, params)
        return np.concatenate([v, acc, (volt - m.ra * i - m.kv * speed) / m.la])

    traj = get_trajectory(trajectory)
    t = np.arange(round(duration / control_period) + 1) * control_period
    theta_d, omega_d, alpha_d = joint_reference(traj, t, params)
    y = np.concatenate([traj(t[:1])[0][0], np.zeros(6)])  # at rest, no current: as simulate
    controller = stiff_pid()
    controller.reset(control_period, m.v_max)
    obs = Observation()
    theta, current = np.empty((t.size, 3)), np.empty((t.size, 3))
    for k in range(t.size):
        state = limb_state(y[:3], y[3:6], None, params)
        theta[k], current[k] = state.theta, y[6:]
        obs.t, obs.theta, obs.omega = t[k], state.theta, state.theta_dot
        obs.theta_des, obs.omega_des, obs.alpha_des = theta_d[k], omega_d[k], alpha_d[k]
        volt = np.clip(controller.update(obs), -m.v_max, m.v_max)
        if k < t.size - 1:
            sol = solve_ivp(
                rhs, (t[k], t[k + 1]), y, method="DOP853", rtol=1e-10, atol=1e-12, args=(volt,)
            )
            y = sol.y[:, -1]
    return theta, current


def test_forward_dynamics_inverts_the_oracle():
    rng = np.random.default_rng(1)
    p = np.array([0.0, 0.0, 0.32]) + rng.uniform(-0.03, 0.03, (6, 3))
    v, a = rng.normal(0, 0.2, (6, 3)), rng.normal(0, 2.0, (6, 3))
    motor = Params().motor
    oracle = lagrangian(p, v, a)
    torque = oracle.torque + motor.jm * oracle.theta_ddot + motor.bm * oracle.theta_dot
    np.testing.assert_allclose(forward_dynamics(p, v, torque), a, atol=1e-10)


def test_rk4_is_closer_to_an_independent_reference_than_the_default():
    # The start of the paper run: no current at t = 0, the platform sags under gravity
    # until the PID catches it (0.02 rad in 0.1 s): the run's fastest mechanics.
    theta, current = reference_run("paper", 0.2)
    errors = {}
    for integrator in ("implicitfast", "RK4"):
        r = simulate(stiff_pid(), "paper", duration=0.2, integrator=integrator, dt=0.0005)
        errors[integrator] = (np.abs(r.theta - theta).max(), np.abs(r.current - current).max())
    default = simulate(stiff_pid(), "paper", duration=0.2)  # RK4 at 1 ms
    errors["default"] = (np.abs(default.theta - theta).max(), None)
    # Measured at dt = 0.5 ms: implicitfast 2.3e-4 rad (first order: halves with dt);
    # RK4 2.2e-8 rad, what is left of the lumped model's differences (near-massless
    # parts, the closures' compliance at solref 4 ms) — 1e4 times closer; the default,
    # RK4 at 1 ms, as close.
    assert 1e-4 < errors["implicitfast"][0] < 5e-4
    assert errors["RK4"][0] < 5e-8
    assert errors["default"][0] < 1e-4 * errors["implicitfast"][0]
    assert errors["RK4"][1] < 1e-3 * errors["implicitfast"][1]


def test_run_config_and_env_forward_the_integrator():
    from maryland_mj.env import MarylandTrackingEnv

    config = RunConfig.of("stiff_pid", trajectory="hold", duration=0.05, integrator="RK4")
    config.validate()
    assert RunConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown integrator 'RK5'"):
        RunConfig.of("stiff_pid", integrator="RK5").validate()
    env = MarylandTrackingEnv("hold", integrator="RK4", duration=0.05)
    env.reset(seed=0)
    model = env._loop.plant.model
    assert model.opt.integrator == RK4 and not model.actuator_actearly.any()
    with pytest.raises(ValueError, match="unknown integrator"):
        MarylandTrackingEnv("hold", integrator="Verlet")


def bad_input(capsys, argv, message, absent):
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not absent.exists()


def test_unknown_integrator_on_the_command_line_and_in_a_sweep_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["compare", "--controllers", "pid", "--out", str(out), "--quiet", "--no-figures"]
    bad_input(capsys, [*argv, "--integrator", "rk4"], "invalid choice: 'rk4'", out)
    bad_input(
        capsys,
        [*argv, "--plant", "decoupled", "--integrator", "implicit"],
        "applies to the MuJoCo plant only",
        out,
    )
    bad_input(capsys, [*argv, "--motor", "native", "--integrator", "RK4"], "motor 'native'", out)
    path = tmp_path / "s.toml"
    path.write_text('controllers = ["pid"]\n[grid]\nintegrator = ["RK4", "Verlet"]\n')
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], "'Verlet'", out)
    path.write_text('controllers = ["pid"]\nintegrator = 4\n')
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], "integrator", out)


def test_convergence_study_holds_each_setting_to_the_criterion(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["study", "convergence", "--controllers", "stiff_pid", "--duration", "0.2"]
    assert cli.main([*argv, "--out", str(out), "--quiet", "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    assert "criterion, against RK4 at 0.125 ms, on every case whose reference is converged" in (
        printed
    )
    folder = out / "convergence"
    assert (folder / "convergence.png").stat().st_size > 0
    doc = json.loads((folder / "summary.json").read_text())
    rows = {(r["trajectory"], r["dt_ms"], r["integrator"]): r for r in doc["summary"]}
    settings = {*CONVERGENCE_SETTINGS, REFERENCE_CHECK, CONVERGENCE_REFERENCE}
    assert len(rows) == len(TRAJECTORIES) * len(settings)
    cases = {c["name"]: c for c in doc["cases"]}
    for trajectory in TRAJECTORIES:
        ref = rows[(trajectory, 0.125, "RK4")]
        reference = sum(cases[ref["name"]]["metrics"]["sse_torque"])
        for (traj, _, _), r in rows.items():
            if traj == trajectory:
                sse = sum(cases[r["name"]]["metrics"]["sse_torque"])
                assert r["rel_sse_torque"] == pytest.approx(
                    abs(sse - reference) / reference, rel=1e-12
                )
        assert ref["rel_sse_torque"] == 0.0 and ref["converged_reference"]
        assert rows[(trajectory, 1.0, "RK4")]["cost_vs_default"] == 1.0
        # First order: implicitfast's difference halves with the step; RK4 at the
        # default step is far closer than implicitfast at a quarter of it.
        old = [rows[(trajectory, dt, "implicitfast")]["rel_sse_torque"] for dt in (0.5, 0.25)]
        assert old[0] / old[1] == pytest.approx(2.0, rel=0.25)
        assert rows[(trajectory, 1.0, "RK4")]["rel_sse_torque"] < 1e-2 * old[1]
    findings = doc["findings"]
    assert findings["default"] == "RK4 1 ms" and findings["default_meets"] is True
    assert findings["settings"]["implicitfast 0.5 ms"]["meets"] is False
    assert findings["criterion"]["rtol"] == 1e-3


def test_study_options_are_checked_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "out"
    bad_input(
        capsys,
        ["study", "payload", "--controllers", "pid", "--out", str(out), "--quiet"],
        "study 'payload' has a fixed set of controllers",
        out,
    )
    bad_input(
        capsys,
        ["study", "convergence", "--controllers", "nosuch", "--out", str(out), "--quiet"],
        "nosuch",
        out,
    )
