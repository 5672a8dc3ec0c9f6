import numpy as np
import pytest

from maryland_mj.controllers import FOPID, PID, Observation, paper_fopid, paper_pid

TS = 1e-3


def drive(ctrl, errors, vmax=1e9, mode="speed"):
    ctrl.reset(TS, vmax)
    obs = Observation()
    out = []
    for e in errors:
        if mode == "speed":
            obs.omega_des = np.asarray(e, dtype=float)
        else:
            obs.theta_des = np.asarray(e, dtype=float)
        out.append(ctrl.update(obs).copy())
    return np.array(out)


def test_step_response_by_hand():
    kp, ki, kd = 2.0, 3.0, 0.5
    out = drive(PID(kp, ki, kd), np.ones((4, 3)))[:, 0]
    # k = 0: kp + ki Ts + kd/Ts (derivative of the step from zero memory); then no derivative.
    expected = [kp + ki * TS * (k + 1) + (kd / TS if k == 0 else 0.0) for k in range(4)]
    np.testing.assert_allclose(out, expected, rtol=1e-13)


def test_filtered_derivative_is_first_order():
    tf = 0.01
    out = drive(PID(kd=1.0, derivative_filter=tf), np.ones((50, 3)))[:, 0]
    keep = tf / (tf + TS)
    expected = (1.0 / (tf + TS)) * keep ** np.arange(50)
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_error_signals():
    obs = Observation(theta=np.full(3, 0.1), theta_des=np.full(3, 0.3), omega=np.full(3, 2.0))
    pos, spd = PID(kp=1.0, error="position"), PID(kp=1.0, error="speed")
    pos.reset(TS, 36.0)
    spd.reset(TS, 36.0)
    np.testing.assert_allclose(pos.update(obs), 0.2)
    np.testing.assert_allclose(spd.update(obs), -2.0)
    with pytest.raises(ValueError, match="error must be one of"):
        PID(error="torque")


def test_anti_windup_holds_the_integral():
    vmax = 10.0
    errors = np.vstack([np.full((2000, 3), 5.0), np.full((50, 3), -0.1)])
    wound = drive(PID(kp=1.0, ki=50.0, anti_windup=False), errors, vmax)
    held = drive(PID(kp=1.0, ki=50.0, anti_windup=True), errors, vmax)
    # Without anti-windup the integral reaches 5·50·2 s = 500 V; with it, it stops
    # where the output meets v_max (kp e + I = 10 V, I = 5 V), so the reversal acts at once.
    assert wound[1999, 0] == pytest.approx(5.0 + 500.0, rel=1e-3)
    assert held[1999, 0] == pytest.approx(vmax, abs=0.3)
    assert held[-1, 0] < vmax and wound[-1, 0] > 400


def test_feedforward_adds_model_voltage():
    ctrl = PID(kp=1.0, feedforward=True)
    ctrl.reset(TS, 36.0)
    obs = Observation(voltage_ff=np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(ctrl.update(obs), [1.0, 2.0, 3.0])


def test_paper_presets():
    pid, fopid = paper_pid(), paper_fopid()
    assert (pid.kp, pid.ki, pid.kd, pid.error_signal) == (0.15, 0.05, 0.04, "speed")
    assert (fopid.kp, fopid.ki, fopid.kd, fopid.lam, fopid.mu) == (0.125, 0.8114, 0.0502, 0.5, 0.5)
    assert fopid.error_signal == "speed"
    assert pid.describe()["kp"] == 0.15


def test_bad_gains():
    with pytest.raises(ValueError, match="kp"):
        PID(kp=float("nan"))
    with pytest.raises(ValueError, match="derivative_filter"):
        PID(derivative_filter=-1.0)
    with pytest.raises(ValueError, match="control_period"):
        PID().reset(0.0, 36.0)


@pytest.mark.parametrize(
    ("make", "argument"),
    [
        (lambda: PID(feedforward="false"), "feedforward"),
        (lambda: PID(anti_windup=0), "anti_windup"),
        (lambda: FOPID(feedforward="no"), "feedforward"),
    ],
)
def test_flags_refuse_anything_but_true_or_false(make, argument):
    """A string is no flag: bool("false") is True, so the constructors check the type."""
    with pytest.raises(ValueError, match=f"{argument} must be True or False"):
        make()
