import numpy as np
import pytest

from maryland_mj import Params
from maryland_mj.bench.metrics import compute_metrics, overshoot
from maryland_mj.simulation import SimulationResult


def synthetic(n=1001, tc=0.01):
    t = np.arange(n) * tc
    ones = np.ones((n, 3))
    theta_des = np.where(t[:, None] > 5.0, 1.0, 0.0) * ones
    # The response reaches the new target with a 0.2 rad overshoot that decays.
    after = np.clip(t - 5.0, 0.0, None)[:, None]
    theta = np.where(t[:, None] > 5.0, 1.0 + 0.2 * np.exp(-after) * np.sin(3 * after) / 0.43, 0.0)
    theta = theta * ones
    torque_des = 0.5 * ones
    torque = torque_des - np.array([0.1, 0.2, 0.3])
    voltage = np.tile([36.0, 10.0, -36.0], (n, 1))
    current = np.tile([1.0, 2.0, 3.0], (n, 1))
    p = np.zeros((n, 3))
    return SimulationResult(
        t=t,
        theta=theta,
        theta_des=theta_des,
        omega=0 * ones,
        omega_des=0 * ones,
        voltage=voltage,
        current=current,
        torque=torque,
        torque_des=torque_des,
        platform=p + np.array([0.003, 0.004, 0.0]),
        platform_des=p,
        closure_violation=np.full(n, 2e-9),
        tilt=np.full(n, 1e-8),
        controller="x",
        trajectory="x",
        plant="mujoco",
        motor="python",
        variant="lumped",
        dt=tc / 2,
        control_period=tc,
        params=Params(),
        switch_times=(5.0,),
    )


def test_sse_mse_by_hand():
    r = synthetic()
    m = compute_metrics(r)
    n = r.t.size
    np.testing.assert_allclose(m["sse_torque"], [n * 0.01, n * 0.04, n * 0.09])
    np.testing.assert_allclose(m["mse_torque"], [0.01, 0.04, 0.09])
    e = r.theta_des - r.theta
    np.testing.assert_allclose(m["sse_angle"], np.sum(e**2, axis=0))
    np.testing.assert_allclose(m["mse_angle"], np.mean(e**2, axis=0))
    np.testing.assert_allclose(m["max_abs_torque_error"], [0.1, 0.2, 0.3])
    assert m["platform_rms_error_m"] == pytest.approx(0.005)
    assert m["platform_peak_error_m"] == pytest.approx(0.005)
    np.testing.assert_allclose(m["saturation_fraction"], [1.0, 0.0, 1.0])
    # Σ V i Tc over n samples: 36·1, 10·2, −36·3 W.
    np.testing.assert_allclose(m["electrical_energy_j"], np.array([36, 20, -108]) * n * 0.01)
    np.testing.assert_allclose(m["electrical_energy_abs_j"], np.array([36, 20, 108]) * n * 0.01)
    assert m["max_closure_violation_m"] == 2e-9 and m["max_tilt_rad"] == 1e-8
    assert m["samples"] == n


def test_peak_torque_error_is_taken_after_the_start_up():
    # The motor starts at 0 A: e_τ(0) = Tm_des(0) whatever the controller, then a take-up
    # transient; the peak after STARTUP_S is the tracking's, the start-up's its own number.
    from maryland_mj.bench.metrics import STARTUP_S

    r = synthetic()
    e = np.tile([0.1, 0.2, 0.3], (r.t.size, 1))
    e[0] = 5.0  # the initial condition: excluded from both
    e[1:3] = [0.7, 0.8, 0.9]  # the take-up, inside the start-up window
    k = round(STARTUP_S / r.control_period)
    e[k] = [0.4, 0.1, 0.3]  # the first sample after it counts
    e[k - 1, 2] = 0.95  # the start-up window's last sample
    r.torque[:] = r.torque_des - e
    m = compute_metrics(r)
    np.testing.assert_allclose(m["max_abs_torque_error"], [0.4, 0.2, 0.3])
    np.testing.assert_allclose(m["startup_max_abs_torque_error"], [0.7, 0.8, 0.95])
    # A run that ends inside the start-up has no tracking peak (None, not the start-up's).
    short = compute_metrics(synthetic(n=k))
    assert short["max_abs_torque_error"] is None
    np.testing.assert_allclose(short["startup_max_abs_torque_error"], [0.1, 0.2, 0.3])


def test_overshoot_after_switch():
    r = synthetic()
    rad, pct = overshoot(r.t, r.theta, r.theta_des, r.switch_times)
    excursion = (r.theta - r.theta_des)[r.t > 5.0, 0].max()
    np.testing.assert_allclose(rad[0], excursion)
    np.testing.assert_allclose(pct[0], 100 * excursion)  # the step is 1 rad
    assert 0.25 < excursion < 0.35
    # A response that approaches from below never overshoots.
    rad, _ = overshoot(r.t, np.minimum(r.theta, r.theta_des), r.theta_des, r.switch_times)
    np.testing.assert_allclose(rad[0], 0.0)


def test_aggregates_are_declared_once_and_documented():
    """Each aggregate is its metric reduced over the motors, the score's summary and a
    study's rows take the same one, and docs/metrics.md lists every one."""
    from pathlib import Path

    from maryland_mj.bench.metrics import AGGREGATES, aggregate, recovery
    from maryland_mj.bench.report import SUMMARY_AGGREGATES, summary_rows
    from maryland_mj.bench.score import SCORE_SUMMARY

    r = synthetic()
    m = compute_metrics(r)
    assert aggregate("sse_torque", m) == sum(m["sse_torque"])
    assert aggregate("voltage_saturation_fraction", m) == 1.0
    assert aggregate("platform_rms_error_mm", m) == pytest.approx(5.0)
    assert aggregate("max_overshoot_deg", m) == pytest.approx(
        np.degrees(max(m["overshoot_rad"][0]))
    )
    assert aggregate("disturbance_peak_deviation_rad", m) is None  # no disturbance: no value
    assert aggregate("peak_voltage_v", m) is None  # a metric the run did not give
    assert recovery(m) == (None, None)
    assert recovery({"disturbance_recovery_s": [[0.1, None, 0.2]]}) == (False, None)
    assert recovery({"disturbance_recovery_s": [[0.1, 0.3], [0.2, 0.0]]}) == (True, 0.3)
    assert set(SCORE_SUMMARY) - {"disturbance_recovery_s"} <= set(AGGREGATES)
    assert set(SUMMARY_AGGREGATES) <= set(AGGREGATES)
    (row,) = summary_rows([{"labels": {}, "name": "x", "status": "ok", "metrics": m}])
    assert row["sse_torque"] == aggregate("sse_torque", m)
    docs = (Path(__file__).resolve().parents[1] / "docs" / "metrics.md").read_text()
    assert all(f"`{name}`" in docs for name in AGGREGATES), "docs/metrics.md, Aggregates"
