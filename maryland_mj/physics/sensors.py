"""Sensors and amplifier as a real rig has them: encoder, measurement delay, PWM levels.

A sensor setting is a plain table (JSON/TOML-ready), every key optional; all off by
default, and a run with none of them is the ideal rig, bit for bit:

- ``encoder_counts``: counts per revolution N of an incremental encoder on each motor.
  The controller sees θ quantised to a multiple of 2π/N (rounded to the nearest count);
- ``velocity``: how θ̇ is measured: "difference" (backward difference of the measured
  θ over one control period, zero at the first sample: the rig starts at rest) or
  "tachometer" (the true θ̇). Default: "difference" with an encoder, else "tachometer";
- ``delay``: measurement delay (s), a whole number d of control periods: the controller
  at t_k sees the measurement of t_{k−d} (of t_0 before that);
- ``pwm_bits``: resolution of a PWM amplifier: the applied voltage is rounded to a
  multiple of V_max/2^(bits−1) (a sign bit and bits−1 magnitude bits over ±V_max).

Measurement noise (`simulate(noise=...)`) is added to the true θ, θ̇ before the encoder
quantises it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SENSOR_KEYS",
    "VELOCITY_SOURCES",
    "check_sensors",
    "pwm_levels",
    "quantise_angle",
    "quantises",
    "voltage_step",
]

SENSOR_KEYS = {
    "encoder_counts": "counts per revolution of the motor encoders (whole number >= 1)",
    "velocity": "difference or tachometer",
    "delay": "measurement delay (s), a whole number of control periods",
    "pwm_bits": "resolution of the PWM amplifier over ±V_max (whole number >= 1)",
}
"""Keys of `simulate(sensors=...)`."""

MAX_PWM_BITS = 52
"""Finest PWM resolution accepted: 2^-51 V_max is a double's resolution of V_max."""

VELOCITY_SOURCES = ("difference", "tachometer")
"""How the measured θ̇ is obtained."""


def _whole(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"sensors {key} must be a whole number >= 1, got {value!r}")
    return int(value)


def quantises(sensors: Mapping[str, Any] | None) -> bool:
    """Whether a sensor setting rounds a signal (an encoder or a PWM amplifier).

    A loop through one turns a last-bit difference of the arithmetic into a whole
    quantisation step now and then, so its numbers reproduce less closely across engines
    (`maryland_mj.bench.provenance.CROSS_ENGINE_RTOL`).
    """
    return bool(sensors) and any(sensors.get(k) for k in ("encoder_counts", "pwm_bits"))


def check_sensors(
    sensors: Mapping[str, Any] | None,
    control_period: float | None = None,
    duration: float | None = None,
) -> dict[str, Any]:
    """Validate a sensor setting; return it normalised (the delay also in periods).

    Parameters
    ----------
    sensors : mapping, optional
        Keys `SENSOR_KEYS`; None or empty: the ideal rig.
    control_period : float, optional
        Tc (s): the delay must be a whole multiple of it.
    duration : float, optional
        Run length (s): the delay must be shorter (else the controller sees nothing new).

    Returns
    -------
    dict
        The given keys, typed, plus ``delay_periods`` (int) and ``velocity`` filled in.

    Raises
    ------
    ValueError
        An unknown key or a bad value, named.
    """
    if not sensors:
        return {}
    if not isinstance(sensors, Mapping):
        raise ValueError(f"sensors must be a table of {', '.join(SENSOR_KEYS)}, got {sensors!r}")
    unknown = sorted(set(sensors) - set(SENSOR_KEYS))
    if unknown:
        raise ValueError(f"unknown sensor setting(s) {unknown}; use {', '.join(SENSOR_KEYS)}")
    out: dict[str, Any] = {}
    for key in ("encoder_counts", "pwm_bits"):
        if sensors.get(key) is not None:
            out[key] = _whole(key, sensors[key])
    if out.get("pwm_bits", 0) > MAX_PWM_BITS:
        raise ValueError(
            f"sensors pwm_bits must be <= {MAX_PWM_BITS} (a double resolves no finer), "
            f"got {out['pwm_bits']}"
        )
    velocity = sensors.get("velocity")
    if velocity is None:
        velocity = "difference" if "encoder_counts" in out else "tachometer"
    if velocity not in VELOCITY_SOURCES:
        raise ValueError(f"sensors velocity must be one of {VELOCITY_SOURCES}, got {velocity!r}")
    out["velocity"] = velocity
    delay = sensors.get("delay")
    if delay is None:  # absent: no delay (no truthiness: false, "" and [] are refused)
        delay = 0.0
    if isinstance(delay, bool) or not isinstance(delay, int | float):
        raise ValueError(f"sensors delay must be a number of seconds, got {delay!r}")
    if not (math.isfinite(delay) and delay >= 0):
        raise ValueError(f"sensors delay must be >= 0 s, got {delay!r}")
    if duration is not None and delay >= duration:
        raise ValueError(f"sensors delay {delay!r} s must be shorter than the run ({duration:g} s)")
    out["delay"] = float(delay)
    periods = 0
    if control_period is not None and delay > 0:
        ratio = delay / control_period
        periods = round(ratio)
        if abs(ratio - periods) > 1e-9 * max(ratio, 1.0):
            raise ValueError(
                f"sensors delay {delay!r} s is not a whole number of control periods "
                f"({control_period!r} s)"
            )
    out["delay_periods"] = int(periods)
    return out


def quantise_angle(
    theta: NDArray[np.float64], counts: int | NDArray[np.int_]
) -> NDArray[np.float64]:
    """θ rounded to the nearest multiple of 2π/counts (rad); `counts` may be a column of
    one count per row of θ (runs of a batch)."""
    step = 2.0 * math.pi / counts
    return np.round(theta / step) * step


def voltage_step(v_max: float, bits: int) -> float:
    """The PWM amplifier's voltage resolution V_max/2^(bits−1) (V)."""
    return v_max / 2.0 ** (bits - 1)


def pwm_levels(volt: NDArray[np.float64], step: float | NDArray[np.float64]) -> NDArray:
    """The voltage the PWM amplifier applies: `volt` (V) at its nearest level, a whole
    number of `step`s (`voltage_step`; a column of one step per row of a batch)."""
    return np.round(volt / step) * step
