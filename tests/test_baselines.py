"""The model-based baselines: computed-torque control and linear ADRC (LQR: test_lqr.py).

Each against an independent reference where one exists: the joint-space oracle CTC uses
against MuJoCo's own inverse dynamics, the ESO against a plant whose disturbance is known;
then a short closed-loop run each, their search spaces through the tuning protocol, and
that neither imports MuJoCo or this package.
"""

import subprocess
import sys

import numpy as np
import pytest

from maryland_mj.bench.registry import build_controller
from maryland_mj.bench.runs import RunConfig, execute
from maryland_mj.controllers.adrc import ADRC
from maryland_mj.controllers.base import Observation
from maryland_mj.controllers.ctc import ComputedTorque
from maryland_mj.experiments import tuning
from maryland_mj.physics.dynamics import joint_space_torque, mujoco_inverse_dynamics
from maryland_mj.physics.trajectories import get_trajectory, joint_reference


def test_baselines_never_import_mujoco():
    code = (
        "import sys, maryland_mj.controllers.ctc, maryland_mj.controllers.adrc, "
        "maryland_mj.controllers.lqr; "
        "assert 'mujoco' not in sys.modules; "
        "assert not [n for n in sys.modules if n.startswith('maryland_mj.') "
        "and not n.startswith('maryland_mj.controllers')]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_joint_space_oracle_matches_mujoco_inverse_dynamics(model):
    trajectory = get_trajectory("helix")
    t = np.linspace(0.5, 7.5, 5)
    p, v, a = trajectory(t)
    theta, omega, alpha = joint_reference(trajectory, t)
    mine = np.array([joint_space_torque(*x) for x in zip(theta, omega, alpha, strict=True)])
    theirs = mujoco_inverse_dynamics(model, p, v, a, include_motor=True)
    assert np.abs(mine - theirs).max() < 1e-7 * np.abs(theirs).max()


def test_ctc_law_with_a_given_model():
    def model(theta, omega):
        return 2.0 * np.eye(3), np.full(3, 1.0) + omega

    ctc = ComputedTorque(kp=100.0, kd=20.0, model=model)
    ctc.reset(0.001, 36.0)
    obs = Observation(theta=np.full(3, 0.1), omega=np.full(3, 0.5), alpha_des=np.full(3, 3.0))
    obs.theta_des[:] = 0.2
    expected = 2.0 * (3.0 + 20.0 * (0.0 - 0.5) + 100.0 * 0.1) + 1.5
    np.testing.assert_allclose(ctc.update(obs), expected, rtol=1e-15)
    with pytest.raises(ValueError, match="needs a model"):
        ComputedTorque()


def test_eso_estimates_a_known_disturbance_and_adrc_rejects_it():
    """θ̈ = b V + d per motor with d a constant (the plant integrated exactly per period):
    the ESO's third state converges to d and the angle back to its set point."""
    b0, d, ts = 8.0, np.array([-60.0, 25.0, 0.0]), 0.001
    adrc = ADRC(omega_c=30.0, omega_o=150.0, b0=b0)
    adrc.reset(ts, 36.0)
    theta, omega = np.zeros(3), np.zeros(3)
    obs = Observation()
    for _ in range(3000):
        obs.theta[:], obs.omega[:] = theta, omega
        accel = b0 * np.clip(adrc.update(obs), -36.0, 36.0) + d
        theta, omega = theta + omega * ts + 0.5 * accel * ts**2, omega + accel * ts
    np.testing.assert_allclose(adrc.state[:, 2], d, atol=1e-6 * 60)
    np.testing.assert_allclose(theta, 0.0, atol=1e-9)


@pytest.mark.parametrize(("spec", "bound_mm"), [("ctc", 0.2), ("adrc", 1.0)])
def test_baselines_track_better_than_the_stiff_pid(spec, bound_mm):
    run = execute(RunConfig.of(controller=spec, trajectory="circle", duration=1.5))
    assert run.status == "ok", run.reason
    assert run.metrics["platform_rms_error_m"] < bound_mm * 1e-3
    assert max(run.metrics["saturation_fraction"]) == 0.0


def test_baselines_are_tunable_by_the_protocol():
    for spec in ("ctc", "adrc"):
        candidate = tuning.candidate(spec, "position")
        assert candidate.space.names == tuple(type(build_controller(spec)).search_space)
    protocol = tuning.Protocol(
        error="position",
        cost="torque",
        budget=3,
        starts=1,
        trajectory="hold",
        heldout=(),
        random_heldout=0,
    )
    doc = tuning.tune(["adrc"], protocol, executor="sequential")
    entry = doc["controllers"]["adrc"]
    assert entry["evaluations"] <= 3 and set(entry["gains"]) == {"omega_c", "omega_o", "b0"}


def test_adrc_default_input_gain_is_what_its_docstring_says():
    """b0 = 8 against Kt/(Ra J): 8.8 with the rotor and input link alone, 3.13 with the
    mechanism's joint-space inertia at home (the oracle's). The 4.8-5.4 this test once
    asserted were the inertia at input angles (0, 0, 0.35) rad: the platform's home
    position had been passed as the angles."""
    from maryland_mj.physics.dynamics import joint_space_model
    from maryland_mj.physics.kinematics import inverse
    from maryland_mj.physics.linearize import design_model
    from maryland_mj.physics.params import Params

    params = Params()
    motor = params.motor
    assert ADRC().b0 == 8.0
    alone = motor.kt / (motor.ra * (motor.jm + params.input_inertia))
    assert alone == pytest.approx(8.8, abs=0.05)
    theta = inverse(np.array(params.home), params)
    inertia, _ = joint_space_model(theta, np.zeros(3), params)
    whole = motor.kt / (motor.ra * np.diag(inertia))
    np.testing.assert_allclose(whole, 3.13, atol=0.01)  # the same on every joint: symmetry
    np.testing.assert_array_equal(design_model().b0, whole)
