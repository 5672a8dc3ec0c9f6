"""The allocation-free controller updates compute what the plain array formulas do, bit for bit.

The references below are the straightforward NumPy expressions of the same laws (one
new array per operation); the controllers' fast updates must give identical voltages,
also while saturated, where anti-windup holds the integrator.
"""

import numpy as np
import pytest

from maryland_mj.controllers import FOPID, PID
from maryland_mj.controllers.base import Observation

V_MAX = 36.0


def linear_reference(ctrl, errors):
    """u = [z | e]·[C; D], z⁺ = [z | e]·[Aᵀ; Bᵀ] with clamping, as one @ per product."""
    z_and_e = np.zeros_like(ctrl._z_and_e)
    i = ctrl._integ
    out = []
    for e in errors:
        z_and_e[:, -1] = e
        u = z_and_e @ ctrl._out
        z_next = z_and_e @ ctrl._next
        held = (np.abs(u) > V_MAX) & (u * e > 0)
        u = u - np.where(held, z_next[:, i] - z_and_e[:, i], 0.0)
        z_next[:, i] = np.where(held, z_and_e[:, i], z_next[:, i])
        z_and_e = z_next
        out.append(u)
    return np.array(out)


def gl_reference(ctrl, errors):
    """I ← I + KI·Ts·y_I, u = KP e + I + KD y_D with clamping, on arrays; (u, final I)."""
    integral = np.zeros(3)
    out = []
    for e in errors:
        new = integral + (ctrl.ki * ctrl.control_period) * ctrl._iop.step(e)
        u = ctrl.kp * e + new + ctrl.kd * ctrl._dop.step(e)
        held = (np.abs(u) > V_MAX) & (u * e > 0)
        u = u - np.where(held, new - integral, 0.0)
        integral = np.where(held, integral, new)
        out.append(u)
    return np.array(out), integral


def errors_and_updates(ctrl, n=3000, seed=0):
    """Speed errors that drive the output into saturation and back; the controller's u."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    errors = 4.0 * np.sin(2 * np.pi * t)[:, None] + 0.5 * rng.standard_normal((n, 3))
    obs = Observation()
    ctrl.reset(1e-3, V_MAX)
    updates = []
    for e in errors:
        obs.omega_des = e  # the speed error, with obs.omega = 0
        updates.append(ctrl.update(obs))
    return errors, np.array(updates)


@pytest.mark.parametrize(
    "make",
    [
        lambda: PID(kp=5.0, ki=40.0, kd=0.1, derivative_filter=2e-3),
        lambda: FOPID(5.0, 40.0, 0.1, 0.6, 0.7, method="oustaloup"),
        lambda: FOPID(5.0, 40.0, 0.1, 0.6, 0.7, method="refined"),
    ],
    ids=["pid", "fopid_oustaloup", "fopid_refined"],
)
def test_state_space_update_is_the_array_formula(make):
    ctrl = make()
    errors, updates = errors_and_updates(ctrl)
    assert (np.abs(updates) > V_MAX).any()  # the anti-windup path is exercised
    ref = make()
    ref.reset(1e-3, V_MAX)
    np.testing.assert_array_equal(updates, linear_reference(ref, errors))


def test_grunwald_letnikov_update_is_the_array_formula():
    make = lambda: FOPID(5.0, 40.0, 0.1, 0.6, 0.7, method="gl", memory=200)  # noqa: E731
    ctrl = make()
    errors, updates = errors_and_updates(ctrl)
    assert (np.abs(updates) > V_MAX).any()
    ref = make()
    ref.reset(1e-3, V_MAX)
    expected, integral = gl_reference(ref, errors)
    np.testing.assert_array_equal(updates, expected)
    np.testing.assert_array_equal(ctrl.integral, integral)


def test_the_default_batch_is_each_controllers_own_update():
    """A class without a batch of its own is driven by `EachUpdate`: each instance's
    `update` on its row, the same voltages; a row that raises or gives no three floats is
    rejected (NaN row), and `keep` drops stopped rows."""
    from maryland_mj.controllers.base import Controller, EachUpdate

    class Gain(Controller):
        def __init__(self, k):
            self.k = k

        def update(self, obs):
            if self.k == 0:
                raise RuntimeError("no gain")
            if self.k < 0:
                return [1.0, 2.0, 3.0]  # a list, not an array: its run's own checks decide
            return self.k * (obs.theta_des - obs.theta)

    controllers = [Gain(1.0), Gain(0.0), Gain(2.0), Gain(-1.0)]
    assert Gain.batch(controllers) == []
    update = EachUpdate(controllers, [0, 1, 2, 3])
    rng = np.random.default_rng(0)
    fields = ("theta", "omega", "theta_des", "omega_des", "alpha_des", "torque_des", "voltage_ff")
    obs = Observation(t=0.1, **{name: rng.normal(size=(4, 3)) for name in fields})
    volts = update.update(obs)
    for row in (0, 2):
        own = Observation(t=0.1, theta=obs.theta[row], theta_des=obs.theta_des[row])
        np.testing.assert_array_equal(volts[row], controllers[row].update(own))
    assert set(update.rejected) == {1, 3} and np.isnan(volts[[1, 3]]).all()
    assert isinstance(update.rejected[1], RuntimeError) and update.rejected[3] == [1.0, 2.0, 3.0]
    update.keep(np.array([True, False, True, False]))
    volts = update.update(
        Observation(t=0.2, theta=obs.theta[[0, 2]], theta_des=obs.theta_des[[0, 2]])
    )
    assert volts.shape == (2, 3) and not update.rejected
    np.testing.assert_array_equal(volts[1], 2.0 * (obs.theta_des[2] - obs.theta[2]))
