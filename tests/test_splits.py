"""The training and validation splits: disjoint from the test suite, what the objective reads."""

import json

import numpy as np
import pytest

from maryland_mj import cli
from maryland_mj.bench.score import score_suite
from maryland_mj.bench.suite import SPLITS, available_suites, load_suite
from maryland_mj.experiments import tuning
from maryland_mj.experiments.tuning.objective import SuiteCost, split_cost
from maryland_mj.experiments.tuning.search import _choose
from maryland_mj.physics.trajectories import MinimumJerk, get_trajectory

TEST_SUITES = [
    n for n in available_suites() if load_suite(n, check_reachable=False).split == "test"
]
TUNING_SPLITS = (tuning.TRAIN_SPLIT, tuning.VALIDATION_SPLIT)


def _trajectories(suite_name: str) -> list:
    return [
        get_trajectory(t)
        for t in dict.fromkeys(
            t.trajectory for t in load_suite(suite_name, check_reachable=False).tasks
        )
    ]


def _leaks(candidate, test) -> bool:
    """Whether a trajectory is a test trajectory: a waypoint in common (home aside), or
    the same sampled path."""
    home = np.asarray(candidate(0.0)[0][0])
    if isinstance(candidate, MinimumJerk) and isinstance(test, MinimumJerk):
        ours = [np.asarray(w) for w in candidate.waypoints if not np.allclose(w, home)]
        theirs = [np.asarray(w) for w in test.waypoints]
        if any(np.allclose(a, b, atol=1e-9) for a in ours for b in theirs):
            return True
    t = np.linspace(0.0, min(candidate.duration, test.duration), 301)[1:]
    return bool(np.allclose(candidate(t)[0], test(t)[0], atol=1e-6))


def test_the_shipped_suites_name_their_split():
    splits = {n: load_suite(n, check_reachable=False).split for n in available_suites()}
    assert splits[tuning.TRAIN_SPLIT] == "train"
    assert splits[tuning.VALIDATION_SPLIT] == "validation"
    assert splits["maryland-v1"] == "test" and set(splits.values()) <= set(SPLITS)
    for name in TUNING_SPLITS:  # frozen: every task has its reference's error
        suite = load_suite(name)
        assert set(suite.reference_rms_mm) == {t.name for t in suite.tasks}


@pytest.mark.parametrize("split", TUNING_SPLITS)
@pytest.mark.parametrize("test_suite", TEST_SUITES)
def test_no_tuning_task_is_a_test_task(split, test_suite):
    """By waypoints and sampled paths, not by name."""
    tests = _trajectories(test_suite)
    for trajectory in _trajectories(split):
        assert not any(_leaks(trajectory, t) for t in tests), trajectory.name
    # and the check sees a leak: a test trajectory under another name
    leak = MinimumJerk(waypoints=tests[-1].waypoints, name="renamed")
    assert _leaks(leak, tests[-1])


def test_the_training_split_differs_from_validation_in_every_condition():
    train, val = (load_suite(n, check_reachable=False) for n in TUNING_SPLITS)
    test = load_suite(check_reachable=False)
    for name, settings in train.condition_settings.items():
        if name == "ideal":  # a point, not a family
            continue
        for other in (val, test):
            assert all(settings != s for s in other.condition_settings.values()), name


def test_the_objective_is_one_over_the_score_on_the_training_split():
    cand = tuning.candidate("stiff_pid", "position")
    cost = SuiteCost(cand.name, cand.fixed, cand.space, tuning.TRAIN_SPLIT)
    x = cand.space.encode({"kp": 900.0, "ki": 5000.0, "kd": 20.0})
    spec = cost.spec(x)
    doc = score_suite(spec, tuning.TRAIN_SPLIT, jobs=1, progress=False)
    assert cost(x) == 1.0 / doc["score"]  # the same function, bit for bit
    assert cost(cand.space.encode(cand.start)) == pytest.approx(1.0, rel=1e-12)  # the reference
    assert split_cost(tuning.TRAIN_SPLIT, [spec])[0]["tasks"] == {
        t["name"]: t["score"] for t in doc["tasks"]
    }


def test_the_best_start_is_chosen_on_validation_among_those_no_worse_than_the_handset():
    class Res:
        def __init__(self, fun):
            self.fun = fun

    protocol = tuning.Protocol(heldout=(), random_heldout=0)
    records = [
        {"start_cost": 1.0, "validation_cost": 0.9},
        {"start_cost": 5.0, "validation_cost": 0.1},  # best on validation, worse on training
        {"start_cost": 2.0, "validation_cost": 0.5},
    ]
    assert _choose([Res(0.5), Res(1.5), Res(0.8)], records, protocol) == 2
    assert _choose([Res(0.5), Res(0.7), Res(0.8)], records, protocol) == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--split", "maryland-v1"], "suite 'maryland-v1' is a test suite; a tuning's training"),
        (["--validation", "maryland-v1"], "suite 'maryland-v1' is a test suite"),
        (["--split", tuning.VALIDATION_SPLIT], "is a validation suite"),
        (["--split", "moon"], "unknown suite 'moon'"),
        (["--encoder-counts", "1024"], "run options do not apply"),
        (["--heldout", "paper"], "give no held-out cases"),
        (["--objective", "torque", "--split", tuning.TRAIN_SPLIT], "runs no split"),
        (["--objective", "speed"], "argument --objective/--cost: invalid choice: 'speed'"),
    ],
)
def test_a_tuning_pointed_at_the_test_split_exits_2(tmp_path, capsys, bad_input, extra, message):
    gains = tmp_path / "out" / "t.json"
    bad_input(capsys, ["tune", "--gains", str(gains), "--quiet", *extra], message)
    assert not gains.parent.exists()


def test_a_tuning_file_is_scored_as_the_entry_it_is(tmp_path, capsys, bad_input):
    from maryland_mj.bench.registry import tuned_file

    path = tuned_file("position")
    out = tmp_path / "out"
    argv = ["score", f"{path}:pid", "--tasks", "circle/ideal", "--out", str(out)]
    assert cli.main([*argv, "--quiet", "--no-figures", "--jobs", "1"]) == 0
    doc = json.loads((out / "score.json").read_text())
    entry = doc["entry"]
    assert entry["track"] == "paper" and entry["objective"] == "torque"
    assert entry["label"].startswith("pid tuned by torque on the minjerk trajectory (budget 4000")
    assert doc["controller"] == tuning.load(path)["controllers"]["pid"]["controller"]
    assert capsys.readouterr().out.startswith(entry["label"])
    bad_input(capsys, ["score", str(path), "--out", str(tmp_path / "x")], f"name one: {path}:pid")
    bad_input(capsys, ["score", f"{path}:lqr", "--out", str(tmp_path / "x")], "no controller 'lqr'")
