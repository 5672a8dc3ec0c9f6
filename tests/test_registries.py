"""Every entry of every registry, by name: a new entry is tested without writing a test.

As dm_control's domains test runs over every task: each built-in controller
(`bench.registry.BUILTIN`), plant (`simulation.PLANTS`), trajectory
(`physics.trajectories.TRAJECTORIES`) and study (`experiments.studies.STUDIES`, what
`maryland-bench study NAME` runs) is built from its name and given a short, cheap run or
check. What each registry already has elsewhere is not repeated here: the finite-difference
check of every trajectory's derivatives is test_trajectories.py's, and so is the smooth
trajectories' start at rest.
"""

import inspect
import json
import math
import re

import numpy as np
import pytest

from maryland_mj import Params, cli, simulate
from maryland_mj.bench.metrics import compute_metrics
from maryland_mj.bench.registry import (
    BUILTIN,
    build_controller,
    format_spec,
    parse_spec,
    target_class,
)
from maryland_mj.bench.runs import RunConfig, execute
from maryland_mj.controllers import Controller
from maryland_mj.experiments.studies import STUDIES
from maryland_mj.experiments.sweep import validate_cases
from maryland_mj.physics.trajectories import (
    TRAJECTORIES,
    check_reachable,
    get_trajectory,
    joint_reference,
)
from maryland_mj.simulation import DEFAULT_CONTROL_PERIOD, PLANTS, sample_times

SHORT = 0.1
"""Length of every run here (s): 100 control periods."""

V_MAX = Params().motor.v_max


def _numbers(value):
    """Every number in a nested structure of dicts, lists and tuples (None left out)."""
    if isinstance(value, dict):
        for item in value.values():
            yield from _numbers(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _numbers(item)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        yield value


def _settings(controller: Controller) -> dict:
    """What a result file records of a controller (`describe`), its class and name aside."""
    return {k: v for k, v in controller.describe().items() if k not in ("class", "name")}


# -------------------------------------------------------------------- built-in controllers


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_builtin_controller_builds_fresh_from_its_name(name):
    controller = build_controller(name)
    assert isinstance(controller, Controller)
    # The class whose constructor types the spec's keywords is the class built.
    assert type(controller) is target_class(BUILTIN[name])
    assert controller.name
    assert build_controller(name) is not controller  # no state shared between runs


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_builtin_controller_round_trips_its_spec(name):
    """The settings a result file records (`describe`), given back as a spec, rebuild a
    controller that records the same and gives the same voltages, bit for bit."""
    controller = build_controller(name)
    settings = _settings(controller)
    spec = format_spec(name, settings)
    assert parse_spec(spec) == (name, settings)
    again = build_controller(spec)
    assert type(again) is type(controller)
    assert _settings(again) == settings
    ours, theirs = (simulate(c, duration=0.05).voltage for c in (controller, again))
    np.testing.assert_array_equal(theirs, ours)


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_builtin_controller_runs_a_short_closed_loop(name):
    """On the default plant and trajectory: finite voltages within ±V_max, finite metrics,
    and the same run again from the same instance (`reset` clears every memory)."""
    controller = build_controller(name)
    result = simulate(controller, duration=SHORT)
    assert result.voltage.shape == (round(SHORT / DEFAULT_CONTROL_PERIOD) + 1, 3)
    assert np.isfinite(result.voltage).all()
    assert np.abs(result.voltage).max() <= V_MAX
    assert np.isfinite(result.theta).all() and np.isfinite(result.current).all()
    metrics = compute_metrics(result)
    numbers = list(_numbers(metrics))
    assert numbers and all(math.isfinite(x) for x in numbers)
    assert result.controller_config == controller.describe()
    again = simulate(controller, duration=SHORT)
    np.testing.assert_array_equal(again.voltage, result.voltage)


# ----------------------------------------------------------------------------------- plants


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_every_plant_holds_the_home_pose_under_the_model_based_reference(plant):
    """The stiff PID plus the oracle's feed-forward holds the pose from the first period
    (about 4 mrad of sag in 0.1 s on either plant; 20 mrad without the feed-forward)."""
    assert isinstance(PLANTS[plant], str) and PLANTS[plant]  # its line of --help
    config = RunConfig.of("model_based", "hold", plant=plant, duration=SHORT)
    config.validate()
    record = execute(config)
    assert record.status == "ok", record.reason
    result = record.result
    assert result.plant == plant
    for series in (result.theta, result.omega, result.voltage, result.current, result.torque):
        assert series.shape == (round(SHORT / config.settings.control_period) + 1, 3)
        assert np.isfinite(series).all()
    assert np.abs(result.theta - result.theta_des).max() < 1e-2  # rad: it holds
    numbers = list(_numbers(record.to_json()["metrics"]))
    assert numbers and all(math.isfinite(x) for x in numbers)


# ----------------------------------------------------------------------------- trajectories


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_every_trajectory_is_built_by_its_name_and_describes_itself(name):
    trajectory = get_trajectory(name)
    assert isinstance(trajectory, TRAJECTORIES[name])
    assert trajectory.name == name  # runs and result files are named after it
    described = json.loads(json.dumps(trajectory.describe()))
    assert described["name"] == name
    duration = described["duration"]
    assert math.isfinite(duration) and duration > 0
    switches = described["switch_times"]
    assert switches == sorted(set(switches))
    assert all(0 < s < duration for s in switches)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_every_trajectory_is_finite_and_inside_the_workspace_over_its_run(name):
    """At every control instant of its whole run: p, ṗ, p̈ finite, the platform reachable
    (`check_reachable`), and finite joint references θ_d, θ̇_d, θ̈_d."""
    trajectory = get_trajectory(name)
    t = sample_times(trajectory.duration, DEFAULT_CONTROL_PERIOD)
    assert t[-1] == pytest.approx(trajectory.duration)
    for values in trajectory(t):
        assert values.shape == (t.size, 3)
        assert np.isfinite(values).all()
    check_reachable(trajectory, t, Params())
    for values in joint_reference(trajectory, t, Params()):
        assert values.shape == (t.size, 3)
        assert np.isfinite(values).all()


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_every_trajectory_starts_the_plant_at_rest_at_its_first_pose(name):
    """docs/model.md §7: the initial state is at rest at p(0)."""
    p0 = get_trajectory(name)(0.0)[0][0]
    result = simulate(build_controller("stiff_pid"), name, duration=0.05)
    np.testing.assert_allclose(result.platform_des[0], p0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.platform[0], p0, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(result.omega[0], 0.0)
    assert np.isfinite(result.voltage).all()


# ---------------------------------------------------------------------------------- studies


def _short(make):
    """The study as `maryland-bench study NAME --duration D` builds it, D the shortest run
    in which every case's disturbances act: (the full study, the short one, D)."""
    full = make()
    times = [d["time"] for c in full.cases for d in c.config.settings.disturbances]
    duration = max([SHORT, *(time + SHORT for time in times)])
    return full, make(duration=duration), duration


@pytest.mark.parametrize("name", list(STUDIES))
def test_every_study_is_well_formed(name):
    make = STUDIES[name]
    study = make()
    assert study.name == name  # its folder: `study NAME` writes to OUT/NAME
    assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", study.name)
    assert study.description and study.description == study.description.strip()
    assert "\n" not in study.description  # printed as one line
    assert study.cases
    keys = [tuple(case.labels) for case in study.cases]
    assert len(set(keys)) == 1 and study.factor in keys[0]  # one set of labels, the factor's
    names = [case.config.name for case in study.cases]
    assert len(set(names)) == len(names)
    assert len({case.key for case in study.cases}) == len(names)  # no run computed twice
    for spec in {case.config.controller for case in study.cases}:
        build_controller(spec)
    for trajectory in {case.config.trajectory for case in study.cases}:
        get_trajectory(trajectory)
    # The command line offers it, with the options its factory takes.
    args = cli.build_parser().parse_args(["study", name])
    assert args.name == name
    assert "duration" in inspect.signature(make).parameters


@pytest.mark.parametrize("name", list(STUDIES))
def test_every_study_is_valid_at_a_short_duration_and_its_first_case_runs(name):
    """`--duration` shortens every case and keeps them; the cases are valid (checked as
    `run_study` checks them); the first one runs, and its summary row has every column
    and panel the study's table and plot name."""
    full, study, duration = _short(STUDIES[name])
    assert [c.labels for c in study.cases] == [c.labels for c in full.cases]
    assert {c.config.settings.duration for c in study.cases} == {duration}
    validate_cases(study.cases)
    case = study.cases[0]
    record = execute(case.config)
    assert record.status == "ok", record.reason
    rows = study.rows([{**record.to_json(), "labels": case.labels}])
    (row,) = rows
    for column in (*study.columns, *(column for column, _ in study.panels)):
        assert column in row, column
    assert case.labels[study.factor] == row[study.factor]
    assert isinstance(study.table(rows), str)
    if "controllers" in inspect.signature(STUDIES[name]).parameters:  # --controllers
        mine = STUDIES[name](duration=duration, controllers=["stiff_pid"])
        assert {c.config.controller for c in mine.cases} == {"stiff_pid"}
