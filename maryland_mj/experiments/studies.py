"""Robustness studies: case lists, a summary table and a plot each.

Built-in studies (`maryland-bench study NAME`), all on the paper trajectory and the
coupled MuJoCo plant:

- payload: platform mass 0.5×…3× nominal; the paper's and the tuned PID/FOPID. The
  paper's design promises iso-damping: overshoot after the switches insensitive to the
  payload.
- noise: seeded Gaussian noise on the measured angle (σ_θ) and speed (σ_ω = 10 σ_θ/s).
- mismatch: ±20 % on Ra, Kt, Bm and on all masses in the plant; the controllers (and
  the feed-forward of the model-based reference) keep the nominal design.
- sampling: controller period 0.5…5 ms, and the fractional approximation (Oustaloup order
  and band, refined Oustaloup, Grünwald–Letnikov memory) — effect on metrics and run time.
- convergence (`convergence`): every preset on every trajectory at candidate physics
  settings against RK4 at 1/8 of the default step: the accuracy criterion and the cost.
- disturbance: holding the home pose (the `hold` trajectory, 8 s), one disturbance at
  t = 5 s per case — a step load torque on motor 1, an impulse on the platform, a payload
  step — with the paper's and the tuned PID/FOPID: peak deviation, recovery time, IAE,
  ITAE, energy and peak current.
- friction: Coulomb friction 0 to 0.05 N·m at the motor shafts, the paper trajectory,
  with the paper's and the tuned PID/FOPID.
- sensors: the paper trajectory seen through a real rig's sensors, one imperfection at a
  time — encoder resolution (speed by backward difference), measurement delay, an 8-bit
  PWM amplifier — with the paper's and the tuned PID/FOPID.

A user's own grid (`maryland-bench sweep FILE`) is read by `sweep_file`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

from ..bench.registry import format_spec
from ..bench.runs import RunConfig
from ..physics.params import Params
from .convergence import ConvergenceStudy, convergence_study
from .study import PAPER_AND_TUNED, TUNED, Study
from .sweep import Case

__all__ = [
    "STUDIES",
    "ConvergenceStudy",
    "Study",
]


def payload_study(duration: float | None = None) -> Study:
    nominal = Params()
    cases = []
    for factor in (0.5, 1.0, 1.5, 2.0, 3.0):
        params = nominal.replace(m_p=nominal.m_p * factor).to_dict()
        for ctrl in PAPER_AND_TUNED:
            config = RunConfig.of(
                ctrl, params=params, duration=duration, name=f"payload{factor:g}x_{ctrl}"
            )
            cases.append(Case(config, {"payload": f"{factor:g}x", "controller": ctrl}))
    return Study(
        "payload", "platform mass 0.5x to 3x nominal (iso-damping claim)", cases, "payload"
    )


def noise_study(duration: float | None = None) -> Study:
    cases = []
    for sigma in (0.0, 1e-4, 5e-4, 2e-3):
        noise = {"theta": sigma, "omega": 10.0 * sigma, "seed": 0} if sigma else None
        for ctrl in TUNED:
            config = RunConfig.of(
                ctrl, noise=noise, duration=duration, name=f"noise{sigma:g}_{ctrl}"
            )
            cases.append(Case(config, {"noise_theta_rad": sigma, "controller": ctrl}))
    return Study(
        "noise",
        "seeded measurement noise, sigma_theta (rad), sigma_omega = 10 x",
        cases,
        "noise_theta_rad",
    )


def mismatch_study(duration: float | None = None) -> Study:
    nominal = Params()
    variants: list[tuple[str, Params]] = [("nominal", nominal)]
    for sign, label in ((-1, "-20%"), (1, "+20%")):
        f = 1.0 + 0.2 * sign
        m = nominal.motor
        variants += [
            (f"Ra {label}", nominal.replace(motor={"ra": m.ra * f})),
            (f"Kt {label}", nominal.replace(motor={"kt": m.kt * f})),
            (f"Bm {label}", nominal.replace(motor={"bm": m.bm * f})),
            (
                f"masses {label}",
                nominal.replace(m_a=nominal.m_a * f, m_b=nominal.m_b * f, m_p=nominal.m_p * f),
            ),
        ]
    cases = []
    for label, plant in variants:
        for ctrl in ("tuned_pid_position", "tuned_fopid_position", "model_based"):
            config = RunConfig.of(
                ctrl,
                params=plant.to_dict(),
                nominal_params=nominal.to_dict(),
                duration=duration,
                name=f"mismatch_{label.replace(' ', '').replace('%', 'pc')}_{ctrl}",
            )
            cases.append(Case(config, {"plant": label, "controller": ctrl}))
    return Study(
        "mismatch", "plant +-20% on Ra, Kt, Bm, masses; controllers as designed", cases, "plant"
    )


def sampling_study(duration: float | None = None) -> Study:
    cases = []
    for period in (0.0005, 0.001, 0.002, 0.005):
        for ctrl in ("tuned_pid_position", "tuned_fopid_position"):
            config = RunConfig.of(
                ctrl,
                control_period=period,
                duration=duration,
                name=f"period{period * 1000:g}ms_{ctrl}",
            )
            cases.append(Case(config, {"variant": f"Tc {period * 1000:g} ms", "controller": ctrl}))
    tuned = "tuned_fopid_position"  # the committed tuning, with each approximation below
    approximations = [
        ("Oustaloup n=3", {"method": "oustaloup", "n": 3}),
        ("Oustaloup n=5", {"method": "oustaloup", "n": 5}),
        ("Oustaloup n=11", {"method": "oustaloup", "n": 11}),
        ("Oustaloup n=21", {"method": "oustaloup", "n": 21}),
        ("band 1e-3..1e2", {"method": "oustaloup", "wb": 0.001, "wh": 100.0}),
        ("band 1e-1..1e3", {"method": "oustaloup", "wb": 0.1, "wh": 1000.0}),
        ("refined n=11", {"method": "refined", "n": 11}),
        ("GL L=100", {"method": "gl", "memory": 100}),
        ("GL L=1000", {"method": "gl", "memory": 1000}),
        ("GL L=5000", {"method": "gl", "memory": 5000}),
    ]
    for label, extra in approximations:
        slug = label.replace(" ", "").replace("=", "").replace(".", "")
        controller = format_spec(tuned, extra)
        config = RunConfig.of(controller, duration=duration, name=f"approx_{slug}")
        cases.append(Case(config, {"variant": label, "controller": tuned}))
    return Study("sampling", "controller period and fractional approximation", cases, "variant")


DISTURBANCE_TIME = 5.0
"""When the disturbance study's disturbance strikes (s): the tuned loops' start-up
transient (gravity taken up by the integrators) has died down to < 0.2 mrad by then."""

DISTURBANCES = {
    "load step 0.2 N·m": {
        "kind": "motor_torque",
        "shape": "step",
        "time": DISTURBANCE_TIME,
        "value": [0.2, 0.0, 0.0],
    },
    "impulse 0.1 N·s": {
        "kind": "platform_force",
        "shape": "impulse",
        "time": DISTURBANCE_TIME,
        "value": [0.1, 0.0, -0.1],
    },
    "payload +0.2 kg": {
        "kind": "payload",
        "shape": "step",
        "time": DISTURBANCE_TIME,
        "value": 0.2,
    },
}
"""The disturbance study's cases: 40 % of the holding torque on motor 1 (0.50 N·m each);
a push sideways and down on the platform; the platform mass doubled."""

DISTURBANCE_COLUMNS = (
    "disturbance_peak_deviation_rad",
    "disturbance_recovery_s",
    "disturbance_iae_rad_s",
    "iae_angle",
    "itae_angle",
    "electrical_energy_j",
    "peak_current_a",
)

DISTURBANCE_PANELS = (
    ("disturbance_peak_deviation_rad", "peak angle deviation (rad)"),
    ("disturbance_recovery_s", "recovery time (s)"),
    ("disturbance_iae_rad_s", "Σ IAE of the deviation (rad·s)"),
)
"""The plot panels of a study or sweep with disturbances."""


_TRACKING_COLUMNS = (
    *("mse_torque", "mse_angle", "iae_angle", "max_overshoot_deg"),
    "voltage_saturation_fraction",
)
"""The table columns of the studies on the paper trajectory that vary the rig."""


def _level_cases(
    study: str,
    factor: str,
    levels: dict[Any, dict[str, Any]],
    controllers: tuple[str, ...] = PAPER_AND_TUNED,
    duration: float | None = None,
) -> list[Case]:
    """A case per level and controller: RunConfig.of(controller, **levels[level]), labelled
    {factor: level, "controller": controller}, named after the study, level and controller."""
    cases = []
    for level, settings in levels.items():
        slug = re.sub(r"[^A-Za-z0-9.+-]", "", f"{level:g}" if isinstance(level, float) else level)
        for ctrl in controllers:
            name = f"{study}_{slug}_{ctrl}"
            config = RunConfig.of(ctrl, duration=duration, name=name, **settings)
            cases.append(Case(config, {factor: level, "controller": ctrl}))
    return cases


FRICTION_LEVELS = (0.0, 0.005, 0.02, 0.05)
"""Coulomb friction torques of the friction study at each motor shaft (N·m): up to 10 % of
the 0.5 N·m each motor holds the platform with."""


def friction_study(duration: float | None = None) -> Study:
    nominal = Params()
    levels = {
        level: {"params": nominal.replace(motor={"friction": level}).to_dict()}
        for level in FRICTION_LEVELS
    }
    return Study(
        "friction",
        "Coulomb friction at the motor shafts (N·m), paper trajectory",
        _level_cases("friction", "friction_nm", levels, duration=duration),
        "friction_nm",
        columns=_TRACKING_COLUMNS,
    )


def disturbance_study(duration: float | None = None) -> Study:
    duration = DISTURBANCE_TIME + 3.0 if duration is None else duration
    levels = {
        label: {"trajectory": "hold", "disturbances": [item], "deviation_from": "undisturbed"}
        for label, item in DISTURBANCES.items()
    }
    return Study(
        "disturbance",
        f"holding home, one disturbance at t = {DISTURBANCE_TIME:g} s",
        _level_cases("disturbance", "disturbance", levels, duration=duration),
        "disturbance",
        columns=DISTURBANCE_COLUMNS,
        panels=DISTURBANCE_PANELS,
    )


SENSOR_CASES = {
    "ideal": None,
    "encoder 4096": {"encoder_counts": 4096},
    "encoder 1024": {"encoder_counts": 1024},
    "encoder 512": {"encoder_counts": 512},
    "delay 1 ms": {"delay": 0.001},
    "delay 2 ms": {"delay": 0.002},
    "delay 5 ms": {"delay": 0.005},
    "PWM 8 bit": {"pwm_bits": 8},
}
"""The sensors study's rigs (counts per revolution, delay in s, amplifier bits)."""


def sensors_study(duration: float | None = None) -> Study:
    levels = {label: {"sensors": sensors} for label, sensors in SENSOR_CASES.items()}
    return Study(
        "sensors",
        "encoder resolution (speed by difference), measurement delay, PWM levels",
        _level_cases("sensors", "sensors", levels, duration=duration),
        "sensors",
        columns=_TRACKING_COLUMNS,
    )


STUDIES: dict[str, Callable[..., Study]] = {
    "payload": payload_study,
    "noise": noise_study,
    "mismatch": mismatch_study,
    "sampling": sampling_study,
    "convergence": convergence_study,
    "disturbance": disturbance_study,
    "friction": friction_study,
    "sensors": sensors_study,
}

# ------------------------------------------------------------------------------ reports
