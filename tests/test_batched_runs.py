"""Sets of runs in batches: `execute_many`, `batch_plan` and `run_all` give each config
the record `execute` gives it alone, and a batch that fails past its runs fails only
its guilty run."""

from __future__ import annotations

import pytest

from maryland_mj import Params, simulation
from maryland_mj.bench import runs as runs_module
from maryland_mj.bench.runs import (
    RunConfig,
    batch_plan,
    execute,
    execute_grouped,
    execute_many,
    run_all,
)
from maryland_mj.simulation import RunSettings

BOMB = """
import os
from maryland_mj.controllers import PID

class Bomb(PID):
    '''A PID (batched with its kind) that fails as it is reset when told to.'''

    def __init__(self, kp=20.0, ki=0.0, kd=0.5, error="position", how="none"):
        if how == "refuse":
            raise ValueError("gains this class refuses")
        super().__init__(kp, ki, kd, error=error)
        self.how = how

    def reset(self, control_period, v_max):
        super().reset(control_period, v_max)
        if self.how == "exit":
            raise SystemExit("bye")
        if self.how == "die":
            os._exit(3)
"""


@pytest.fixture
def bomb(tmp_path):
    path = tmp_path / "bomb.py"
    path.write_text(BOMB)
    return path


def _same(got, want) -> None:
    """`got` is `want` but for the wall times."""
    assert got.config == want.config
    assert (got.status, got.reason, got.messages) == (want.status, want.reason, want.messages)
    assert got.metrics == want.metrics  # bit for bit: floats compared exactly


def _batch_sizes(monkeypatch) -> list[int]:
    sizes, real = [], simulation.simulate_batch

    def spy(controllers, *args, **kwargs):
        sizes.append(len(controllers))
        return real(controllers, *args, **kwargs)

    monkeypatch.setattr(runs_module, "simulate_batch", spy)
    return sizes


def test_execute_many_gives_every_config_the_record_of_execute(monkeypatch):
    short = RunSettings(duration=0.3)
    wild = Params().replace(motor={"v_max": 1e6})
    configs = [
        RunConfig("pid", "paper", short),
        RunConfig("pid(kp=4000.0, ki=100.0, kd=2.0, error='position')", "minjerk", short),
        RunConfig("fopid", "paper", short.replace(params=Params(m_p=2 * Params().m_p))),
        RunConfig("fopid(method='gl', memory=50)", "paper", short),
        RunConfig("pid(kp=1000.0, ki=0.0, kd=-10.0)", "hold", short.replace(params=wild)),
        RunConfig("pid", "paper", short.replace(noise={"theta": 1e-4, "seed": 3})),
        RunConfig("pid", "paper", short.replace(plant="decoupled", integrator=None)),
        RunConfig("pid", "paper", short.replace(duration=0.2)),  # another length
        RunConfig(
            "pid",
            "paper",
            short.replace(
                disturbances=(
                    {
                        "kind": "motor_torque",
                        "shape": "step",
                        "time": 0.1,
                        "value": [0.01, 0.0, 0.0],
                    },
                )
            ),
            deviation_from="undisturbed",
        ),
    ]
    sizes = _batch_sizes(monkeypatch)
    got = execute_many(configs)
    assert sizes == [9]  # every MuJoCo run (and a twin), whatever its conditions; not the decoupled
    assert [r.status for r in got] == ["ok"] * 4 + ["failed"] + ["ok"] * 4
    assert "diverged" in got[4].reason
    for record, config in zip(got, configs, strict=True):
        _same(record, execute(config))


def test_the_plan_batches_runs_that_share_a_lockstep_key_and_keeps_the_others_alone():
    short = RunSettings(duration=0.3)
    configs = [RunConfig(f"pid(kp={kp})", "paper", short) for kp in (10.0, 20.0, 30.0, 40.0, 50.0)]
    configs += [
        RunConfig("pid", "paper", short.replace(control_period=0.002)),
        RunConfig("pid(kp=5.0)", "paper", short.replace(control_period=0.002)),
        RunConfig("pid", "paper", short.replace(sensors={"encoder_counts": 1024})),
        RunConfig("no_such_controller", "paper", short),  # fails alone, in its run
    ]
    # The encoder's run shares the batch of its physics; the unknown spec runs alone.
    assert batch_plan(configs, workers=1) == [[0, 1, 2, 3, 4, 7], [5, 6], [8]]
    # Several workers: one run per task, which the pool balances (docs/batching.md).
    assert batch_plan(configs, workers=2) == [[i] for i in range(len(configs))]
    many = [RunConfig(f"pid(kp={kp})", "paper", short) for kp in range(1, 71)]
    assert [len(t) for t in batch_plan(many, workers=1)] == [24, 23, 23]  # BATCH_MAX 32


def test_a_batch_raising_past_its_runs_fails_only_the_guilty_run(bomb, monkeypatch):
    short = RunSettings(duration=0.2)
    configs = [
        RunConfig(f"{bomb}:Bomb", "paper", short),
        RunConfig(f"{bomb}:Bomb(how='exit')", "paper", short),
        RunConfig(f"{bomb}:Bomb(kp=30.0)", "paper", short),
    ]
    sizes = _batch_sizes(monkeypatch)
    got = execute_many(configs)
    assert sizes == [3]  # tried as one batch, which SystemExit ended
    assert [r.status for r in got] == ["ok", "failed", "ok"]
    assert got[1].reason == "SystemExit: bye"
    for record, config in zip(got, configs, strict=True):
        _same(record, execute(config))


def test_a_run_whose_controller_does_not_build_fails_alone_in_its_batch(bomb, monkeypatch):
    short = RunSettings(duration=0.2)
    configs = [
        RunConfig(f"{bomb}:Bomb", "paper", short),
        RunConfig(f"{bomb}:Bomb(how='refuse')", "paper", short),  # parses; its build refuses
        RunConfig(f"{bomb}:Bomb(kp=30.0)", "paper", short),
    ]
    sizes = _batch_sizes(monkeypatch)
    got = execute_many(configs)
    assert sizes == [2]  # the others still share their batch
    assert [r.status for r in got] == ["ok", "failed", "ok"]
    assert got[1].reason == "ValueError: gains this class refuses" and got[1].cause == "refused"
    for record, config in zip(got, configs, strict=True):
        _same(record, execute(config))


def test_each_run_builds_its_controller_once(monkeypatch):
    from maryland_mj.bench.registry import ControllerSpec

    builds, real = [], ControllerSpec.build
    monkeypatch.setattr(ControllerSpec, "build", lambda self: builds.append(self) or real(self))
    short = RunSettings(duration=0.2)
    push = short.replace(
        disturbances=(
            {"kind": "motor_torque", "shape": "step", "time": 0.1, "value": [0.01, 0.0, 0.0]},
        )
    )
    spec = ControllerSpec.parse("stiff_pid")
    configs = [
        RunConfig(spec, "paper", short, "a"),
        RunConfig(spec, "helix", short, "b"),
        RunConfig(spec, "paper", push, "c", deviation_from="undisturbed"),  # and its twin
    ]
    assert [r.status for r in execute_many(configs)] == ["ok"] * 3
    assert len(builds) == 4


def test_a_batch_whose_process_dies_is_split_until_only_the_guilty_run_fails(bomb):
    short = RunSettings(duration=0.2)
    configs = [
        RunConfig(f"{bomb}:Bomb(kp={kp}, how={how!r})", "paper", short)
        for kp, how in [(10.0, "none"), (20.0, "die"), (30.0, "none"), (40.0, "none")]
    ]
    assert batch_plan(configs, workers=1) == [[0, 1, 2, 3]]
    got = run_all(configs, jobs=1, progress=False)
    assert [r.status for r in got] == ["ok", "failed", "ok", "ok"]
    assert got[1].reason == "WorkerDied: its worker process died (exited with status 3)"
    assert got[1].cause == "lost"
    for i in (0, 2, 3):
        _same(got[i], execute(configs[i]))


def test_groups_share_batches_on_one_worker_and_stay_whole_on_several(counting_workers):
    """A tuning's points (`execute_grouped`): one worker batches them all together; on
    several, each point's runs are a task, as one worker would plan them."""
    short = RunSettings(duration=0.2)
    groups = [
        [RunConfig("pid", "paper", short, "a"), RunConfig("pid", "helix", short, "b")],
        [RunConfig("fopid", "paper", short, "c")],
        [RunConfig("pid", "paper", short.replace(plant="decoupled", integrator=None), "d")],
    ]
    alone = [[execute(c) for c in group] for group in groups]
    for workers, tasks in [(1, [3, 1]), (2, [2, 1, 1])]:
        counting = counting_workers(workers)
        got = execute_grouped(groups, workers=counting)
        assert sorted(counting.tasks, reverse=True) == tasks
        for records, want in zip(got, alone, strict=True):
            for record, expected in zip(records, want, strict=True):
                _same(record, expected)
