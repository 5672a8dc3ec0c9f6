"""The frozen suite maryland-v1 and `maryland-bench score`: what each test covers is said.

Every task of the suite is checked for what can be checked without running it (its run
settings are valid and its trajectory lies in its plant's workspace over the whole
duration, `load_suite(check_reachable=True)`); running all 63 at full duration takes
minutes, so determinism and completion are checked on a sample at full duration — the
circle under the realistic rig (a quantised loop, the case most sensitive to the
arithmetic) and the circle on the ideal rig — against the reference errors frozen in the
suite file, which an earlier run of the reference made (exact under the engine that
froze them, else within the cross-engine tolerance).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from maryland_mj import cli
from maryland_mj.bench.provenance import CROSS_ENGINE_RTOL, engine_differences
from maryland_mj.bench.score import SCHEMA, SCORE_SUMMARY, overall_score, task_score
from maryland_mj.bench.suite import load_suite, suite_path, tasks_digest
from maryland_mj.experiments.tuning import RANDOM_HELDOUT

FROZEN_ENGINE = {
    "mujoco": "4.0.1",
    "numpy": "2.4.6",
    "machine": "x86_64",
    "numpy_simd": "X86_V3",
}
"""The engine that froze maryland-v1's reference numbers."""


@pytest.fixture(scope="module")
def suite():
    return load_suite("maryland-v1")  # validates and checks the reachability of every task


def test_every_task_of_the_suite_is_valid_and_reachable(suite):
    assert suite.name == "maryland-v1" and suite.version == 1
    assert len(suite.tasks) == 9 * 7 and len({t.name for t in suite.tasks}) == 63
    assert list(suite.conditions) == [
        "ideal",
        "rig",
        "payload2x",
        "load_step",
        "push",
        "mismatch_weak",
        "mismatch_strong",
    ]
    seeds = {int(t.trajectory.split(":")[1]) for t in suite.tasks if ":" in t.trajectory}
    assert len(seeds) == 6 and not seeds & set(range(1, RANDOM_HELDOUT + 1))
    for task in suite.tasks:
        config = task.config("stiff_pid")
        assert config.settings.duration is None  # every task runs its trajectory's full duration
        assert (config.settings.integrator, config.settings.dt) == ("RK4", 0.001)
        if task.condition.startswith("mismatch"):
            assert (
                config.settings.nominal_params is not None
                and config.settings.params != config.settings.nominal_params
            )
        if config.settings.disturbances:
            assert config.deviation_from == "undisturbed"
    assert set(suite.reference_rms_mm) == {t.name for t in suite.tasks}


def test_maryland_v2_is_v1_with_a_payload_the_controller_is_not_told_of(suite):
    """maryland-v2 changes one thing: under payload2x the controller's model (its
    references and feed-forward) is the nominal plant, not the heavier one; every other
    task computes what maryland-v1's does."""
    from maryland_mj.physics.params import Params
    from maryland_mj.simulation import ClosedLoop
    from maryland_mj.simulation.references import reference

    v2 = load_suite("maryland-v2", check_reachable=False)
    assert (v2.name, v2.version, v2.split) == ("maryland-v2", 2, "test")
    assert [t.name for t in v2.tasks] == [t.name for t in suite.tasks]
    assert set(v2.reference_rms_mm) == {t.name for t in v2.tasks} and v2.digest != suite.digest
    for old, new in zip(suite.tasks, v2.tasks, strict=True):
        a, b = old.config("stiff_pid").settings, new.config("stiff_pid").settings
        assert a.params == b.params
        if new.condition == "payload2x":
            assert a.nominal_params is None and b.nominal_params == Params()
            assert b.params.m_p == 2.0 * Params().m_p
        else:
            assert a == b, new.name
    # what a model-based controller is shown under v2's payload: the nominal model's
    task = next(t for t in v2.tasks if t.name == "circle/payload2x")
    loop = ClosedLoop(task.trajectory, task.config("model_based").settings)
    nominal = reference(loop.trajectory, loop.t, Params())
    heavy = reference(loop.trajectory, loop.t, loop.params)
    assert np.array_equal(np.array(loop.view.voltage), nominal.voltage_ff)
    assert not np.allclose(nominal.voltage_ff, heavy.voltage_ff, rtol=1e-3)
    assert loop.params.m_p == 2.0 * Params().m_p  # the plant carries the payload


def _edited(tmp_path, old, new):
    text = suite_path("maryland-v1").read_text()
    assert old in text
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("format = 1", "format = 2", "format 2 is not one"),
        ('name = "maryland-v1"', 'name = "maryland-v7"', "must read PREFIX-vN"),
        ("time = 3.0, value = [0.2", "time = 3.5, value = [0.2", "a change of what a task"),
        ("pwm_bits = 12", "pwm_bits = 10", "a change of what a task computes"),
        ("nominal = true", "nominal = 1", "nominal must be true or false"),
        ("[conditions.push]", "[conditions.push]\nwind = 3", "unknown key"),
        ('"paper/ideal" =', '"paper/idle" =', "must name every task"),
    ],
)
def test_the_loader_refuses_a_changed_or_malformed_suite(tmp_path, old, new, message):
    with pytest.raises(ValueError, match=message):
        load_suite(_edited(tmp_path, old, new), check_reachable=False)


def test_the_digest_covers_the_random_waypoints(suite):
    assert tasks_digest(suite.tasks) == suite.digest
    assert tasks_digest(suite.tasks[:-1]) != suite.digest


def test_scores_are_ratios_with_a_floor():
    assert task_score(2.0, 1.0) == 2.0 and task_score(1.0, None) == 0.0
    assert math.isclose(overall_score([4.0, 1.0]), 2.0)
    assert math.isclose(overall_score([1.0, 0.0]), math.sqrt(0.01))
    assert overall_score([1.0, None]) is None


def test_score_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    for argv in (
        ["score", "nonsense", "--out", str(out)],
        ["score", "stiff_pid", "--suite", "maryland-v9", "--out", str(out)],
        ["score", "stiff_pid", "--tasks", "paper/nowhere", "--out", str(out)],
        ["score", "--check", str(tmp_path / "missing.json")],
        ["score", "pid,fopid", "--out", str(out)],
        ["score"],
    ):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err
    assert not out.exists()


@pytest.fixture(scope="module")
def sample_score(tmp_path_factory):
    out = tmp_path_factory.mktemp("score")
    argv = ["score", "stiff_pid", "--tasks", "circle/ideal,circle/rig", "--out", str(out)]
    assert cli.main([*argv, "--suite", "maryland-v1", "--quiet", "--jobs", "2"]) == 0
    return out


def test_score_json_follows_its_schema(sample_score, suite):
    doc = json.loads((sample_score / "score.json").read_text())
    assert doc["schema"] == SCHEMA and doc["controller"] == "stiff_pid"
    assert doc["suite"] == {"name": "maryland-v1", "version": 1, "digest": suite.digest}
    assert set(doc["versions"]) >= {"maryland_mj", "mujoco", "numpy", "python"}
    assert len(doc["fingerprint"]) == 16 and doc["failed"] == []
    assert doc["reference"]["controller"] == "stiff_pid"
    for task in doc["tasks"]:
        assert task["status"] == "ok" and set(task["summary"]) <= set(SCORE_SUMMARY)
        assert {
            "platform_rms_error_mm",
            "sse_torque",
            "iae_angle",
            "peak_voltage_v",
            "current_saturation_fraction",
            "electrical_energy_j",
        } <= set(task["summary"])
    assert (sample_score / "scores.png").stat().st_size > 0


def test_the_sample_reproduces_the_frozen_reference(sample_score, suite):
    """Determinism and completion at full duration, against the numbers frozen in the file."""
    doc = json.loads((sample_score / "score.json").read_text())
    exact = not engine_differences(FROZEN_ENGINE)
    for task in doc["tasks"]:
        frozen = suite.reference_rms_mm[task["name"]]
        got = task["summary"]["platform_rms_error_mm"]
        if exact:
            assert got == frozen and task["score"] == 1.0
        else:
            assert math.isclose(got, frozen, rel_tol=CROSS_ENGINE_RTOL["quantised"])


def test_score_check_reproduces_and_catches_a_drift(sample_score, tmp_path, capsys):
    path = sample_score / "score.json"
    assert cli.main(["score", "--check", str(path), "--quiet", "--jobs", "2"]) == 0
    assert "score check passed" in capsys.readouterr().out
    doc = json.loads(path.read_text())
    doc["tasks"][0]["metrics"]["sse_torque"][0] *= 1.01
    bad = tmp_path / "drifted.json"
    bad.write_text(json.dumps(doc))
    assert cli.main(["score", "--check", str(bad), "--quiet", "--jobs", "2"]) == 1
    assert "sse_torque[motor 1] drifted" in capsys.readouterr().out


def test_a_leaderboard_of_no_scores_is_bad_input(tmp_path, bad_input, capsys):
    (tmp_path / "junk.json").write_text('{"schema": "other"}')
    bad_input(capsys, ["leaderboard", "--scores", str(tmp_path)], "is no maryland-score v1 score")
    bad_input(capsys, ["leaderboard", "--scores", str(tmp_path / "none")], "does not exist")


def test_a_controller_object_is_scored_as_its_spec_would_be(tmp_path):
    from maryland_mj.bench.score import check_score, score_controller, score_suite
    from maryland_mj.controllers import PID

    tasks = ["circle/ideal", "circle/load_step"]
    mine = PID(kp=300.0, ki=3000.0, kd=10.0, error="position")  # stiff_pid's gains
    doc = score_controller(mine, tasks=tasks, name="notebook PID", progress=False)
    spec = score_suite("stiff_pid", tasks=tasks, jobs=1, progress=False)
    assert [t["summary"] for t in doc["tasks"]] == [t["summary"] for t in spec["tasks"]]
    assert doc["score"] == spec["score"] and doc["entry"]["label"] == "notebook PID"
    assert mine.control_period == 0.0  # copies ran, the object itself is untouched
    with pytest.raises(ValueError, match="made from a Python object"):
        check_score(doc, load_suite(check_reachable=False))
    with pytest.raises(ValueError, match=r"needs a maryland_mj\.controllers\.Controller"):
        score_controller("stiff_pid")


def test_a_suite_of_too_many_tasks_is_refused_before_any_is_built(tmp_path, monkeypatch):
    from maryland_mj.bench import suite as suites
    from maryland_mj.bench.suite import MAX_TASKS

    def drawn(name):
        raise AssertionError(f"{name} was drawn")

    monkeypatch.setattr(suites, "get_trajectory", drawn)
    text = suite_path("maryland-v1").read_text()
    seeds = ", ".join(str(s) for s in range(5000, 5000 + MAX_TASKS + 1))
    huge = tmp_path / "huge-v1.toml"
    huge.write_text(
        text.replace("maryland-v1", "huge-v1").replace(
            "random_seeds = [1000, 1001, 1002, 1003, 1004, 1005]", f"random_seeds = [{seeds}]"
        )
    )
    with pytest.raises(ValueError, match=f"more than the {MAX_TASKS} tasks a suite may have"):
        load_suite(huge)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["stiff_pid", "--tasks", ""], "--tasks names no task"),
        (["stiff_pid", "--tasks", " , "], "--tasks names no task"),
    ],
)
def test_score_refuses_an_empty_task_list(tmp_path, capsys, bad_input, argv, message):
    bad_input(capsys, ["score", *argv, "--out", str(tmp_path / "o")], message)


def test_score_check_refuses_the_options_it_would_ignore(sample_score, capsys, bad_input):
    path = str(sample_score / "score.json")
    for extra in (["--tasks", "paper/ideal"], ["--suite", "maryland-v1"], ["--out", "x"]):
        bad_input(capsys, ["score", "--check", path, *extra], "do not apply")


def test_a_score_of_a_users_file_is_checkable_from_another_folder(tmp_path, monkeypatch, capsys):
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    work.mkdir(), elsewhere.mkdir()
    (work / "mine.py").write_text(
        "from maryland_mj.controllers import PID\n\n"
        "class Mine(PID):\n"
        "    def __init__(self, **kw):\n"
        "        super().__init__(kp=300.0, ki=3000.0, kd=10.0, error='position', **kw)\n"
    )
    monkeypatch.chdir(work)
    argv = ["score", "mine.py:Mine", "--tasks", "circle/ideal", "--out", "s", "--no-figures"]
    assert cli.main([*argv, "--quiet", "--jobs", "1"]) == 0
    doc = json.loads((work / "s" / "score.json").read_text())
    assert doc["controller"] == f"{work / 'mine.py'}:Mine"  # finds the code from anywhere
    assert doc["entry"]["label"] == "mine.py:Mine"  # shown as the user wrote it
    monkeypatch.chdir(elsewhere)
    capsys.readouterr()
    assert cli.main(["score", "--check", str(work / "s" / "score.json"), "--quiet"]) == 0
    assert "score check passed" in capsys.readouterr().out


def _edited_score(sample_score, tmp_path, change) -> str:
    doc = json.loads((sample_score / "score.json").read_text())
    change(doc)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["score_by_condition"].update(rig=99.0), "score_by_condition is not what"),
        (lambda d: d["failed"].append("circle/rig"), "failed ["),
        (lambda d: d["tasks"][0].update(score=5.0), "task circle/ideal: its score is not"),
        (
            lambda d: d["tasks"][1]["summary"].update(platform_rms_error_mm=0.001),
            "task circle/rig: its summary is not",
        ),
        (lambda d: d["tasks"][0]["config"].update(duration=1.0), "its config is not what was run"),
        (lambda d: d["reference"].update(controller="pid"), "reference {"),
    ],
)
def test_score_check_recomputes_every_derived_field(
    sample_score, tmp_path, capsys, change, message
):
    """P1: an edited score_by_condition, failed list, task score, summary, config or
    reference "reproduced bit for bit"."""
    path = _edited_score(sample_score, tmp_path, change)
    assert cli.main(["score", "--check", path, "--quiet", "--jobs", "2"]) == 1
    assert message in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(tasks=[]), "scores no task"),
        (lambda d: d.update(versions={}), "do not name the engine that made it"),
        (lambda d: d["suite"].update(name="/tmp/forged-v1.toml"), "is not one this package ships"),
    ],
)
def test_a_score_that_would_check_nothing_or_choose_its_tolerance_is_refused(
    sample_score, tmp_path, capsys, bad_input, change, message
):
    path = _edited_score(sample_score, tmp_path, change)
    bad_input(capsys, ["score", "--check", path], message)


def test_a_suite_with_an_edited_reference_number_is_refused(tmp_path):
    """P1: the digest did not cover [reference]; a forged copy scored under the shipped
    name, version and digest."""
    text = suite_path("maryland-v1").read_text()
    forged = tmp_path / "maryland-v1.toml"
    forged.write_text(text.replace('"paper/ideal" = 7.97', '"paper/ideal" = 8.97', 1))
    with pytest.raises(ValueError, match=r"its frozen reference .* is not what maryland-v1 froze"):
        load_suite(forged, check_reachable=False)


def test_committed_summaries_are_the_aggregates_of_their_metrics():
    """A score's per-task summary is `metrics.AGGREGATES` of the task's stored metrics, key
    for key and bit for bit, on every task of a committed score (disturbed ones too)."""
    from maryland_mj.bench.score import _summary

    path = Path(__file__).resolve().parents[1] / "benchmarks/scores/maryland-v2/adrc.json"
    doc = json.loads(path.read_text())
    ok = [t for t in doc["tasks"] if t["status"] == "ok"]
    assert len(ok) == len(doc["tasks"]) == 63
    for task in ok:
        summary = _summary(task["metrics"])
        assert list(summary.items()) == list(task["summary"].items()), task["name"]
