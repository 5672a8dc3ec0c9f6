"""Disturbances a real rig meets during a run: load torques, pushes on the platform, payload.

A disturbance is a plain table (JSON/TOML-ready), e.g.

    {"kind": "motor_torque", "shape": "step", "time": 2.0, "value": [0.1, 0.0, 0.0]}
    {"kind": "platform_force", "shape": "impulse", "time": 3.0, "value": [0.0, 0.0, 0.5]}
    {"kind": "payload", "shape": "step", "time": 1.0, "value": 0.1}

Kinds (`KINDS`) and their units:

- "motor_torque": a load torque on each motor shaft (N·m per motor, three values, in
  the direction of positive θ), through MuJoCo's ``qfrc_applied`` on the input joints;
  shapes "step", "impulse" (N·m·s per motor) and "noise" (band-limited white noise of
  standard deviation ``value`` N·m per motor, low-pass ``band`` Hz, seeded by ``seed``);
- "platform_force": a force on the platform's centre of mass in the world frame (N, or
  N·s for an impulse; three values), through ``xfrc_applied``; shapes "step", "impulse";
- "payload": a mass added to the platform (kg, one number; negative removes mass, the
  platform keeps a positive mass), its inertia scaled with it; shape "step".

Timing: disturbances act in whole control periods (a zero-order hold at Tc, as the
voltage is held). One starts in the first control period whose instant t_k = k·Tc is at
or after ``time`` and, for a step or noise, lasts ``duration`` s (default: to the end of
the run); an impulse J is the force J/Tc held for that one period, so its integral is J
exactly. ``time`` must lie inside the run (0 ≤ time < duration of the run).

`check_disturbances` validates a list and returns it normalised; `schedule` turns it
into per-period arrays for a run. Pure NumPy/SciPy: the plants apply the arrays.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DISTURBANCE_KEYS",
    "KINDS",
    "DisturbanceSchedule",
    "check_disturbances",
    "check_payload",
    "noise_bytes",
    "schedule",
]

KINDS = {
    "motor_torque": ("step", "impulse", "noise"),
    "platform_force": ("step", "impulse"),
    "payload": ("step",),
}
"""Disturbance kinds and the shapes each may take."""

DISTURBANCE_KEYS = {
    "kind": "one of KINDS",
    "shape": "step, impulse or noise (see KINDS)",
    "time": "start (s), inside the run",
    "value": "N·m per motor (3), N or N·s on the platform (3), kg of payload (1)",
    "duration": "how long a step or noise lasts (s); default to the end of the run",
    "band": "cut-off of the noise's low-pass filter (Hz); noise only",
    "seed": "seed of the noise generator (whole number); noise only",
}
"""Keys of one disturbance table."""

_NOISE_ORDER = 2  # Butterworth low-pass order of the band-limited noise


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ValueError(f"{where}: {key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where}: {key} must be finite, got {value!r}")
    return float(value)


def _check_one(i: int, item: Any, run_duration: float | None) -> dict[str, Any]:
    where = f"disturbance {i + 1}"
    if not isinstance(item, Mapping):
        raise ValueError(f"{where} must be a table of {', '.join(DISTURBANCE_KEYS)}, got {item!r}")
    unknown = sorted(set(item) - set(DISTURBANCE_KEYS))
    if unknown:
        raise ValueError(
            f"{where}: unknown disturbance key(s) {unknown}; known: {sorted(DISTURBANCE_KEYS)}"
        )
    for key in ("kind", "shape", "time", "value"):
        if key not in item:
            raise ValueError(f"{where}: missing disturbance key {key!r}")
    kind, shape = item["kind"], item["shape"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"{where}: unknown disturbance kind {kind!r}; choose one of {list(KINDS)}")
    if not isinstance(shape, str) or shape not in KINDS[kind]:
        raise ValueError(
            f"{where}: a {kind} disturbance has no shape {shape!r}; choose one of {KINDS[kind]}"
        )
    time = _number(where, "time", item["time"])
    if time < 0 or (run_duration is not None and time >= run_duration):
        span = "[0, ∞)" if run_duration is None else f"[0, {run_duration:g}) s"
        raise ValueError(f"{where}: time {time:g} s is outside the run {span}")
    out: dict[str, Any] = {"kind": kind, "shape": shape, "time": time}
    value = item["value"]
    if kind == "payload":
        if isinstance(value, list | tuple) and len(value) == 1:
            value = value[0]
        out["value"] = _number(where, "value", value)
    else:
        if not isinstance(value, list | tuple | np.ndarray) or len(value) != 3:
            raise ValueError(
                f"{where}: value of a {kind} disturbance must be 3 numbers, got {value!r}"
            )
        out["value"] = [_number(where, "value", v) for v in value]
        if shape == "noise" and min(out["value"]) < 0:
            raise ValueError(f"{where}: noise value (a standard deviation) must be >= 0")
    if "duration" in item:
        if shape == "impulse":
            raise ValueError(f"{where}: an impulse has no duration (it lasts one control period)")
        length = _number(where, "duration", item["duration"])
        if length <= 0:
            raise ValueError(f"{where}: duration must be > 0 s, got {length!r}")
        out["duration"] = length
    for key in ("band", "seed"):
        if key in item and shape != "noise":
            raise ValueError(f"{where}: {key} applies to noise only, not to a {shape}")
    if shape == "noise":
        if "band" not in item:
            raise ValueError(f"{where}: noise needs a band (Hz)")
        band = _number(where, "band", item["band"])
        if band <= 0:
            raise ValueError(f"{where}: band must be > 0 Hz, got {band!r}")
        out["band"] = band
        seed = item.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{where}: seed must be a whole number >= 0, got {seed!r}")
        out["seed"] = seed
    return out


def check_disturbances(
    disturbances: Sequence[Mapping[str, Any]] | None,
    duration: float | None = None,
    *,
    plant: str = "mujoco",
    control_period: float | None = None,
) -> tuple[dict[str, Any], ...]:
    """Validate disturbances and return them normalised (floats, defaults filled).

    Parameters
    ----------
    disturbances : sequence of mappings, optional
        Tables with `DISTURBANCE_KEYS` (module docstring); None or empty: none.
    duration : float, optional
        Run length (s): every ``time`` must lie in [0, duration).
    plant : str
        The plant: "decoupled" has no platform and no payload, only "motor_torque".
    control_period : float, optional
        Tc (s): a noise band must lie below the Nyquist frequency 1/(2 Tc).

    Returns
    -------
    tuple of dict

    Raises
    ------
    ValueError
        The first bad entry, named by its position and key.
    """
    if disturbances is None:
        return ()
    if isinstance(disturbances, Mapping | str) or not isinstance(disturbances, Sequence):
        raise ValueError(f"disturbances must be a list of tables, got {disturbances!r}")
    out = tuple(_check_one(i, item, duration) for i, item in enumerate(disturbances))
    for i, item in enumerate(out):
        if plant == "decoupled" and item["kind"] != "motor_torque":
            raise ValueError(
                f"disturbance {i + 1}: the decoupled plant has no platform; it takes only "
                f"motor_torque disturbances, not {item['kind']}"
            )
        if duration is not None and control_period is not None:
            _check_applied(i, item, duration, control_period)
        if control_period is not None and item.get("band", 0.0) >= 0.5 / control_period:
            raise ValueError(
                f"disturbance {i + 1}: band {item['band']:g} Hz must be below the Nyquist "
                f"frequency {0.5 / control_period:g} Hz of the control period"
            )
    return out


def _check_applied(i: int, item: Mapping[str, Any], duration: float, control_period: float):
    """Refuse a disturbance that would start after the run's last control period starts:
    it would be accepted and never applied (`schedule` acts in whole periods)."""
    periods = math.floor(duration / control_period + 1e-9)
    first = math.ceil(item["time"] / control_period - 1e-9)
    if first >= periods:
        raise ValueError(
            f"disturbance {i + 1}: time {item['time']:g} s falls after the start of the run's "
            f"last control period ({(periods - 1) * control_period:g} s): it would never act"
        )


def noise_bytes(disturbances: Sequence[Mapping[str, Any]], control_period: float) -> float:
    """Memory the band-limited noises of checked disturbances take to generate (bytes).

    The filter's white-noise gain is measured on an impulse response ten time constants
    long, 10/(band·Tc) samples: a tiny band needs a long one (`_band_noise`).
    """
    samples = sum(
        10.0 / (item["band"] * control_period) + 1
        for item in disturbances
        if item.get("shape") == "noise"
    )
    return samples * 8 * _NOISE_COPIES


_NOISE_COPIES = 4  # the impulse, its filtered copy, its square, the filter's state


def check_payload(disturbances: Sequence[Mapping[str, Any]], platform_mass: float) -> None:
    """Refuse payload steps that would leave the platform without a positive mass.

    Parameters
    ----------
    disturbances : sequence of mappings
        Checked disturbances (`check_disturbances`); payload steps add up in time order.
    platform_mass : float
        The platform body's mass before any step (kg).

    Raises
    ------
    ValueError
        The first payload step at which the mass would be ≤ 0, named by its position.
    """
    steps = sorted(
        (d["time"], i, d["value"]) for i, d in enumerate(disturbances, 1) if d["kind"] == "payload"
    )
    added = 0.0
    for _, i, mass in steps:
        added += mass
        if platform_mass + added <= 0:
            raise ValueError(
                f"disturbance {i}: payload {mass:g} kg leaves the platform "
                f"({platform_mass + added - mass:g} kg before it, {platform_mass + added:g} kg "
                "after) "
                "without a positive mass"
            )


@dataclass(frozen=True)
class DisturbanceSchedule:
    """What the disturbances do in each control period k (held for the period)."""

    motor_torque: NDArray[np.float64]
    """Load torque on the motors (N·m), shape (periods, 3)."""
    platform_force: NDArray[np.float64]
    """Force on the platform, world frame (N), shape (periods, 3)."""
    payload: dict[int, float]
    """Period index → platform mass added from then on (kg, cumulative)."""
    start: tuple[int, ...]
    """Per disturbance, the sample index where it starts."""

    @property
    def active(self) -> NDArray[np.bool_]:
        """Periods where a torque or force acts, shape (periods,)."""
        return (self.motor_torque != 0).any(axis=1) | (self.platform_force != 0).any(axis=1)


def _band_noise(item: Mapping[str, Any], n: int, control_period: float) -> NDArray:
    """n samples (n, 3) of white noise low-passed at `band` Hz, standard deviation `value`."""
    rng = np.random.default_rng(item["seed"])
    from scipy import signal  # loaded when a noise band is first drawn (2 s at start-up)

    sos = signal.butter(_NOISE_ORDER, item["band"], fs=1.0 / control_period, output="sos")
    white = rng.standard_normal((n, 3))
    # Scale by the filter's white-noise gain (the root of its impulse response's energy),
    # so the stationary standard deviation is the one asked for.
    impulse = np.zeros(max(n, 10 * round(1.0 / (item["band"] * control_period)) + 1))
    impulse[0] = 1.0
    gain = math.sqrt(float(np.sum(signal.sosfilt(sos, impulse) ** 2)))
    return signal.sosfilt(sos, white, axis=0) / gain * np.asarray(item["value"])


def schedule(
    disturbances: Sequence[Mapping[str, Any]], t: NDArray[np.float64], control_period: float
) -> DisturbanceSchedule:
    """Per-period arrays of checked disturbances (`check_disturbances`) on the samples t (s)."""
    periods = max(t.size - 1, 0)
    torque, force = np.zeros((periods, 3)), np.zeros((periods, 3))
    tol = 1e-9 * control_period
    starts = tuple(int(np.searchsorted(t, d["time"] - tol)) for d in disturbances)
    masses = []
    for item, k0 in zip(disturbances, starts, strict=True):
        if k0 >= periods:
            continue
        if item["kind"] == "payload":
            masses.append((k0, item["value"]))
            continue
        if item["shape"] == "impulse":
            window = slice(k0, k0 + 1)
        else:
            end = item["time"] + item.get("duration", math.inf)
            k1 = int(np.searchsorted(t, end - tol)) if math.isfinite(end) else periods
            window = slice(k0, max(min(k1, periods), k0 + 1))
        target = torque if item["kind"] == "motor_torque" else force
        if item["shape"] == "impulse":
            target[window] += np.asarray(item["value"]) / control_period
        elif item["shape"] == "step":
            target[window] += np.asarray(item["value"])
        else:
            target[window] += _band_noise(item, window.stop - window.start, control_period)
    payload: dict[int, float] = {}
    added = 0.0
    for k0, mass in sorted(masses):  # cumulative, in time order
        added += mass
        payload[k0] = added
    return DisturbanceSchedule(torque, force, payload, starts)
