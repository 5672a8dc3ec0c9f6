"""The fair-tuning protocol: search spaces, the nested invariant, any controller, executors."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from maryland_mj import SimulationDiverged, cli, simulate
from maryland_mj.bench import runs as runs_module
from maryland_mj.bench.executors import IN_PROCESS
from maryland_mj.bench.metrics import compute_metrics
from maryland_mj.bench.provenance import reproduction_rtol
from maryland_mj.bench.registry import BUILTIN, build_controller, parse_spec, tuned_file
from maryland_mj.controllers import FOPID, PID
from maryland_mj.controllers.fopid import ORDER_RANGE
from maryland_mj.experiments import tuning
from maryland_mj.experiments.optimizers import OPTIMIZERS
from maryland_mj.experiments.tuning import (
    NESTED_SLACK,
    Protocol,
    SearchSpace,
    TuningCost,
    candidate,
    tune,
)
from maryland_mj.experiments.tuning.costs import cost_map, point_costs
from maryland_mj.physics.sensors import quantises
from maryland_mj.simulation import RunSettings

# A short training run keeps the protocol tests fast: 3 s at rest at home.
FAST = {"cost": "torque", "trajectory": "hold", "heldout": (), "random_heldout": 0}

USER = """
import numpy as np
from maryland_mj.controllers import JointController

class MyPD(JointController):
    search_space = {"kp": ("log", 1.0, 1e3), "kd": ("log", 0.1, 100.0)}

    def __init__(self, kp=50.0, kd=1.0, error="position"):
        super().__init__(error=error)
        self.kp, self.kd = kp, kd

    def update(self, obs):
        return self.kp * self.error(obs) + self.kd * (obs.omega_des - obs.omega)

class Inverted(MyPD):
    search_space = {"kp": ("log", 10.0, 1.0)}

class Choosy(MyPD):
    def update(self, obs):
        if self.kp > 500.0:
            raise ValueError("gains this class refuses")
        if self.kd > 50.0:
            raise ZeroDivisionError("a bug of the user's")
        return super().update(obs)

class NoSpace(JointController):
    def update(self, obs):
        return np.zeros(3)

class Buggy(MyPD):
    # Raises away from its own gains: in a pool's worker (pickled back), not the first point.
    def update(self, obs):
        if abs(self.kp - 50.0) > 1e-6:
            return {}["no such key"]
        return super().update(obs)

class DiesAway(MyPD):
    # Fine at its own gains (the search's first point, evaluated in the command's
    # process); kills its worker everywhere else.

    def update(self, obs):
        if abs(self.kp - 50.0) > 1e-6:
            import os

            os._exit(7)
        return super().update(obs)
"""


def test_search_space_round_trip_and_flags():
    space = SearchSpace.of(FOPID(error="speed"), "fopid")
    assert space.names == ("kp", "ki", "kd", "lam", "mu")
    gains = {"kp": 0.15, "ki": 0.05, "kd": 0.04, "lam": 0.5, "mu": 1.5}
    assert space.decode(space.encode(gains)) == pytest.approx(gains, rel=1e-12)
    assert space.bounds()[0] == pytest.approx((-3.0, 3.0))  # log10 of the speed kp bounds
    assert space.at_bound(space.encode(gains)) == []
    corner = space.encode({**gains, "kp": 999.0, "mu": 0.02})
    assert space.at_bound(corner) == ["kp", "mu"]
    # The position error has its own gain bounds (the units differ).
    assert SearchSpace.of(PID(error="position"), "pid").lower[0] == 1e-2


def test_cost_is_training_mse_and_infinite_on_divergence(monkeypatch):
    cand = candidate("PID(error=position)", "position")
    cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
    x = cand.space.encode({"kp": 300, "ki": 3000, "kd": 10})
    good = cost(x)
    weak = cost(cand.space.encode({"kp": 0.15, "ki": 0.05, "kd": 0.04}))
    assert 0 < good < weak
    result = simulate(build_controller(cand.spec(cand.space.decode(x))), "hold")
    assert good == pytest.approx(sum(compute_metrics(result)["mse_torque"]), rel=1e-12)

    def diverges(*args, **kwargs):
        raise SimulationDiverged(0.1, "state became NaN/inf")

    monkeypatch.setattr(runs_module, "simulate", diverges)  # the run `execute` makes
    assert cost(x) == math.inf


def test_batched_costs_are_the_costs_one_at_a_time(tmp_path):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    for spec, points, raises in [
        ("pid", [{"kp": 300, "ki": 3000, "kd": 10}, {"kp": 30, "ki": 3, "kd": 0.5}], None),
        (f"{mine}:Choosy", [{"kp": 50, "kd": 1}, {"kp": 800, "kd": 1}], None),  # refused: inf
        (f"{mine}:Choosy", [{"kp": 50, "kd": 1}, {"kp": 50, "kd": 80}], ZeroDivisionError),
    ]:
        cand = candidate(spec, "position")
        cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
        xs = [cand.space.encode(p) for p in points]
        if raises is not None:  # not a cost but a failure: raised, as one at a time
            with pytest.raises(tuning.TuningFailed, match=raises.__name__):
                cost(xs[1])
            with pytest.raises(tuning.TuningFailed, match=raises.__name__):
                point_costs(cost, xs)
            continue
        assert point_costs(cost, xs) == [cost(x) for x in xs]  # bit for bit
    assert point_costs(cost, []) == []


def test_point_costs_batch_what_one_worker_runs_and_let_a_pool_balance_runs(counting_workers):
    cand = candidate("PID(error=position)", "position")
    settings = RunSettings(duration=0.2)
    cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque", settings)
    xs = [cand.space.encode({"kp": kp, "ki": 1.0, "kd": 1.0}) for kp in (10, 20, 30, 40)]
    alone = [cost(x) for x in xs]
    for workers, tasks in [(1, [4]), (3, [1, 1, 1, 1])]:
        counting = counting_workers(workers)
        assert point_costs(cost, xs, counting) == alone  # bit for bit
        assert counting.tasks == tasks


@pytest.mark.parametrize("optimizer", ["pattern", "de"])
def test_a_search_through_batches_is_the_search_one_run_at_a_time(tmp_path, monkeypatch, optimizer):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    cand = candidate(f"{mine}:MyPD", "position")
    cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
    x0, bounds = cand.space.encode(cand.start), cand.space.bounds()
    search = OPTIMIZERS[optimizer]
    alone = search(cost, x0, bounds, max_evaluations=10, map=map, seed=1)
    sizes, real = [], runs_module.simulate_batch

    def spy(controllers, *args, **kwargs):
        sizes.append(len(controllers))
        return real(controllers, *args, **kwargs)

    monkeypatch.setattr(runs_module, "simulate_batch", spy)
    batched = search(cost, x0, bounds, max_evaluations=10, map=cost_map(IN_PROCESS), seed=1)
    assert sizes and max(sizes) > 1  # a poll, a generation: one batch
    assert [f for _, f in batched.history] == [f for _, f in alone.history]
    assert np.array_equal(batched.x, alone.x) and batched.fun == alone.fun


SMALL = Protocol(error="position", budget=12, starts=2, **FAST)


@pytest.fixture(scope="module")
def nested():
    return tune(["pid", "fopid"], SMALL, executor="sequential")


def test_nested_family_never_ends_worse_than_its_special_case(nested):
    pid, fopid = nested["controllers"]["pid"], nested["controllers"]["fopid"]
    assert fopid["train_cost"] <= pid["train_cost"] * (1 + NESTED_SLACK)
    start = next(s for s in fopid["starts"] if s["label"] == "special case optimum")
    assert start["start"]["lam"] == start["start"]["mu"] == pytest.approx(1.0)
    for k in ("kp", "ki", "kd"):
        assert start["start"][k] == pytest.approx(pid["gains"][k], rel=1e-12)
    # FOPID(λ = μ = 1) is the PID: the start costs what the PID's optimum cost.
    assert start["start_cost"] == pytest.approx(pid["train_cost"], rel=1e-9)
    assert nested["comparisons"][0]["special_case"] == "pid"


def test_tuning_document_has_every_field(nested):
    for label, entry in nested["controllers"].items():
        for key in ("class", "gains", "train_cost", "evaluations", "starts", "bounds"):
            assert key in entry, (label, key)
        assert isinstance(entry["converged"], bool) and isinstance(entry["at_bound"], list)
        assert entry["evaluations"] <= SMALL.budget
        assert len(entry["starts"]) == 2
        for start in entry["starts"]:
            assert {"start", "best_cost", "evaluations"} <= set(start)
        # The stored gains reproduce the stored cost.
        cand = candidate(entry["controller"], "position")
        cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
        assert cost(cand.space.encode(entry["gains"])) == pytest.approx(entry["train_cost"])
        assert entry["train_metrics"]["cost"] == pytest.approx(entry["train_cost"])


def test_a_later_seed_reuses_the_deterministic_start_and_ends_where_a_fresh_tuning_does(
    nested, tmp_path
):
    """Pattern search from the hand-set gains makes the same evaluations whatever the seed:
    `--reuse` takes that start from an earlier tuning (counted in the cost), searches the
    seed's own starts, and the result is a fresh tuning's bit for bit."""
    path = tmp_path / "seed0.json"
    tuning.save(nested, path)
    seed1 = Protocol(error="position", budget=12, starts=2, seed=1, **FAST)
    fresh = tune(["pid"], seed1, executor="sequential")["controllers"]["pid"]
    (tmp_path / "other.json").write_text("{}")  # files are read in order: a bad one is refused
    with pytest.raises(ValueError, match=r"other\.json"):
        tune(["pid"], seed1, executor="sequential", reuse=[tmp_path / "other.json", path])
    reused = tune(["pid"], seed1, executor="sequential", reuse=[path])["controllers"]["pid"]
    assert reused["gains"] == fresh["gains"] and reused["train_cost"] == fresh["train_cost"]
    given, own = reused["starts"]
    assert given["reused_from"] == "seed0.json" and "reused_from" not in own
    assert {k: v for k, v in given.items() if k != "reused_from"} == fresh["starts"][0]
    assert own == fresh["starts"][1]
    assert reused["evaluations"] == fresh["evaluations"]
    assert reused["tuning_cost"]["reused_evaluations"] == given["evaluations"]


def test_a_start_is_reused_under_another_budget_only_where_neither_budget_bound_it():
    from maryland_mj.experiments.tuning.search import _replay

    cand = candidate("pid", "position")
    x0 = cand.space.encode(cand.start)
    best = {k: v * 2.0 for k, v in cand.start.items() if k in cand.space.names}
    costs = {x0.tobytes(): 1.0, cand.space.encode(best).tobytes(): 0.5}

    def record(evaluations, stopped_itself, per_start):
        return {
            "label": "given",
            "start": cand.space.decode(x0),
            "bounds": json.loads(json.dumps(cand.space.to_json())),
            "start_cost": 1.0,
            "best": best,
            "best_cost": 0.5,
            "evaluations": evaluations,
            "stopped": "mesh" if stopped_itself else "budget",
            "stopped_itself": stopped_itself,
            "improvements": [[1, 1.0], [evaluations, 0.5]],
            "reused_from": "earlier.json",
            "per_start": per_start,
        }

    def replayed(rec, per_start):
        def fun(x):
            return costs[np.asarray(x).tobytes()]

        return _replay(fun, "given", x0, cand, [rec], per_start, lambda f, xs: [f(x) for x in xs])

    stopped = record(150, True, 600)
    assert replayed(stopped, 600) and replayed(stopped, 800) and replayed(stopped, 150)
    assert replayed(stopped, 149) is None  # this budget would have bound it
    spent = record(600, False, 600)  # the earlier budget bound it: only that budget repeats it
    assert replayed(spent, 600) and replayed(spent, 800) is None
    result, kept = replayed(stopped, 800)
    assert result.fun == 0.5 and result.evaluations == 150 and "per_start" not in kept


def test_a_start_is_not_reused_from_another_protocol_or_an_objective_that_moved(nested, tmp_path):
    from maryland_mj.experiments.tuning.search import reusable_starts

    other = Protocol(error="position", budget=12, starts=2, seed=1, **{**FAST, "cost": "angle"})
    assert reusable_starts(nested, other, "seed0.json") == {}
    # A record whose best cost no longer re-evaluates to itself is searched again.
    edited = json.loads(json.dumps(nested))
    edited["controllers"]["pid"]["starts"][0]["best_cost"] *= 1 + 1e-15
    path = tmp_path / "edited.json"
    tuning.save(edited, path)
    seed1 = Protocol(error="position", budget=12, starts=2, seed=1, **FAST)
    doc = tune(["pid"], seed1, executor="sequential", reuse=path)
    assert not any("reused_from" in s for s in doc["controllers"]["pid"]["starts"])
    assert "reused_evaluations" not in doc["controllers"]["pid"]["tuning_cost"]


def test_executors_give_identical_gains(nested, dask_scheduler):
    on_dask = tune(["pid"], SMALL, executor="dask", address=dask_scheduler)
    pooled = tune(["pid"], SMALL, executor="process", jobs=2)
    expected = nested["controllers"]["pid"]
    for doc in (pooled, on_dask):
        assert doc["controllers"]["pid"]["gains"] == expected["gains"]
        assert doc["controllers"]["pid"]["train_cost"] == expected["train_cost"]


def test_differential_evolution_keeps_its_budget_and_finds_a_minimum():
    target = np.array([0.3, -0.7, 1.2])
    res = OPTIMIZERS["de"](
        lambda x: float(np.sum((x - target) ** 2)),
        [0, 0, 0],
        [(-2, 2)] * 3,
        max_evaluations=600,
        seed=3,
    )
    assert res.evaluations <= 600 and len(res.history) == res.evaluations
    np.testing.assert_allclose(res.x, target, atol=0.02)
    again = OPTIMIZERS["de"](
        lambda x: float(np.sum((x - target) ** 2)),
        [0, 0, 0],
        [(-2, 2)] * 3,
        max_evaluations=600,
        seed=3,
    )
    np.testing.assert_array_equal(again.x, res.x)  # seeded: reproducible


def test_user_controller_with_declared_space_is_tuned_from_the_cli(tmp_path, capsys):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    gains = tmp_path / "tuned.json"
    rc = cli.main(
        [
            "tune",
            "--objective",
            "torque",
            "--controllers",
            f"pid,{mine}:MyPD",
            "--budget",
            "8",
            "--starts",
            "2",
            "--trajectory",
            "hold",
            "--heldout",
            "",
            "--random-heldout",
            "0",
            "--error",
            "position",
            "--executor",
            "sequential",
            "--gains",
            str(gains),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc in (0, 1)  # 1: an 8-evaluation search does not converge, and says so
    doc = json.loads(gains.read_text())
    entry = doc["controllers"][f"{mine}:MyPD"]
    assert entry["class"].endswith(".MyPD") and set(entry["gains"]) == {"kp", "kd"}
    assert 1.0 <= entry["gains"]["kp"] <= 1e3 and entry["evaluations"] <= 8
    assert doc["protocol"]["budget"] == 8 and doc["protocol"]["starts"] == 2
    text = capsys.readouterr().out
    assert f"{mine}:MyPD: kp=" in text and ("NOT CONVERGED" in text or rc == 0)


@pytest.mark.parametrize(
    ("executor", "name", "message"),
    [
        ("sequential", "Buggy", ":Buggy(error='position', kp="),
        ("process", "Buggy", "raised KeyError: 'no such key'"),
        ("process", "DiesAway", "WorkerDied: its worker process died (exited with status 7)"),
        # One job, even in this process's turn: user code is evaluated in a worker, so
        # a controller that ends its process is reported (it ended `tune` with its own
        # status and no word).
        ("sequential", "DiesAway", "WorkerDied: its worker process died (exited with status 7)"),
    ],
)
def test_a_controller_that_raises_or_kills_its_worker_stops_the_tuning(
    tmp_path, capsys, executor, name, message
):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    gains = tmp_path / "out" / "tuned.json"
    argv = ["tune", "--objective", "torque", "--controllers", f"{mine}:{name}"]
    argv += ["--error", "position"]
    argv += ["--budget", "4", "--starts", "1", "--trajectory", "hold", "--heldout", ""]
    argv += ["--random-heldout", "0", "--executor", executor, "--jobs", "2"]
    assert cli.main([*argv, "--gains", str(gains), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"maryland-bench: failed: tuning '{mine}:{name}': "), err
    assert message in err[0], err
    assert not gains.parent.exists()  # no tuning, no convergence plot


def test_a_raising_evaluation_is_no_cost(tmp_path):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    cand = candidate(f"{mine}:Buggy", "position")
    cost = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
    with pytest.raises(tuning.TuningFailed, match="raised KeyError"):
        cost(cand.space.encode({"kp": 5.0, "kd": 1.0}))
    with pytest.raises(tuning.TuningFailed, match=f"^tuning '{mine}:Buggy': evaluating "):
        tune([f"{mine}:Buggy"], Protocol(error="position", budget=2, starts=1, **FAST))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--optimizer", "anneal"], "argument --optimizer: invalid choice: 'anneal'"),
        (["--budget", "3", "--starts", "4"], "budget must be at least one evaluation per start"),
        (["--controllers", "{mine}:Inverted"], "bounds must be finite with lower < upper"),
        (["--controllers", "{mine}:NoSpace"], "declares no search space"),
        (["--heldout", "moon"], "unknown held-out case(s) ['moon']"),
        (["--random-heldout", "2000000"], "random_heldout must be a whole number from 0 to 1000"),
        (["--optimizer", "de", "--budget", "20"], "differential evolution needs 15 for 'pid'"),
    ],
)
def test_bad_tuning_input_exits_2_with_one_line(tmp_path, capsys, extra, message):
    mine = tmp_path / "mine.py"
    mine.write_text(USER)
    gains = tmp_path / "out" / "tuned.json"
    argv = ["tune", "--objective", "torque", "--gains", str(gains), "--quiet"]
    argv += [a.format(mine=mine) for a in extra]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not gains.parent.exists()


def test_tuned_command_evaluates_a_tuning(tmp_path, capsys, nested):
    gains = tmp_path / "tuned.json"
    gains.write_text(json.dumps(nested))
    out = tmp_path / "out"
    rc = cli.main(
        [
            "tuned",
            "--gains",
            str(gains),
            "--duration",
            "0.5",
            "--out",
            str(out),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "fair tuning (position error, trained on hold, 12 evaluations each)" in text
    runs = {r["name"] for r in json.loads((out / "metrics.json").read_text())["runs"]}
    assert {
        "paper_tuned_pid_position",
        "paper_tuned_fopid_position",
        "paper_model_based_mujoco",
    } <= runs
    assert cli.main(["tuned", "--gains", str(tmp_path / "none.json")]) == 2


def _drop(*keys):
    def edit(doc):
        for key in keys[:-1]:
            doc = doc[key]
        del doc[keys[-1]]

    return edit


def _set(value, *keys):
    def edit(doc):
        for key in keys[:-1]:
            doc = doc[key]
        doc[keys[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_drop("controllers", "fopid"), "general 'fopid' is not one of its controllers ['pid']"),
        (_drop("protocol", "trajectory"), "protocol: missing 'trajectory'"),
        (_set("many", "protocol", "budget"), "protocol: budget must be at least one evaluation"),
        (_set([], "controllers"), "controllers must be a table, got list"),
        (_set("nosuch(kp=1)", "controllers", "pid", "controller"), "controller 'pid': unknown"),
        (_set("x", "controllers", "pid", "gains", "kp"), "gain 'kp' must be a number or null"),
        (_set({"cost": {"median": 1.0}}, "comparisons", 0, "random_heldout_ratio"), "'cases'"),
        (_set({}, "comparisons", 0), "comparison 1: special_case None is not one of"),
    ],
)
def test_an_incomplete_gains_file_is_refused_before_any_run(
    tmp_path, capsys, monkeypatch, edit, message
):
    from maryland_mj.bench import runs

    def never(*args, **kwargs):
        raise AssertionError("simulated before the gains file was checked")

    monkeypatch.setattr(runs, "simulate", never)
    doc = json.loads(tuned_file("position").read_text())  # a file of before 0.2 (no physics)
    edit(doc)
    gains = tmp_path / "tuned.json"
    gains.write_text(json.dumps(doc))
    out = tmp_path / "out"
    argv = ["tuned", "--gains", str(gains), "--duration", "0.2", "--out", str(out), "--quiet"]
    assert cli.main([*argv, "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"tuned gains file {gains} is malformed: " in err[0], err
    assert message in err[0], err
    assert not out.exists()


def test_tuned_gains_with_a_key_missing_is_one_line(tmp_path, capsys, bad_input):
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps({"protocol": {"error": "speed"}, "controllers": {"pid": {}}}))
    bad_input(
        capsys,
        ["tuned", "--gains", str(path), "--out", str(tmp_path / "o")],
        "is malformed: missing",
        tmp_path / "o",
    )


def test_tuned_command_takes_the_rig_options_for_every_run(tmp_path, nested):
    gains = tmp_path / "tuned.json"
    gains.write_text(json.dumps(nested))
    out = tmp_path / "out"
    push = {"kind": "motor_torque", "shape": "step", "time": 0.2, "value": [0.1, 0.0, 0.0]}
    argv = ["tuned", "--gains", str(gains), "--trajectory", "hold", "--duration", "0.4"]
    argv += ["--integrator", "RK4", "--encoder-counts", "4096", "--disturbance", json.dumps(push)]
    argv += ["--deviation-from", "undisturbed", "--out", str(out), "--quiet", "--no-figures"]
    assert cli.main(argv) == 0
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert len(runs) == 7  # the two tuned controllers and the five references
    for run in runs:
        config = run["config"]
        assert config["integrator"] == "RK4" and config["sensors"]["encoder_counts"] == 4096
        assert config["disturbances"][0]["value"] == [0.1, 0.0, 0.0]
        assert len(run["metrics"]["disturbance_peak_deviation_rad"]) == 1


# ------------------------------------------------------------------- the committed tuning


def assert_reproduces(value, stored, doc, sensors=None):
    """Bit for bit under the engine that made `doc`, else to the cross-engine tolerance."""
    rtol = reproduction_rtol(doc.get("versions"), quantised=quantises(sensors))
    assert value == pytest.approx(stored, rel=rtol, abs=0.0)


@pytest.mark.parametrize("error", ["speed", "position"])
def test_committed_tuning_is_converged_nested_and_reproducible(error):
    doc = tuning.load(tuned_file(error))
    pid, fopid = doc["controllers"]["pid"], doc["controllers"]["fopid"]
    assert doc["protocol"]["error"] == error and doc["protocol"]["trajectory"] == "minjerk"
    assert fopid["train_cost"] <= pid["train_cost"] * (1 + NESTED_SLACK)
    for entry in (pid, fopid):
        assert entry["converged"]
        # No gain ever sits at a bound of its search range. With the position error the
        # FOPID's integral order runs to the top of PI^λD^μ's own range (λ → 2, the
        # family's definition, not a choice of box): reported, and nowhere else.
        flagged = set(entry["at_bound"])
        assert flagged <= ({"lam"} if (error, entry is fopid) == ("position", True) else set())
        for name in flagged:
            assert entry["gains"][name] > 0.98 * ORDER_RANGE[1]
        cand = candidate(entry["controller"], error)
        cost = TuningCost(
            cand.name,
            cand.fixed,
            cand.space,
            "minjerk",
            doc["protocol"]["cost"],
            tuning.protocol_settings(doc),
        )
        assert_reproduces(cost(cand.space.encode(entry["gains"])), entry["train_cost"], doc)


@pytest.mark.parametrize("error", ["speed", "position"])
def test_tuned_presets_are_the_committed_gains(error):
    doc = json.loads(tuned_file(error).read_text())
    for label, entry in doc["controllers"].items():
        preset = build_controller(f"tuned_{label}_{error}")
        cls_name, kwargs = parse_spec(entry["controller"])
        assert type(preset) is type(BUILTIN[cls_name](**kwargs))
        described = preset.describe()
        for k, v in entry["gains"].items():
            assert described[k] == v
        assert described["error"] == error


def test_committed_baseline_tuning_is_converged_reproducible_and_its_presets():
    """ctc, adrc and lqr tuned by the protocol (position error; they have no error signal
    of their own): converged, their training costs reproduced, and `tuned_{name}` built
    with exactly the tuned gains. The torque cost rewards the least feedback on top of
    the model (docs/controllers.md): lqr's angle and integral weights end at the bottom
    of their ranges, adrc at the top of ω_c (ω_c·Tc = 1, the sampled loop's limit) and
    the bottom of b0 — reported, and nowhere else."""
    doc = tuning.load(tuned_file("baselines"))
    assert sorted(doc["controllers"]) == ["adrc", "ctc", "lqr"]
    assert doc["protocol"]["trajectory"] == "minjerk" and doc["protocol"]["budget"] == 4000
    settings = tuning.protocol_settings(doc)
    for label, entry in doc["controllers"].items():
        assert entry["converged"], label
        expected = {"ctc": set(), "adrc": {"omega_c", "b0"}, "lqr": {"q_angle", "q_integral"}}
        assert set(entry["at_bound"]) == expected[label], label
        cand = candidate(entry["controller"], doc["protocol"]["error"])
        cost = TuningCost(cand.name, cand.fixed, cand.space, "minjerk", "torque", settings)
        assert_reproduces(cost(cand.space.encode(entry["gains"])), entry["train_cost"], doc)
        described = build_controller(f"tuned_{label}").describe()
        for name, value in entry["gains"].items():
            assert described[name] == value, (label, name)


def test_the_position_tuned_fopid_loses_the_jumps_to_its_gain_not_its_integral():
    """What docs/paper-reproduction.md §3 says of the ratio 0.017 on the paper trajectory:
    the FOPID's KP saturates the motors after each jump; its integral and anti-windup do
    not matter, its μ = 1.75 derivative is what brakes it."""
    tuned = build_controller("tuned_fopid_position").describe()
    gains = {k: tuned[k] for k in ("kp", "ki", "kd", "lam", "mu", "error", "method", "n")}

    def run(**change):
        m = compute_metrics(simulate(FOPID(**{**gains, **change}), "paper"))
        return sum(m["sse_torque"]), max(m["saturation_fraction"])

    sse, saturated = run()
    assert saturated > 0.03  # ±V_max for seconds after the jumps (4.9 % of the samples)
    assert run(ki=0.0)[0] == pytest.approx(sse, rel=1e-2)
    assert run(anti_windup=False)[0] == pytest.approx(sse, rel=1e-3)
    assert run(mu=1.0)[0] > 10 * sse


def test_a_tuning_on_a_rig_with_an_encoder_records_and_reproduces_it(tmp_path, capsys):
    rig = {"encoder_counts": 128}  # coarse: the quick tuning's soft PID must feel it
    protocol = Protocol(
        error="position", budget=8, starts=2, settings=RunSettings(sensors=rig), **FAST
    )
    doc = tune(["pid"], protocol, executor="sequential")
    assert doc["protocol"]["sensors"] == rig
    entry = doc["controllers"]["pid"]
    cand = candidate(entry["controller"], "position")
    x = cand.space.encode(entry["gains"])
    on_rig = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque", protocol.settings)
    ideal = TuningCost(cand.name, cand.fixed, cand.space, "hold", "torque")
    assert on_rig(x) == pytest.approx(entry["train_cost"], rel=1e-12)
    assert entry["train_metrics"]["cost"] == pytest.approx(entry["train_cost"], rel=1e-12)
    assert abs(ideal(x) / on_rig(x) - 1) > 1e-3  # the encoder is in the loop
    # `tuned` evaluates the tuning on the rig it was made on
    gains = tmp_path / "tuned.json"
    gains.write_text(json.dumps(doc))
    out = tmp_path / "out"
    argv = ["tuned", "--gains", str(gains), "--trajectory", "hold", "--duration", "0.3"]
    assert cli.main([*argv, "--out", str(out), "--quiet", "--no-figures"]) == 0
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert all(run["config"]["sensors"]["encoder_counts"] == 128 for run in runs)
    with pytest.raises(ValueError, match="encoder_counts must be a whole number"):
        Protocol(settings=RunSettings(sensors={"encoder_counts": 0}), **FAST).validate()


def test_a_start_that_diverged_is_saved_as_null_and_read_back_as_inf(tmp_path, nested):
    import copy

    doc = copy.deepcopy(nested)
    start = doc["controllers"]["fopid"]["starts"][-1]
    start["start_cost"] = math.inf  # its start point's run diverged
    start["improvements"] = [[1, math.inf], *start["improvements"]]
    path = tmp_path / "tuned.json"
    tuning.save(doc, path)

    def refuse(name):
        raise AssertionError(f"{name} in the file: not JSON")

    raw = json.loads(path.read_text(), parse_constant=refuse)  # strict JSON
    assert raw["controllers"]["fopid"]["starts"][-1]["start_cost"] is None
    back = tuning.load(path)["controllers"]["fopid"]["starts"][-1]
    assert back["start_cost"] == math.inf and back["improvements"][0] == [1, math.inf]
    assert back["improvements"][1:] == start["improvements"][1:]
    assert (
        tuning.load(path)["controllers"]["pid"]
        == json.loads(json.dumps(nested))["controllers"]["pid"]
    )


def test_a_tuning_that_cannot_be_written_after_its_searches_exits_1(tmp_path, capsys, monkeypatch):
    def broken(doc, path):
        raise ValueError("no room for it")

    monkeypatch.setattr(tuning, "save", broken)
    gains = tmp_path / "t.json"
    argv = ["tune", "--objective", "torque", "--controllers", "pid", "--error", "position"]
    argv += ["--budget", "4"]
    argv += ["--starts", "2", "--trajectory", "hold", "--heldout", "", "--random-heldout", "0"]
    argv += ["--executor"]
    argv += ["sequential", "--gains", str(gains), "--quiet", "--no-figures"]
    assert cli.main(argv) == 1  # the work was done: a failure, not bad input (2)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"maryland-bench: failed: writing the tuning to {gains} failed: no room for it"]


def test_a_tuning_without_figures_removes_the_old_convergence_plot(tmp_path):
    gains = tmp_path / "t[1].json"  # a name glob would misread
    plot = tmp_path / "t[1]_convergence.png"
    other = tmp_path / "t1_convergence.png"
    mine = tmp_path / "t[1].json.notes.png"
    argv = ["tune", "--objective", "torque", "--controllers", "pid", "--error", "position"]
    argv += ["--budget", "2", "--starts", "1", "--trajectory", "hold", "--heldout", ""]
    argv += ["--random-heldout", "0", "--executor", "sequential", "--gains", str(gains)]
    assert cli.main([*argv, "--quiet"]) == 0  # with its plot: one set
    assert plot.is_file()
    for path in (other, mine):
        path.write_text("the user's")
    assert cli.main([*argv, "--quiet", "--no-figures"]) == 0
    assert tuning.load(gains)["protocol"]["budget"] == 2
    assert not plot.exists()  # the earlier tuning's plot went with it
    assert other.read_text() == mine.read_text() == "the user's"  # never a file not ours
    names = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
    assert names == sorted([gains.name, other.name, mine.name])


@pytest.mark.parametrize("error", ["speed", "position"])
def test_committed_tuning_on_a_1024_count_encoder_is_converged_nested_and_reproducible(error):
    """The tuning behind README's "tuned on the rig" numbers (ideal sensors → encoder)."""
    doc = tuning.load(tuned_file(error).with_name(f"tuned_{error}_encoder1024.json"))
    rig = doc["protocol"]["sensors"]
    assert rig == {"encoder_counts": 1024}
    pid, fopid = doc["controllers"]["pid"], doc["controllers"]["fopid"]
    assert fopid["train_cost"] <= pid["train_cost"] * (1 + NESTED_SLACK)
    for entry in (pid, fopid):
        assert entry["converged"]
        # With the speed error neither wants a derivative of the differenced encoder
        # signal: the PID's KD and the FOPID's order μ end at the bottom of their ranges
        # (reported; D^0.02 is nearly a gain); nothing else binds.
        flagged = set(entry["at_bound"])
        if error == "speed":
            assert flagged <= {"kd" if entry is pid else "mu"}
            for name in flagged:  # at the lower end, in search coordinates
                scale, low, high = entry["bounds"][name]
                to = math.log10 if scale == "log" else float
                assert to(entry["gains"][name]) - to(low) < 0.01 * (to(high) - to(low))
        else:
            assert not flagged
        cand = candidate(entry["controller"], error)
        settings = tuning.protocol_settings(doc)
        cost = TuningCost(cand.name, cand.fixed, cand.space, "minjerk", "torque", settings)
        assert_reproduces(cost(cand.space.encode(entry["gains"])), entry["train_cost"], doc, rig)


def _scored_entries() -> set[tuple[str, str]]:
    """(tuning file name, entry label) of every committed score made from a tuning file,
    on every suite version."""
    scores = Path(__file__).resolve().parents[1] / "benchmarks" / "scores"
    out = set()
    for path in scores.rglob("*.json"):
        entry = json.loads(path.read_text()).get("entry") or {}
        if entry.get("file"):
            out.add((entry["file"], entry["controller"]))
    return out


BENCHMARK_TUNINGS = sorted(
    (Path(__file__).resolve().parents[1] / "maryland_mj" / "tuned").glob("benchmark_*.json")
)
"""The benchmark track's committed tunings (the score objective on the training split)."""


@pytest.mark.parametrize("path", BENCHMARK_TUNINGS, ids=lambda p: p.stem)
def test_committed_benchmark_tuning_is_converged_inside_its_space_and_reproducible(path):
    """Each score-tuned entry: converged (its best start stopped on its own criterion, the
    physics check within tolerance), no parameter at a bound but the orders' physical
    (0, 2), never worse than its hand-set start on the training split, nested families
    no worse than their special case; and its training cost is what the score's own
    function gives for it now."""
    from maryland_mj.experiments.tuning.objective import split_cost

    doc = tuning.load(path)
    protocol = doc["protocol"]
    assert protocol["cost"] == "score" and protocol["split"] == tuning.TRAIN_SPLIT
    scored = _scored_entries()
    for label, entry in doc["controllers"].items():
        # A number is published only when converged: an entry that did not converge is
        # kept as the record of what the budget gave, says why, and has no score.
        if not entry["converged"]:
            assert entry["notes"] or not all(s["converged"] for s in entry["starts"]), label
            assert (path.name, label) not in scored, (path.name, label)
            continue
        assert set(entry["at_bound"]) <= {"lam", "mu"}, (label, entry["at_bound"])
        handset = entry["starts"][0]["start_cost"]
        assert entry["train_cost"] <= handset, label
        assert entry["tuning_cost"]["evaluations"] == entry["evaluations"]
        assert sum(s["selected"] for s in entry["starts"]) == 1
    for pair in doc["comparisons"]:
        special, general = (doc["controllers"][pair[k]] for k in ("special_case", "general"))
        assert general["train_cost"] <= special["train_cost"] * (1 + NESTED_SLACK)
    assert any((path.name, label) in scored for label in doc["controllers"]), path.name
    label, entry = next(iter(doc["controllers"].items()))
    (again,) = split_cost(tuning.TRAIN_SPLIT, [entry["controller"]])
    assert_reproduces(again["cost"], entry["train_cost"], doc, sensors={"encoder_counts": 1})


def test_a_committed_tuning_is_found_by_its_name_from_any_folder(tmp_path, monkeypatch):
    """`score NAME.json:LABEL` and `learn --base NAME.json:LABEL` take a committed tuning
    by its file name alone, as a committed policy is taken by its name."""
    from maryland_mj.documents import shipped_file
    from maryland_mj.experiments.tuning import tuned_entry

    committed = shipped_file("tuned", "benchmark_seed0.json")
    monkeypatch.chdir(tmp_path)
    assert tuned_entry("benchmark_seed0.json:stiff_pid") == tuned_entry(f"{committed}:stiff_pid")
    with pytest.raises(ValueError, match=r"tuned gains file nosuch\.json not found"):
        tuned_entry("nosuch.json:stiff_pid")
    (tmp_path / "benchmark_seed0.json").write_text("{}")  # a file here is the one meant
    with pytest.raises(ValueError, match=r"benchmark_seed0\.json is malformed"):
        tuned_entry("benchmark_seed0.json:stiff_pid")


def test_the_physics_check_tolerance_knows_the_splits_rig():
    """The score objective's splits run a rig task (encoder, PWM): its physics check
    allows the quantised tolerance; the paper objectives on ideal sensors do not."""
    from maryland_mj.bench import accuracy
    from maryland_mj.experiments.tuning.evaluation import _quantised

    assert _quantised(Protocol())  # maryland-train-v1 and -validation-v1 have a rig task
    assert not _quantised(Protocol(**FAST))
    rig = RunSettings(sensors={"encoder_counts": 4096})
    assert _quantised(Protocol(settings=rig, **FAST))
    assert accuracy.QUANTISED_RTOL > accuracy.RTOL


def test_a_tuning_label_may_hold_colons(tmp_path):
    """`TUNING.json:mine.py:MyPD` (docs/controllers.md): the label is everything after the
    file's name, a user's file:Class included."""
    import json

    from maryland_mj.documents import shipped_file
    from maryland_mj.experiments.tuning import tuned_entry

    doc = json.loads(shipped_file("tuned", "benchmark_seed0.json").read_text())
    doc["controllers"] = {"mine.py:MyPD": doc["controllers"]["stiff_pid"]}
    doc["comparisons"] = []  # they named the file's other labels
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(doc))
    spec, entry = tuned_entry(f"{path}:mine.py:MyPD")
    assert spec == doc["controllers"]["mine.py:MyPD"]["controller"]
    assert entry["controller"] == "mine.py:MyPD"
    assert tuned_entry(str(path))[0] == spec  # one controller: the label may be left out
