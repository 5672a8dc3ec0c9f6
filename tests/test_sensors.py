"""The rig's sensors and amplifier: encoder quantisation, speed by difference, delay, PWM."""

import math

import numpy as np
import pytest

from maryland_mj import simulate
from maryland_mj.bench.metrics import compute_metrics
from maryland_mj.controllers import PID
from maryland_mj.physics.sensors import check_sensors
from maryland_mj.simulation import ClosedLoop


class Recording(PID):
    """The stiff position PID, keeping a copy of every observation it was shown."""

    name = "recording"

    def __init__(self):
        super().__init__(kp=300.0, ki=3000.0, kd=10.0, error="position")
        self.seen: list[tuple[float, np.ndarray, np.ndarray]] = []

    def update(self, obs):
        self.seen.append((obs.t, np.array(obs.theta), np.array(obs.omega)))
        return super().update(obs)


def _run(sensors, duration=0.3, **kwargs):
    controller = Recording()
    result = simulate(controller, "paper", duration=duration, sensors=sensors, **kwargs)
    theta = np.array([s[1] for s in controller.seen])
    omega = np.array([s[2] for s in controller.seen])
    return result, theta, omega


def test_encoder_gives_only_whole_counts_nearest_the_true_angle():
    counts = 2000
    step = 2 * math.pi / counts
    r, theta, omega = _run({"encoder_counts": counts})
    n = theta / step
    np.testing.assert_allclose(n, np.round(n), rtol=0, atol=1e-9)
    assert np.abs(theta - r.theta).max() <= step / 2 * (1 + 1e-9)
    assert len(np.unique(np.round(n[:, 0]))) > 3  # the angle moved through several counts
    # speed: the backward difference of the quantised angle, zero at the first sample
    np.testing.assert_array_equal(omega[0], 0.0)
    np.testing.assert_allclose(omega[1:], np.diff(theta, axis=0) / r.control_period, rtol=1e-12)


def test_tachometer_speed_with_an_encoder_is_the_true_speed():
    r, _, omega = _run({"encoder_counts": 2000, "velocity": "tachometer"})
    np.testing.assert_array_equal(omega, r.omega)


@pytest.mark.parametrize("periods", [1, 3])
def test_delay_shifts_the_view_by_whole_samples(periods):
    r, theta, omega = _run({"delay": periods * 0.001})
    np.testing.assert_array_equal(theta[periods:], r.theta[:-periods])
    np.testing.assert_array_equal(omega[periods:], r.omega[:-periods])
    np.testing.assert_array_equal(theta[:periods], np.repeat(r.theta[:1], periods, axis=0))


def test_delay_at_a_longer_control_period_counts_its_periods():
    r, theta, _ = _run({"delay": 0.004}, control_period=0.002)
    np.testing.assert_array_equal(theta[2:], r.theta[:-2])


def test_pwm_voltage_takes_only_its_levels():
    bits = 8
    r, _, _ = _run({"pwm_bits": bits})
    step = r.params.motor.v_max / 2 ** (bits - 1)
    levels = r.voltage / step
    np.testing.assert_allclose(levels, np.round(levels), rtol=0, atol=1e-9)
    assert len(np.unique(np.round(levels))) > 5
    assert np.abs(r.voltage).max() <= r.params.motor.v_max


def test_everything_off_is_bit_identical_to_no_options():
    plain = compute_metrics(
        simulate(PID(kp=300.0, ki=3000.0, kd=10.0, error="position"), "paper", duration=0.5)
    )
    for options in (
        {"sensors": {}},
        {"sensors": {"delay": 0.0}},
        {"disturbances": []},
        {"sensors": None, "disturbances": None},
    ):
        again = compute_metrics(
            simulate(
                PID(kp=300.0, ki=3000.0, kd=10.0, error="position"),
                "paper",
                duration=0.5,
                **options,
            )
        )
        assert again == plain, options


@pytest.mark.parametrize(
    "sensors, match",
    [
        ({"encoder_counts": -5}, "encoder_counts"),
        ({"encoder_counts": 10.5}, "encoder_counts"),
        ({"pwm_bits": 0}, "pwm_bits"),
        ({"delay": 0.0015}, "whole number of control periods"),
        ({"delay": -0.001}, "delay"),
        ({"velocity": "radar"}, "velocity"),
        ({"lag": 1}, "unknown sensor setting"),
    ],
)
def test_bad_sensor_settings_are_named(sensors, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoop("hold", duration=1.0, sensors=sensors)


def test_sensor_defaults():
    assert check_sensors(None) == {}
    assert check_sensors({"encoder_counts": 100}, 0.001)["velocity"] == "difference"
    assert check_sensors({"delay": 0.003}, 0.001)["delay_periods"] == 3


@pytest.mark.parametrize("value", ["false", '""', "[]", "0j"])
def test_a_delay_that_is_no_number_is_refused_in_a_sweep_file(tmp_path, capsys, value):
    """No truthiness: `false`, "" or [] is no delay of 0 s (sweep files, grids, gains)."""
    from maryland_mj import cli

    path = tmp_path / "s.toml"
    value = {"0j": '"0"'}.get(value, value)
    path.write_text(f'name = "d"\ncontrollers = ["pid"]\nsensors = {{delay = {value}}}\n')
    out = tmp_path / "o"
    assert cli.main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "sensors delay must be a number of seconds" in lines[0], lines
    assert not out.exists()
