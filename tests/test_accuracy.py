"""The default physics is converged: the baseline's runs meet the accuracy criterion.

A future change of the default (integrator, step, the loop closures' softness) that
costs accuracy fails here, not in a reviewer's rerun. The runs are the baseline's
(benchmarks/baseline.json) and the committed tunings' stiffest loops, shortened so that
the whole file stays within CI's time; each paper run reaches past its first jump (5 s).
"""

import pytest

from maryland_mj.bench import accuracy
from maryland_mj.bench.baseline import baseline_runs
from maryland_mj.bench.runs import RunConfig, execute
from maryland_mj.physics.model import DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP, default_physics
from maryland_mj.physics.sensors import quantises

SHORT = {"paper": 5.2, "helix": 2.0, "minjerk": 2.5}


def _shortened(config: RunConfig) -> RunConfig:
    settings = config.to_dict()
    if config.trajectory in SHORT:
        settings["duration"] = SHORT[config.trajectory]
    return RunConfig.from_dict(settings)


def _at_default(config: RunConfig) -> bool:
    """A run of the baseline made at the python motor's default setting (the native motor
    refuses RK4 and keeps a first-order setting of its own: docs/accuracy.md)."""
    return config.settings.motor == "python" and (
        config.settings.integrator,
        config.settings.dt,
    ) == default_physics("python")


def _at(config: RunConfig, refinement: int) -> RunConfig:
    """The same run under RK4 at 1/refinement of its step."""
    return RunConfig.from_dict(
        {**config.to_dict(), "integrator": "RK4", "dt": config.settings.dt / refinement}
    )


BASELINE = [_shortened(c) for c in baseline_runs() if _at_default(c)]
QUANTISED = [c for c in BASELINE if quantises(c.settings.sensors)]
CASES = [
    *(c for c in BASELINE if not quantises(c.settings.sensors)),
    *(
        RunConfig.of(f"tuned_{c}_position", trajectory="minjerk", duration=SHORT["minjerk"])
        for c in ("pid", "fopid")
    ),
]


def test_the_default_is_rk4_at_one_step_per_control_period():
    assert (DEFAULT_INTEGRATOR, DEFAULT_TIMESTEP) == ("RK4", 0.001)
    config = RunConfig.of("pid")
    assert (config.settings.integrator, config.settings.dt, config.settings.control_period) == (
        "RK4",
        0.001,
        0.001,
    )


@pytest.mark.parametrize("config", CASES, ids=lambda c: c.name)
def test_the_default_setting_meets_the_criterion(config):
    run, ref = execute(config), execute(_at(config, accuracy.REFERENCE_REFINEMENT))
    assert run.status == ref.status == "ok", (run.reason, ref.reason)
    assert accuracy.accuracy_problems(run.metrics, ref.metrics) == []


@pytest.mark.parametrize("config", QUANTISED, ids=lambda c: c.name)
def test_a_quantised_rig_is_converged_to_its_level_flips(config):
    """Through an encoder and a PWM amplifier a finer step moves samples across levels:
    the run is converged to `QUANTISED_RTOL` (5.2e-3 measured at 1 ms), not to `RTOL`."""
    run, ref = execute(config), execute(_at(config, accuracy.REFERENCE_REFINEMENT))
    assert accuracy.accuracy_problems(run.metrics, ref.metrics, rtol=accuracy.QUANTISED_RTOL) == []


def test_the_criterion_sees_the_old_defaults_error():
    """implicitfast at 0.5 ms (the default before) misses it by far: the test can fail."""
    config = RunConfig.of("tuned_fopid_position", trajectory="minjerk", duration=SHORT["minjerk"])
    old = RunConfig.from_dict({**config.to_dict(), "integrator": "implicitfast", "dt": 0.0005})
    ref = _at(config, accuracy.REFERENCE_REFINEMENT)
    problems = accuracy.accuracy_problems(execute(old).metrics, execute(ref).metrics)
    assert any(p.startswith("sse_torque off by") for p in problems)
