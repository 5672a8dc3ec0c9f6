"""The leaderboard: scores recomputed from their tasks, intervals, tracks, what is left out."""

import json
import math

import numpy as np
import pytest

from maryland_mj import cli
from maryland_mj.bench.leaderboard import (
    leaderboard,
    probability_of_improvement,
    read_scores,
    score_interval,
)
from maryland_mj.bench.score import SCHEMA, SCORE_FLOOR
from maryland_mj.bench.suite import DEFAULT_SUITE, load_suite

SUITE = load_suite(check_reachable=False)


def _doc(controller: str, scores, *, digest=None, entry=None) -> dict:
    """A score document of the default suite whose task t scores scores(t) (None: failed)."""
    tasks = []
    for k, task in enumerate(SUITE.tasks):
        s = scores(k, task)
        tasks.append(
            {
                "name": task.name,
                "condition": task.condition,
                "status": "ok" if s is not None else "failed",
                "score": s,
                "summary": {"electrical_energy_j": 10.0, "voltage_saturation_fraction": 0.02}
                if s is not None
                else {},
            }
        )
    doc = {
        "schema": SCHEMA,
        "controller": controller,
        "suite": {"name": SUITE.name, "version": SUITE.version, "digest": digest or SUITE.digest},
        "score": 123.0,  # a stored overall score is not what the leaderboard shows
        "score_by_condition": {},
        "failed": [],
        "tasks": tasks,
    }
    if entry:
        doc["entry"] = entry
    return doc


def _write(folder, name, doc):
    (folder / f"{name}.json").write_text(json.dumps(doc))


def test_the_score_is_recomputed_from_the_tasks_with_a_stratified_interval():
    rng = np.random.default_rng(7)
    values = rng.lognormal(0.0, 0.5, len(SUITE.tasks))
    doc = _doc("x", lambda k, t: float(values[k]))
    score, low, high = score_interval(doc, SUITE)
    assert score == pytest.approx(math.exp(np.mean(np.log(values))), rel=1e-12)
    assert low < score < high
    # the same interval by hand: resample each condition's tasks on its own
    conditions = [t.condition for t in SUITE.tasks]
    strata = [np.log(values[[c == name for c in conditions]]) for name in SUITE.conditions]
    draws = [
        math.exp(np.mean(np.concatenate([rng.choice(x, x.size) for x in strata])))
        for _ in range(4000)
    ]
    lo, hi = np.percentile(draws, [2.5, 97.5])
    assert low == pytest.approx(lo, rel=0.02) and high == pytest.approx(hi, rel=0.02)


def test_a_failed_or_non_finite_task_enters_at_the_floor():
    doc = _doc("x", lambda k, t: None if k == 0 else (math.nan if k == 1 else 1.0))
    score, _, _ = score_interval(doc, SUITE)
    assert score == pytest.approx(SCORE_FLOOR ** (2 / len(SUITE.tasks)), rel=1e-12)


def test_the_leaderboard_ranks_whole_scores_of_this_version_in_their_tracks(tmp_path):
    _write(tmp_path, "weak", _doc("weak", lambda k, t: 0.4))
    _write(tmp_path, "strong", _doc("strong", lambda k, t: 2.5))
    _write(tmp_path, "older", _doc("older", lambda k, t: 9.0, digest="0" * 16))
    partial = _doc("partial", lambda k, t: 50.0)
    partial["tasks"] = partial["tasks"][:3]  # a --tasks score: no suite score
    _write(tmp_path, "partial", partial)
    _write(tmp_path, "pipe", _doc("a|b", lambda k, t: 1.0))
    paper = {"label": "pid tuned by torque", "track": "paper", "objective": "torque"}
    _write(tmp_path, "paper", _doc("PID(kp=1)", lambda k, t: 0.2, entry=paper))
    text = leaderboard(read_scores(tmp_path), SUITE)
    benchmark, paper_track = text.split("**Paper track**")
    rows = [line for line in benchmark.splitlines() if line.startswith("| ") and "rank" not in line]
    assert [r.split(" | ")[1] for r in rows] == ["strong", "a\\|b", "weak"]
    assert rows[0].startswith("| 1 | strong | **2.500** [2.500, 2.500] |")
    assert all(r.count(" | ") == rows[0].count(" | ") for r in rows)  # the | is escaped
    assert "| 1 | pid tuned by torque | **0.200**" in paper_track
    assert f"older.json: `older` on {SUITE.name} version {SUITE.version}, digest 0000" in text
    assert "partial.json: `partial`" in text and "3 of its tasks" in text


def test_an_entry_with_a_failed_task_ranks_below_every_entry_without(tmp_path):
    # 62 tasks 100x the reference and one diverged: a geometric mean of ~90 that a
    # failure must not buy; the steady entry at 1.1 everywhere ranks first.
    _write(tmp_path, "fragile", _doc("fragile", lambda k, t: None if k == 5 else 100.0))
    _write(tmp_path, "steady", _doc("steady", lambda k, t: 1.1))
    _write(tmp_path, "worse", _doc("worse", lambda k, t: None if k in (1, 2) else 200.0))
    text = leaderboard(read_scores(tmp_path), SUITE)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "rank" not in line]
    assert [r.split(" | ")[1] for r in rows] == ["steady", "fragile", "worse"]
    assert "| 1 of 63 |" in rows[1] and "| 2 of 63 |" in rows[2]
    fragile = float(rows[1].split("**")[1])
    assert fragile > 50.0  # its score alone would have ranked it first


def test_tuned_entries_show_their_cost_and_the_spread_over_seeds(tmp_path):
    for seed, value in enumerate((1.2, 1.5, 1.3)):
        entry = {
            "label": f"pid tuned by score (seed {seed})",
            "track": "benchmark",
            "controller": "pid",
            "objective": "score",
            "split": "maryland-train-v1",
            "budget": 400,
            "starts": 4,
            "seed": seed,
            "tuning_cost": {"evaluations": 400, "simulated_s": 3600.0},
            "cpu_time_s": 600.0,
        }
        if seed == 2:  # its hand-set start taken from seed 0's tuning (tune --reuse)
            entry["tuning_cost"] = {**entry["tuning_cost"], "reused_evaluations": 150}
        _write(tmp_path, f"s{seed}", _doc("PID", lambda k, t, v=value: v, entry=entry))
    text = leaderboard(read_scores(tmp_path), SUITE)
    assert text.count("1.200–1.500 (3 seeds)") == 3
    assert "400 evaluations (150 reused from an earlier tuning)" in text
    assert "400 evaluations, 1.00 h simulated, 10 min CPU (whole tuning run)" in text


def test_learned_entries_show_their_training_cost_and_their_seeds(tmp_path):
    for seed, value in enumerate((2.0, 2.5)):
        entry = {
            "label": f"residual PPO (seed {seed})",
            "track": "benchmark",
            "controller": "residual_ppo",
            "objective": "score",
            "split": "maryland-train-v1",
            "budget": "30 min CPU",
            "starts": None,
            "seed": seed,
            "tuning_cost": {"decisions": 9000, "simulated_s": 7200.0, "validation_evaluations": 7},
            "cpu_time_s": 1800.0,
        }
        _write(tmp_path, f"r{seed}", _doc("residual", lambda k, t, v=value: v, entry=entry))
    text = leaderboard(read_scores(tmp_path), SUITE)
    assert text.count("2.000–2.500 (2 seeds)") == 2
    cost = "2.00 h simulated (9000 decisions), 7 validation evaluations, 30 min CPU"
    assert text.count(cost) == 2


def test_the_probability_of_improvement_counts_ties_as_half():
    a = _doc("a", lambda k, t: 2.0 if t.condition == "ideal" else 1.0)
    b = _doc("b", lambda k, t: 1.0)
    p, low, high = probability_of_improvement(a, b, SUITE)
    ideal = sum(t.condition == "ideal" for t in SUITE.tasks)
    share = ideal / len(SUITE.tasks)
    assert p == pytest.approx(share + 0.5 * (1 - share))
    assert low == high == p  # every condition constant: nothing to resample


def test_the_leaderboard_command_refuses_a_training_split_and_unknown_versus(
    tmp_path, bad_input, capsys
):
    _write(tmp_path, "one", _doc("one", lambda k, t: 1.0))
    bad_input(
        capsys,
        ["leaderboard", "--scores", str(tmp_path), "--suite", "maryland-train-v1"],
        "is a train suite; a leaderboard ranks test suites",
    )
    bad_input(
        capsys,
        ["leaderboard", "--scores", str(tmp_path), "--versus", "one,two"],
        "--versus 'one,two': give two score files' names",
    )
    assert cli.main(["leaderboard", "--scores", str(tmp_path), "--versus", "one,one"]) == 0
    assert "P(one scores higher than one on a task) = 0.500" in capsys.readouterr().out


@pytest.mark.parametrize("suite_name", ["maryland-v1", "maryland-v2"])
def test_the_committed_leaderboard_is_what_its_scores_give(suite_name):
    """benchmarks/scores[/SUITE]/LEADERBOARD.md (README's table) is the leaderboard of
    the committed score files beside it: a score added or re-derived without the board
    regenerated fails here."""
    from pathlib import Path

    from maryland_mj.cli.score import committed_scores

    folder = Path(__file__).resolve().parents[1] / committed_scores(suite_name)
    suite = load_suite(suite_name, check_reachable=False)
    committed = (folder / "LEADERBOARD.md").read_text()
    assert committed.startswith(leaderboard(read_scores(folder), suite) + "\n")
    if suite_name == DEFAULT_SUITE:  # README shows the default suite's board, tables and all
        readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
        assert committed.split("\n", 1)[1].strip() in readme


def test_the_folder_score_wrote_is_read_without_its_record_of_outputs(tmp_path):
    """`score --out DIR` leaves its record of what it wrote (`outputs.MANIFEST`, a hidden
    JSON file) beside score.json; `leaderboard --scores DIR` reads the score alone."""
    from maryland_mj.bench.outputs import MANIFEST

    _write(tmp_path, "score", _doc("mine", lambda k, t: 1.5))
    (tmp_path / MANIFEST).write_text('{"written": ["score.json"]}')
    assert [p.name for p, _ in read_scores(tmp_path)] == ["score.json"]
