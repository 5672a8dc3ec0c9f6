import contextlib

import control
import mujoco
import numpy as np
import pytest

from maryland_mj import MotorParams, load_model, simulate
from maryland_mj.controllers import PID, Controller
from maryland_mj.physics.actuator import (
    CALLBACK_MOTORS,
    motor_kind,
    rotor_model,
)
from maryland_mj.physics.motor_callbacks import python_motor_callbacks

MOTOR = MotorParams()


def motor_hook(kind, model, data, motor=MOTOR):
    """The callback a motor kind needs while stepping (none for the native one)."""
    if kind not in CALLBACK_MOTORS:
        return contextlib.nullcontext()
    return python_motor_callbacks(model, data, motor, compiled=CALLBACK_MOTORS[kind])


def run_rotor(kind, voltage, seconds, motor=MOTOR):
    """Drive a free rotor with voltage(t) (V); returns t, current, speed, angle, torque."""
    model = rotor_model(motor, kind)
    data = mujoco.MjData(model)
    n = round(seconds / model.opt.timestep)
    out = np.empty((n + 1, 5))
    with motor_hook(kind, model, data, motor):
        for k in range(n + 1):
            out[k] = data.time, data.act[0], data.qvel[0], data.qpos[0], data.actuator_force[0]
            if k == n:
                break
            data.ctrl[0] = voltage(data.time)
            mujoco.mj_step(model, data)
    return out.T


def profile(t):
    return 30.0 * np.sin(2 * np.pi * 3 * t) + (12.0 if t > 0.5 else -5.0)


def test_python_motor_equals_native_under_voltage_profile():
    py = run_rotor("python", profile, 1.5)
    nat = run_rotor("native", profile, 1.5)
    _, i_py, w_py, th_py, tau_py = py
    _, i_nat, w_nat, th_nat, _ = nat
    assert np.abs(i_nat).max() > 10  # a demanding profile
    # Measured: 6e-5 A, 8e-4 rad/s, 7e-5 rad; the remaining difference is how each
    # treats the back-EMF within a step.
    assert np.abs(i_py - i_nat).max() < 2e-4
    assert np.abs(w_py - w_nat).max() < 2e-3
    assert np.abs(th_py - th_nat).max() < 2e-4
    np.testing.assert_allclose(tau_py, MOTOR.kt * i_py, rtol=1e-12)


def test_compiled_and_interpreted_callbacks_are_bit_identical_when_saturating():
    t = np.arange(0.0, 1.5, 5e-4)
    assert np.abs([profile(x) for x in t]).max() > MOTOR.v_max  # the clip is exercised
    compiled = run_rotor("python", profile, 1.5)
    interpreted = run_rotor("python_interpreted", profile, 1.5)
    assert np.abs(compiled[1]).max() > 10
    np.testing.assert_array_equal(compiled, interpreted)


@pytest.mark.parametrize("kind", ["python", "python_interpreted", "native"])
def test_no_load_speed_is_closed_form(kind):
    _, _, speed, _, _ = run_rotor(kind, lambda t: 36.0, 1.0)  # 20 mechanical time constants
    assert speed[-1] == pytest.approx(MOTOR.no_load_speed, rel=1e-7)
    assert MOTOR.no_load_speed == pytest.approx(28.886, abs=1e-3)


@pytest.mark.parametrize("kind", ["python", "python_interpreted", "native"])
def test_stall_torque_is_closed_form(kind):
    # A rotor 1e7 times heavier cannot move in 0.2 s: the motor is stalled.
    locked = MOTOR.__class__(**{**MOTOR.__dict__, "jm": MOTOR.jm * 1e7})
    _, current, speed, _, torque = run_rotor(kind, lambda t: 36.0, 0.2, motor=locked)
    assert abs(speed[-1]) < 1e-4  # back-EMF Kv·ω below 1e-5 V
    assert torque[-1] == pytest.approx(MOTOR.stall_torque, rel=1e-5)
    assert current[-1] == pytest.approx(36.0 / MOTOR.ra, rel=1e-5)


def test_open_loop_angle_matches_eq22():
    """θ(t) of the MuJoCo rotor under a voltage input vs python-control's simulation of eq. (22)."""
    m = MOTOR
    g22 = control.tf([m.kt], [m.la * m.jm, m.la * m.bm + m.ra * m.jm, m.ra * m.bm + m.kv * m.kt, 0])
    volt = lambda t: 5.0 + 4.0 * np.sin(2 * np.pi * 1.5 * t)  # noqa: E731
    t, _, _, theta, _ = run_rotor("python", volt, 1.0)
    # The rotor holds the voltage over each step (zero-order hold); simulate (22) so too.
    gd = control.sample_system(g22, 5e-4, method="zoh")
    u = np.array([volt(tt) for tt in t])
    ref = control.forced_response(gd, T=t, U=u).outputs
    assert theta[-1] > 3.0
    # MuJoCo's semi-implicit mechanics vs the exact ZOH solution: 2e-3 rad of 4.4 rad.
    assert np.abs(theta - ref).max() < 1e-3 * np.abs(ref).max()  # measured 4.6e-4


def test_motor_kinds_and_ctrl_range():
    for kind in ("python", "native", "torque"):
        model = load_model(motor=kind)
        assert motor_kind(model) == kind
    # The interpreted callback drives the same model.
    assert motor_kind(load_model(motor="python_interpreted")) == "python"
    model = load_model(motor="python")
    np.testing.assert_allclose(model.actuator_ctrlrange, [[-36, 36]] * 3)
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], MOTOR.kt)
    with pytest.raises(ValueError, match=r"unknown motor 'servo'"):
        load_model(motor="servo")


class Boom(Controller):
    name = "boom"

    def update(self, obs):
        if obs.t > 0.05:
            raise RuntimeError("controller failure")
        return np.zeros(3)


def test_no_callback_left_after_run_or_failure():
    assert mujoco.get_mjcb_act_dyn() is None
    simulate(PID(kp=50, error="position"), "hold", duration=0.05)
    assert mujoco.get_mjcb_act_dyn() is None
    with pytest.raises(RuntimeError, match="controller failure"):
        simulate(Boom(), "hold", duration=0.2)
    assert mujoco.get_mjcb_act_dyn() is None


def held_voltage_steps(model, data, steps=200, volt=(30.0, -50.0, 12.0)):
    """Step `data` with a constant (partly saturating) voltage; return the currents."""
    data.ctrl[:] = volt
    out = []
    for _ in range(steps):
        mujoco.mj_step(model, data)
        out.append(data.act.copy())
    return np.array(out)


@pytest.mark.parametrize("compiled", [True, False])
def test_previous_callback_restored_after_exception(compiled):
    model = load_model(motor="python")
    data = mujoco.MjData(model)

    def mine(m, d, i):
        return 0.0

    mujoco.set_mjcb_act_dyn(mine)
    try:
        with pytest.raises(ValueError, match="inside the block"):
            with python_motor_callbacks(model, data, MOTOR, compiled=compiled):
                mujoco.mj_step(model, data)
                assert mujoco.get_mjcb_act_dyn() is not mine
                raise ValueError("inside the block")
        assert mujoco.get_mjcb_act_dyn() is mine
    finally:
        mujoco.set_mjcb_act_dyn(None)


def test_interpreted_callback_refuses_foreign_data():
    model = load_model(motor="python")
    data, other = mujoco.MjData(model), mujoco.MjData(model)
    with python_motor_callbacks(model, data, MOTOR, compiled=False):
        mujoco.mj_step(model, data)
        with pytest.raises(RuntimeError, match="different MjData"):
            mujoco.mj_step(model, other)
    assert mujoco.get_mjcb_act_dyn() is None


def test_compiled_callback_refuses_foreign_data_with_nan_and_raises_on_exit():
    model = load_model(motor="python")
    data, other, reference = (mujoco.MjData(model) for _ in range(3))
    with python_motor_callbacks(model, reference, MOTOR, compiled=False):
        expected = held_voltage_steps(model, reference)
    with pytest.raises(RuntimeError, match="times for a different MjData"):
        with python_motor_callbacks(model, data, MOTOR):
            first = held_voltage_steps(model, data, steps=100)
            other.ctrl[:] = 30.0
            # No silent current: the callback answers NaN for `other`'s di/dt. (What the
            # engine then does with a NaN — warn and reset, or carry it — is its own.)
            mujoco.mj_forward(model, other)
            assert np.isnan(other.act_dot).all()
            mujoco.mj_step(model, other)
            rest = held_voltage_steps(model, data, steps=100)
    assert mujoco.get_mjcb_act_dyn() is None
    # The served MjData was not disturbed.
    np.testing.assert_array_equal(np.concatenate([first, rest]), expected)


def test_compiled_callback_nested_blocks_serve_their_own_data():
    model = load_model(motor="python")
    outer, inner, reference = (mujoco.MjData(model) for _ in range(3))
    with python_motor_callbacks(model, reference, MOTOR, compiled=False):
        expected = held_voltage_steps(model, reference)
    with python_motor_callbacks(model, outer, MOTOR):
        callback = mujoco.get_mjcb_act_dyn()
        first = held_voltage_steps(model, outer, steps=100)
        with python_motor_callbacks(model, inner, MOTOR):
            assert mujoco.get_mjcb_act_dyn() is callback  # compiled once per process
            np.testing.assert_array_equal(held_voltage_steps(model, inner), expected)
        rest = held_voltage_steps(model, outer, steps=100)
    np.testing.assert_array_equal(np.concatenate([first, rest]), expected)
