"""Disturbances and Coulomb friction, against static equilibria and momentum balances."""

import json

import numpy as np
import pytest
from scipy import optimize

from maryland_mj import Params, simulate
from maryland_mj.bench.metrics import compute_metrics, disturbance_response
from maryland_mj.controllers import PID
from maryland_mj.controllers.base import Controller
from maryland_mj.physics.disturbances import check_disturbances, schedule
from maryland_mj.physics.dynamics import inverse_dynamics
from maryland_mj.physics.kinematics import forward
from maryland_mj.simulation import ClosedLoop, Episode, RunSettings

LOAD = [0.1, -0.05, 0.02]  # N·m on motors 1, 2, 3
T_LOAD = 0.4  # s


class Zero(Controller):
    """No voltage at all: the motors are shorted through their armature."""

    name = "zero"

    def update(self, obs):
        return np.zeros(3)


def _step(value, time=T_LOAD, **extra):
    return {"kind": "motor_torque", "shape": "step", "time": time, "value": value, **extra}


def _fopid():
    from maryland_mj.controllers import FOPID

    return FOPID(kp=300.0, ki=3000.0, kd=10.0, lam=0.9, mu=0.8, error="position")


def _position_pid(ki):
    return PID(kp=300.0, ki=ki, kd=10.0, error="position")


def _static_angles(theta_des, load, params, kp):
    """θ where the P loop's torque Kt·KP/Ra·(θ_d − θ) plus the load holds the mechanism's
    gravity load (the oracle's holding torque at FK(θ)), solved exactly."""
    m = params.motor
    stiffness = m.kt * kp / m.ra

    def residual(theta):
        hold = inverse_dynamics(forward(theta, params), np.zeros(3), np.zeros(3), params)
        return stiffness * (theta_des - theta) + load - hold

    return optimize.fsolve(residual, theta_des, xtol=1e-13)


def test_p_only_load_shift_matches_static_stiffness_and_mechanism():
    params = Params()
    r = simulate(_position_pid(0.0), "hold", duration=1.3, disturbances=[_step(LOAD)])
    k0 = round(T_LOAD / r.control_period)
    before, after = r.theta[k0], r.theta[-1]
    theta_des = r.theta_des[-1]
    predicted = _static_angles(theta_des, np.array(LOAD), params, 300.0) - _static_angles(
        theta_des, np.zeros(3), params, 300.0
    )
    shift = after - before
    # The loop alone (Kt·KP/Ra) would give LOAD/stiffness; the mechanism's gravity
    # stiffness couples the joints, so the prediction is the coupled equilibrium.
    assert np.abs(predicted).max() > 1e-3
    # within 5 % asks the issue; it holds to 1 % (to 0.1 % in practice)
    miss = np.linalg.norm(shift - predicted)
    assert miss <= 0.01 * np.linalg.norm(predicted)
    # the static stiffness alone (no gravity stiffness of the mechanism) misses by ~3 %:
    # the test tells the two apart
    naive = np.array(LOAD) / (params.motor.kt * 300.0 / params.motor.ra)
    assert np.linalg.norm(shift - naive) > 5 * miss


def test_decoupled_plant_load_shift_is_load_over_stiffness():
    params = Params()
    r = simulate(
        _position_pid(0.0), "hold", plant="decoupled", duration=1.3, disturbances=[_step(LOAD)]
    )
    k0 = round(T_LOAD / r.control_period)
    stiffness = params.motor.kt * 300.0 / params.motor.ra
    np.testing.assert_allclose(r.theta[-1] - r.theta[k0], np.array(LOAD) / stiffness, rtol=1e-4)


def test_integral_action_rejects_a_step_load():
    r = simulate(_position_pid(3000.0), "hold", duration=1.5, disturbances=[_step(LOAD)])
    p_only = simulate(_position_pid(0.0), "hold", duration=1.5, disturbances=[_step(LOAD)])
    k0 = round(T_LOAD / r.control_period)
    error = r.theta_des - r.theta
    peak = np.abs(error[k0:] - error[k0]).max()
    assert peak > 1e-3  # the load did push
    assert np.abs(error[-1]).max() < 1e-3 * np.abs(p_only.theta[-1] - p_only.theta[k0]).max()
    m = compute_metrics(r)
    assert m["disturbance_recovery_s"][0][0] is not None
    assert 0.0 < m["disturbance_recovery_s"][0][0] < 1.1
    assert m["disturbance_peak_deviation_rad"][0][0] == pytest.approx(
        np.abs(error[k0:, 0] - error[k0, 0]).max()
    )
    # without integral action the deviation stays: never recovered
    assert compute_metrics(p_only)["disturbance_recovery_s"][0][0] is None


def test_platform_impulse_changes_its_momentum_by_the_impulse():
    impulse = np.array([0.03, -0.02, 0.05])  # N·s, world frame
    t0, tc = 0.1, 0.001
    controller = Zero()
    settings = RunSettings(
        duration=0.2,
        control_period=tc,
        disturbances=(
            {"kind": "platform_force", "shape": "impulse", "time": t0, "value": impulse},
        ),
    )
    episode = Episode("hold", settings, controller)
    loop, plant = episode.run, episode.run.plant
    # Free the platform (no loop closures): only gravity and the impulse act on it. With
    # no closures there is no mechanism to check (the residuals logged mean nothing).
    plant.data.eq_active[:] = 0
    plant.check = lambda k: None
    body = plant.layout.platform_body
    mass = plant.model.body_mass[body]
    free = plant.model.jnt_dofadr[plant.model.body_jntadr[body]]
    k0 = round(t0 / tc)
    momentum = {}
    with episode.running():
        while episode.outcome is None:
            obs = episode.observe()
            if loop.k in (k0, k0 + 1):
                momentum[loop.k] = mass * plant.data.qvel[free : free + 3].copy()
            if episode.hold(controller.update(obs)):
                episode.step()
    gravity = mass * np.array([0.0, 0.0, -loop.params.g]) * tc
    change = momentum[k0 + 1] - momentum[k0] - gravity
    np.testing.assert_allclose(change, impulse, rtol=1e-2)


def test_payload_step_changes_the_platform_mass_at_its_time():
    payload = {"kind": "payload", "shape": "step", "time": 0.1, "value": 0.3}
    controller = PID(kp=300.0, ki=3000.0, kd=10.0, error="position")
    episode = Episode("hold", RunSettings(duration=0.2, disturbances=(payload,)), controller)
    plant = episode.run.plant
    body = plant.layout.platform_body
    mass0 = plant.model.body_mass[body]
    masses = []
    with episode.running():
        while episode.outcome is None:
            masses.append(plant.model.body_mass[body])
            if episode.hold(controller.update(episode.observe())):
                episode.step()
    assert masses[100] == mass0 and masses[101] == pytest.approx(mass0 + 0.3)
    # the heavier platform sags: the holding torque grew by the oracle's prediction
    heavy = Params().replace(m_p=Params().m_p + 0.3)
    hold = inverse_dynamics(np.array(heavy.home), np.zeros(3), np.zeros(3), heavy)
    light = inverse_dynamics(np.array(Params().home), np.zeros(3), np.zeros(3), Params())
    assert np.all(hold > light)


def test_noise_disturbance_is_seeded_band_limited_and_scaled():
    t = np.arange(20001) * 0.001
    item = {"kind": "motor_torque", "shape": "noise", "time": 0.0, "value": [0.02, 0.0, 0.01]}
    checked = check_disturbances([{**item, "band": 5.0, "seed": 3}], 20.0, control_period=0.001)
    a = schedule(checked, t, 0.001).motor_torque
    b = schedule(checked, t, 0.001).motor_torque
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a[2000:].std(axis=0), [0.02, 0.0, 0.01], rtol=0.1)
    spectrum = np.abs(np.fft.rfft(a[:, 0])) ** 2
    freq = np.fft.rfftfreq(a.shape[0], 0.001)
    assert spectrum[freq > 50].mean() < 1e-3 * spectrum[freq < 2].mean()


def test_impulse_is_force_over_one_period_and_step_has_its_duration():
    t = np.arange(11) * 0.01
    items = check_disturbances(
        [
            {"kind": "platform_force", "shape": "impulse", "time": 0.03, "value": [0, 0, 0.5]},
            _step([1.0, 0, 0], time=0.045, duration=0.02),
        ],
        0.1,
    )
    s = schedule(items, t, 0.01)
    np.testing.assert_array_equal(s.platform_force[:, 2], [0, 0, 0, 50, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(s.motor_torque[:, 0], [0, 0, 0, 0, 0, 1, 1, 0, 0, 0])
    assert s.start == (3, 5)


def test_recovery_metric_on_a_known_signal():
    t = np.arange(101) * 0.01
    error = np.zeros((101, 3))
    error[20:, 0] = np.exp(-(t[20:] - t[20]) / 0.1) * 0.01  # 10 mrad decaying, τ = 0.1 s
    error[20:, 1] = 0.01  # a shift that stays
    peaks, recovery, iae = disturbance_response(t, error, (19,))
    assert peaks[0][0] == pytest.approx(0.01)
    # Σ d Tc of the 81 samples of the exponential, a geometric series (≈ 0.01·τ)
    assert iae[0][0] == pytest.approx(1e-4 * (1 - np.exp(-8.1)) / (1 - np.exp(-0.1)), rel=1e-9)
    assert iae[0][1] == pytest.approx(0.01 * 81 * 0.01)
    # back within 5 % of the peak after τ ln 20 = 0.2996 s, from t_s = 0.19 s
    assert recovery[0][0] == pytest.approx(0.01 + 0.3, abs=0.011)
    assert recovery[0][1] is None and recovery[0][2] == 0.0


def test_deviation_from_a_drift_is_the_drift_unless_measured_against_the_twin():
    t = np.arange(201) * 0.01
    drift = np.zeros((201, 3))
    drift[:, 0] = 2e-3 * t  # the loop's own error grows by 2 mrad/s, disturbed or not
    bump = np.zeros((201, 3))
    bump[50:, 0] = 1e-3 * np.exp(-(t[50:] - t[50]) / 0.05)  # the disturbance's 1 mrad
    peaks, recovery, _ = disturbance_response(t, drift + bump, (50,))
    # from e(t_s) = drift + 1 mrad: at the end 1.5 s of drift (3 mrad) less that 1 mrad
    assert peaks[0][0] == pytest.approx(2e-3, rel=1e-9)
    assert recovery[0][0] is None  # "never": the drift leaves the band
    peaks, recovery, iae = disturbance_response(t, drift + bump, (50,), reference=drift)
    assert peaks[0][0] == pytest.approx(1e-3, rel=1e-12)
    # back within the 0.5 mrad floor after τ ln 2 = 0.035 s: at the next sample, 0.04 s
    assert recovery[0][0] == pytest.approx(0.04, abs=1e-9)
    assert iae[0][0] == pytest.approx(1e-5 * (1 - np.exp(-30.2)) / (1 - np.exp(-0.2)))


def test_undisturbed_twin_gives_the_deviation_of_two_simulate_runs():
    from maryland_mj.bench.runs import RunConfig, execute

    push = _step([0.2, 0.0, 0.0], time=1.0)
    ctrl = "FOPID(kp=300, ki=3000, kd=10, lam=0.9, mu=0.8, error=position)"
    record = execute(
        RunConfig.of(
            ctrl, trajectory="hold", duration=1.6, disturbances=[push], deviation_from="undisturbed"
        )
    )
    assert record.status == "ok", record.reason
    built = [simulate(_fopid(), "hold", duration=1.6, disturbances=d) for d in ([push], None)]
    errors = [r.theta_des - r.theta for r in built]
    s = built[0].disturbance_starts[0]
    expected = np.abs(errors[0][s:] - errors[1][s:]).max(axis=0)
    np.testing.assert_array_equal(record.metrics["disturbance_peak_deviation_rad"][0], expected)
    start = execute(RunConfig.of(ctrl, trajectory="hold", duration=1.6, disturbances=[push]))
    # the FOPID still drifts at 1 s: measured from e(t_s) its deviation includes the drift
    drifted = np.abs(errors[0][s:] - errors[0][s]).max(axis=0)
    np.testing.assert_array_equal(start.metrics["disturbance_peak_deviation_rad"][0], drifted)
    assert not np.allclose(drifted, expected, rtol=1e-3)


def test_deviation_reference_is_checked():
    from maryland_mj.bench.runs import RunConfig

    with pytest.raises(ValueError, match="deviation_from must be one of"):
        RunConfig.of("stiff_pid", trajectory="hold", deviation_from="twin").validate()


@pytest.mark.parametrize("ratio, holds", [(0.8, True), (0.99, True), (1.1, False), (1.5, False)])
def test_coulomb_friction_holds_below_breakaway_and_not_above(ratio, holds):
    friction = 0.05  # N·m at each motor shaft
    params = Params(g=0.0).replace(motor={"friction": friction})
    load = ratio * friction
    r = simulate(
        Zero(), "hold", params=params, duration=0.8, disturbances=[_step([load] * 3, time=0.0)]
    )
    travel = np.abs(r.theta[-1] - r.theta[0])
    if holds:
        assert travel.max() < 1e-5  # the soft constraint's creep, ~0.4 µrad here
    else:
        # sliding: the shafts reach the speed where the net torque meets the damping
        # (Bm plus the shorted armature's back-EMF, Kv·Kt/Ra)
        speed = (load - friction) / params.motor.effective_damping
        np.testing.assert_allclose(r.omega[-1], speed, rtol=0.05)


def test_without_friction_the_same_load_slides():
    params = Params(g=0.0)
    r = simulate(
        Zero(), "hold", params=params, duration=0.3, disturbances=[_step([0.04] * 3, time=0.0)]
    )
    assert np.abs(r.theta[-1] - r.theta[0]).min() > 1e-3


def test_friction_is_written_into_the_model_from_params():
    from maryland_mj import load_model
    from maryland_mj.physics.layout import joint_name

    model = load_model(Params(passive_friction=0.01).replace(motor={"friction": 0.05}))
    assert model.joint(joint_name(1, "input")).frictionloss[0] == 0.05
    assert model.joint(joint_name(2, "rod_a")).frictionloss[0] == 0.01
    assert load_model().dof_frictionloss.max() == 0.0


@pytest.mark.parametrize(
    "items, match",
    [
        ([{**_step(LOAD), "colour": 1}], "unknown disturbance key"),
        ([{**_step(LOAD), "kind": "wind"}], "unknown disturbance kind"),
        ([{**_step(LOAD), "shape": "ramp"}], "no shape"),
        ([_step(LOAD, time=5.0)], "outside the run"),
        ([_step(LOAD, time=-1.0)], "outside the run"),
        ([_step([0.1, 0.0])], "3 numbers"),
        ([{"kind": "payload", "shape": "step", "time": 0.1, "value": "heavy"}], "value"),
        (
            [
                {
                    "kind": "platform_force",
                    "shape": "impulse",
                    "time": 0.1,
                    "value": [0, 0, 1],
                    "duration": 1,
                }
            ],
            "no duration",
        ),
        ([{"kind": "motor_torque", "shape": "noise", "time": 0.1, "value": [0, 0, 1]}], "band"),
    ],
)
def test_bad_disturbances_are_named(items, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoop("hold", duration=1.0, disturbances=items)


def test_decoupled_plant_refuses_platform_disturbances_and_friction():
    push = {"kind": "platform_force", "shape": "step", "time": 0.1, "value": [0, 0, 1]}
    with pytest.raises(ValueError, match="decoupled plant"):
        ClosedLoop("hold", plant="decoupled", duration=1.0, disturbances=[push])
    with pytest.raises(ValueError, match="Coulomb friction"):
        ClosedLoop("hold", plant="decoupled", params=Params().replace(motor={"friction": 0.1}))


def test_payload_that_leaves_no_mass_is_refused():
    light = {"kind": "payload", "shape": "step", "time": 0.1, "value": -5.0}
    with pytest.raises(ValueError, match="positive mass"):
        ClosedLoop("hold", duration=1.0, disturbances=[light])


def test_run_configs_and_sweep_files_carry_disturbances_and_sensors(tmp_path):
    from maryland_mj.bench.runs import RunConfig, execute
    from maryland_mj.experiments.sweep_file import load_sweep_file

    config = RunConfig.of(
        "stiff_pid",
        trajectory="hold",
        duration=0.6,
        disturbances=[_step(LOAD, time=0.2)],
        sensors={"encoder_counts": 4096},
    )
    config.validate()
    assert RunConfig.from_dict(config.to_dict()) == config
    record = execute(config)
    assert record.status == "ok"
    assert len(record.metrics["disturbance_peak_deviation_rad"]) == 1
    assert record.result.config()["sensors"]["encoder_counts"] == 4096
    path = tmp_path / "rig.toml"
    path.write_text(
        'controllers = ["stiff_pid"]\ntrajectory = "hold"\nduration = 0.5\n'
        'disturbances = [{kind = "platform_force", shape = "impulse", time = 0.2, '
        "value = [0.0, 0.0, 0.1]}]\n"
        '[grid]\n"sensors.encoder_counts" = [1024, 4096]\n'
    )
    study = load_sweep_file(path)
    assert [c.config.settings.sensors for c in study.cases] == [
        {"encoder_counts": 1024},
        {"encoder_counts": 4096},
    ]
    assert all(c.config.settings.disturbances[0]["kind"] == "platform_force" for c in study.cases)


def test_a_sweep_varies_a_disturbance_and_the_linear_loop_answers_in_proportion(tmp_path):
    from maryland_mj.bench.runs import run_all
    from maryland_mj.experiments.sweep_file import load_sweep_file

    path = tmp_path / "s.toml"
    path.write_text(
        'controllers = ["stiff_pid"]\ntrajectory = "hold"\nduration = 1.0\n'
        'deviation_from = "undisturbed"\n'
        'disturbances = [{kind = "motor_torque", shape = "step", time = 0.5, '
        "value = [0.1, 0, 0]}]\n"
        '[grid]\n"disturbances.1.value" = [[0.05, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]\n'
    )
    study = load_sweep_file(path)
    configs = [case.config for case in study.cases]
    assert [c.settings.disturbances[0]["value"][0] for c in configs] == [0.05, 0.1, 0.2]
    assert all(c.settings.disturbances[0]["time"] == 0.5 for c in configs)
    peaks = [r.metrics["disturbance_peak_deviation_rad"][0][0] for r in run_all(configs)]
    # an unsaturated PID is linear about its pose: the deviation is proportional to the load
    np.testing.assert_allclose(np.array(peaks) / peaks[1], [0.5, 1.0, 2.0], rtol=5e-3)


def _one_line_exit_2(capsys, argv, message, out):
    from maryland_mj import cli

    assert cli.main([*argv, "--out", str(out), "--quiet", "--no-figures"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not out.exists()


def test_a_disturbance_after_the_last_period_starts_is_refused(tmp_path, capsys):
    """A step at 0.2995 s of a 0.3 s run would start in no control period: refused, not
    accepted and silently never applied."""
    step = '{"kind": "motor_torque", "shape": "step", "time": 0.2995, "value": [0.1, 0, 0]}'
    argv = ["compare", "--controllers", "pid", "--duration", "0.3", "--disturbance", step]
    _one_line_exit_2(
        capsys, argv, "disturbance 1: time 0.2995 s falls after the start of", tmp_path / "o"
    )
    ok = check_disturbances([{**json.loads(step), "time": 0.299}], 0.3, control_period=0.001)
    assert schedule(ok, np.arange(301) * 0.001, 0.001).start == (299,)


def test_the_memory_of_band_limited_noise_counts_against_the_limit(tmp_path, capsys):
    """A tiny band needs a long impulse response to scale the noise: it is part of the
    run's memory estimate, refused in one line before anything is allocated."""
    noise = '{"kind": "motor_torque", "shape": "noise", "time": 0.0, "value": [0.1, 0, 0],'
    noise += ' "band": 5e-6}'
    argv = ["compare", "--controllers", "pid", "--duration", "1", "--disturbance", noise]
    _one_line_exit_2(capsys, argv, "over the limit of 4 GiB", tmp_path / "o")
