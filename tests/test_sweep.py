"""The sweep engine and sweep files: executors agree bit for bit, failures are reported,
sweeps resume (recomputing what other code computed), and a sweep file is checked before
any case runs: bad input is one line on stderr, and destroys nothing."""

import json

import pytest

from maryland_mj import cli
from maryland_mj.bench.outputs import MANIFEST
from maryland_mj.bench.report import summary_rows
from maryland_mj.bench.runs import RunConfig, execute
from maryland_mj.experiments import sweep, sweep_file
from maryland_mj.experiments.studies import STUDIES
from maryland_mj.experiments.sweep import Case, CaseStore, run_sweep
from maryland_mj.experiments.sweep_file import load_sweep_file

KILLER = '''
import os
from pathlib import Path
import numpy as np
from maryland_mj.controllers import Controller

class KillOnce(Controller):
    """Kills its worker process the first time it runs (a lost worker), then works."""
    def __init__(self, marker=""):
        self.marker = Path(marker)
    def update(self, obs):
        if not self.marker.exists():
            self.marker.write_text("x")
            os._exit(3)
        return np.zeros(3)

class KillAlways(Controller):
    def update(self, obs):
        os._exit(3)
'''


def small_cases(extra=()):
    specs = [
        RunConfig.of(controller="stiff_pid", trajectory="helix", duration=0.3),
        RunConfig.of(
            controller="PID(kp=100, kd=2, error=position)", trajectory="helix", duration=0.3
        ),
        RunConfig.of(
            controller="stiff_pid", trajectory="helix", duration=0.3, control_period=0.002
        ),
        RunConfig.of(
            controller="pid",
            trajectory="helix",
            duration=0.3,
            noise={"theta": 1e-3, "omega": 1e-2, "seed": 4},
        ),
        *extra,
    ]
    return [Case(s, {"i": i}) for i, s in enumerate(specs)]


def metrics_of(entries):
    return [(e["name"], e["status"], json.dumps(e["metrics"], sort_keys=True)) for e in entries]


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    store = tmp_path_factory.mktemp("seq") / "cases.jsonl"
    return run_sweep(small_cases(), store, executor="sequential")


def test_process_pool_is_bit_identical(sequential, tmp_path):
    pool = run_sweep(small_cases(), tmp_path / "c.jsonl", executor="process", jobs=2)
    assert metrics_of(pool) == metrics_of(sequential)
    assert all(e["status"] == "ok" for e in pool)


def test_dask_local_cluster_is_bit_identical(sequential, tmp_path, dask_scheduler):
    out = run_sweep(small_cases(), tmp_path / "c.jsonl", executor="dask", address=dask_scheduler)
    assert metrics_of(out) == metrics_of(sequential)


def test_failing_case_is_reported_not_dropped(tmp_path):
    bad = RunConfig.of(
        controller="PID(kp=1e4, error=speed)",
        trajectory="hold",
        duration=0.5,
        params={"motor": {"v_max": 1e7}, "m_p": 0.2},
    )
    cases = [*small_cases()[:1], Case(bad, {"i": "bad"})]
    out = run_sweep(cases, tmp_path / "c.jsonl", executor="sequential")
    assert [e["status"] for e in out] == ["ok", "failed"]
    assert "diverged" in out[1]["reason"] and out[1]["metrics"] == {}


def test_interrupted_sweep_resumes_without_recomputing(tmp_path, monkeypatch):
    store = tmp_path / "c.jsonl"
    cases = small_cases()

    def stop_after_two(done, total, entry):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(cases, store, executor="sequential", progress=stop_after_two)
    assert len(CaseStore(store).load()) == 2  # kept what finished
    calls = []
    real = sweep.case_result  # what a sweep keeps of each run it computes
    monkeypatch.setattr(
        sweep, "case_result", lambda record: calls.append(record.config.name) or real(record)
    )
    out = run_sweep(cases, store, executor="sequential")
    assert sorted(calls) == sorted([cases[2].config.name, cases[3].config.name])
    assert [e["index"] for e in out] == [0, 1, 2, 3]
    with store.open("a") as fh:  # a torn last line (crash mid-write) is ignored
        fh.write('{"key": "abc", "ind')
    assert len(CaseStore(store).load()) == 4


def test_lost_worker_is_retried_once(tmp_path):
    module = tmp_path / "killers.py"
    module.write_text(KILLER)
    marker = tmp_path / "marker"
    once = RunConfig.of(
        controller=f"{module}:KillOnce(marker='{marker}')", trajectory="hold", duration=0.05
    )
    always = RunConfig.of(controller=f"{module}:KillAlways", trajectory="hold", duration=0.05)
    out = run_sweep(
        [Case(once, {}), Case(always, {})], tmp_path / "c.jsonl", executor="process", jobs=1
    )
    # The pool breaks for both; each is rerun alone: KillOnce works, KillAlways dies again.
    assert out[0]["status"] == "ok"
    assert out[1]["status"] == "failed" and out[1]["name"] == always.name
    assert out[1]["reason"] == "WorkerDied: its worker process died (exited with status 3)"


def test_sweep_file_and_cli(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(
        'name = "tiny"\ntrajectory = "helix"\nduration = 0.2\n'
        'controllers = ["stiff_pid", "pid"]\n'
        '[grid]\n"params.m_p" = [0.2, 0.4]\n"noise.theta" = [0.0, 0.001]\n'
    )
    study = load_sweep_file(path)
    assert len(study.cases) == 8
    assert study.cases[-1].labels == {"params.m_p": 0.4, "noise.theta": 0.001, "controller": "pid"}
    assert study.cases[-1].config.settings.params.m_p == 0.4
    rc = cli.main(
        ["sweep", str(path), "--out", str(tmp_path / "out"), "--executor", "sequential", "--quiet"]
    )
    assert rc == 0
    folder = tmp_path / "out" / "tiny"
    summary = json.loads((folder / "summary.json").read_text())
    assert len(summary["summary"]) == 8 and (folder / "tiny.png").is_file()
    assert len((folder / "cases.jsonl").read_text().splitlines()) == 8
    path.write_text('controllers = ["pid"]\n[grid]\n"gains" = [1]\n')
    with pytest.raises(ValueError, match="cannot sweep 'gains'"):
        load_sweep_file(path)
    path.write_text("controllers = []\n")
    with pytest.raises(ValueError, match="'controllers' must be a list of controller specs"):
        load_sweep_file(path)


def test_builtin_studies_are_well_formed():
    sizes = {name: len(build().cases) for name, build in STUDIES.items()}
    assert sizes == {
        "payload": 30,
        "noise": 16,
        "mismatch": 27,
        "sampling": 18,
        "convergence": 300,
        "disturbance": 18,
        "friction": 24,
        "sensors": 48,
    }
    mismatch = STUDIES["mismatch"]()
    case = next(c for c in mismatch.cases if c.labels["plant"] == "Kt +20%")
    assert case.config.settings.params.motor.kt == pytest.approx(0.114)
    assert case.config.settings.nominal_params.motor.kt == pytest.approx(0.095)


def test_summary_rows_handle_failures():
    rows = summary_rows(
        [{"name": "x", "status": "failed", "reason": "r", "labels": {"a": 1}, "metrics": {}}]
    )
    assert rows[0]["sse_torque"] is None and rows[0]["a"] == 1


def test_disturbance_and_sensor_studies_run_and_summarise():
    from maryland_mj.bench.runs import execute
    from maryland_mj.experiments.studies import DISTURBANCE_TIME
    from maryland_mj.experiments.sweep import validate_cases

    for name in ("disturbance", "sensors"):
        validate_cases(STUDIES[name]().cases)
    study = STUDIES["disturbance"](duration=DISTURBANCE_TIME + 0.5)
    cases = [c for c in study.cases if c.labels["controller"] == "tuned_fopid_position"]
    entries = []
    for case in cases:
        record = execute(case.config)
        entries.append({**record.to_json(), "labels": case.labels})
    rows = summary_rows(entries)
    assert [r["disturbance"] for r in rows] == list(
        dict.fromkeys(c.labels["disturbance"] for c in study.cases)
    )
    for row, entry in zip(rows, entries, strict=True):
        peak = max(max(d) for d in entry["metrics"]["disturbance_peak_deviation_rad"])
        assert row["disturbance_peak_deviation_rad"] == pytest.approx(peak)
        assert row["disturbance_peak_deviation_rad"] > 1e-4  # each disturbance moved the joints
        assert row["iae_angle"] == pytest.approx(sum(entry["metrics"]["iae_angle"]))


def test_sigterm_in_a_sequential_sweep_stores_no_failed_case(tmp_path, capsys, monkeypatch):
    """SIGTERM in an in-process case stops the sweep (143): the case is not stored as
    failed, so the next resume runs it; nor is the other case, which shares its batch
    (the same physics) and so had not finished either. (Built-in controllers run in this
    process when sequential; a user's file runs in a worker.)"""
    import os
    import signal

    case_result = sweep.case_result

    def terminated(record):  # the signal arrives while the batch's records are made here
        os.kill(os.getpid(), signal.SIGTERM)
        return case_result(record)

    monkeypatch.setattr(sweep, "case_result", terminated)
    path = tmp_path / "s.toml"
    path.write_text('name = "t"\nduration = 0.05\ncontrollers = ["pid", "fopid"]\n')
    out = tmp_path / "o"
    argv = ["sweep", str(path), "--out", str(out), "--executor", "sequential", "--quiet"]
    assert cli.main(argv) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == "maryland-bench: terminated"
    stored = out / "t" / "cases.jsonl"
    assert not stored.exists() or not stored.read_text().strip()


class _Future:
    def __init__(self, key, result=None, error=None):
        self.key, self._result, self._error = key, result, error
        self.status = "error" if error else "finished"

    def result(self):
        return self._result

    def exception(self):
        return self._error


class _Client:
    """A stand-in `distributed.Client` whose workers all die (KilledWorker), or not."""

    def __init__(self, dies: bool):
        self.dies = dies

    def submit(self, fun, config, key, **kwargs):
        if self.dies:
            from types import SimpleNamespace

            from distributed import KilledWorker

            worker = SimpleNamespace(address="tcp://127.0.0.1:1")
            return _Future(key, error=KilledWorker(key, worker, 3))
        return _Future(key, result=fun(config))

    def cancel(self, futures):
        pass

    def nthreads(self):
        return {"tcp://127.0.0.1:1": 1}


def test_a_case_whose_dask_worker_died_is_rerun_on_resume(tmp_path, monkeypatch):
    """As with the process executor: a lost worker is no verdict on the case."""
    import contextlib

    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "as_completed", iter)
    client = _Client(dies=True)
    monkeypatch.setattr(sweep, "dask_client", lambda address: contextlib.nullcontext(client))
    cases, store, notices = small_cases()[:1], tmp_path / "c.jsonl", []
    first = run_sweep(cases, store, executor="dask", address="tcp://x:1")
    assert first[0]["status"] == "failed" and first[0]["reason"].startswith("WorkerDied")
    client.dies = False
    again = run_sweep(cases, store, executor="dask", address="tcp://x:1", notice=notices.append)
    assert again[0]["status"] == "ok"
    assert notices == [
        "0 stored case(s) reused; 1 stored case(s) rerun (computed by other code, or failed)"
    ]


class _Picky(_Client):
    """A stand-in client on one worker thread whose tasks die when they hold `guilty`."""

    def __init__(self, guilty: str):
        super().__init__(dies=False)
        self.guilty, self.sizes = guilty, []

    def submit(self, fun, configs, key, **kwargs):
        self.sizes.append(len(configs))
        self.dies = any(c.name == self.guilty for c in configs)
        return super().submit(fun, configs, key, **kwargs)


def test_a_dask_batch_that_dies_is_split_until_only_the_guilty_case_fails(tmp_path, monkeypatch):
    import contextlib

    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "as_completed", iter)
    cases = small_cases()[:2]
    cases.append(Case(RunConfig.of(controller="pid", trajectory="circle", duration=0.3)))
    client = _Picky(cases[1].config.name)
    monkeypatch.setattr(sweep, "dask_client", lambda address: contextlib.nullcontext(client))
    out = run_sweep(cases, tmp_path / "c.jsonl", executor="dask", address="tcp://x:1")
    assert client.sizes == [3, 1, 1, 1]  # one batch on the one thread, then case by case
    assert [e["status"] for e in out] == ["ok", "failed", "ok"]
    assert out[1]["reason"].startswith("WorkerDied")
    assert out[0]["metrics"] == sweep.case_result(execute(cases[0].config))["metrics"]


def test_a_bad_executor_with_fresh_destroys_nothing(tmp_path, capsys):
    """--fresh empties the store only once the executor is ready; no folder is made for
    a command refused as bad input."""
    out = tmp_path / "o"
    folder = out / "noise"
    folder.mkdir(parents=True)
    (folder / "cases.jsonl").write_text('{"key": "k", "status": "ok"}\n')
    argv = ["study", "noise", "--out", str(out), "--executor", "dask", "--quiet"]
    assert cli.main([*argv, "--fresh"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "needs a scheduler address" in lines[0], lines
    assert (folder / "cases.jsonl").read_text() == '{"key": "k", "status": "ok"}\n'
    other = tmp_path / "other"
    assert cli.main(["study", "noise", "--out", str(other), "--executor", "dask"]) == 2
    assert not other.exists()


HELPED = """
from maryland_mj.controllers import JointController
from {package}.gains import KP

class P(JointController):
    def update(self, obs):
        return KP * (obs.theta_des - obs.theta) + obs.voltage_ff
"""


@pytest.mark.parametrize("named", ["module", "file"])
def test_resume_follows_the_modules_a_controller_imports(tmp_path, monkeypatch, capsys, named):
    """Editing the controller's module (named as package.module:Class) or a helper it
    imports (even a constant) makes a resume rerun the case, not reuse its old numbers."""
    package = f"fp_{named}_{tmp_path.name}".replace("-", "_")
    (tmp_path / package).mkdir()
    (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / package / "gains.py").write_text("KP = 300.0\n")
    (tmp_path / package / "ctl.py").write_text(HELPED.format(package=package))
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = f"{package}.ctl:P" if named == "module" else f"{tmp_path / package / 'ctl.py'}:P"
    path = tmp_path / "s.toml"
    path.write_text(f'name = "h"\nduration = 0.05\ncontrollers = ["{spec}"]\n')
    argv = ["sweep", str(path), "--out", str(tmp_path / "o"), "--executor", "sequential"]
    argv += ["--quiet", "--no-figures"]
    assert cli.main(argv) == 0
    assert cli.main(argv) == 0
    assert "1 stored case(s) reused; 0 stored case(s) rerun" in capsys.readouterr().err
    edited = "gains.py" if named == "file" else "ctl.py"
    target = tmp_path / package / edited
    target.write_text(target.read_text() + "# retuned\n")
    assert cli.main(argv) == 0
    assert "0 stored case(s) reused; 1 stored case(s) rerun" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "o" / "h").iterdir() if p.name != MANIFEST) == [
        "cases.jsonl",
        "summary.csv",
        "summary.json",
    ]


def test_an_old_figure_never_stays_beside_new_numbers(tmp_path, capsys, monkeypatch):
    from maryland_mj.experiments.study import Study

    path = tmp_path / "grid.toml"
    path.write_text('name = "tiny"\ntrajectory = "hold"\nduration = 0.1\ncontrollers = ["pid"]\n')
    out = tmp_path / "out"
    argv = ["sweep", str(path), "--out", str(out), "--executor", "sequential", "--quiet"]
    assert cli.main(argv) == 0
    folder = out / "tiny"
    assert (folder / "tiny.png").is_file()
    old = {name: (folder / name).read_bytes() for name in ("summary.json", "tiny.png")}

    def broken(self, rows, target):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Study, "plot", broken)  # the plot fails: the old summary and plot stay
    path.write_text(path.read_text() + "[grid]\ncontrol_period = [0.001, 0.002]\n")
    assert cli.main(argv) == 1
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "maryland-bench: failed: [Errno 28] No space left on device"
    )
    assert {name: (folder / name).read_bytes() for name in old} == old
    assert sorted(p.name for p in folder.iterdir() if p.name != MANIFEST) == [
        "cases.jsonl",
        "summary.csv",
        *old,
    ]
    monkeypatch.undo()
    assert cli.main([*argv, "--no-figures"]) == 0  # new numbers: the old plot goes
    summary = json.loads((folder / "summary.json").read_text())
    assert len(summary["summary"]) == 2
    assert sorted(p.name for p in folder.iterdir() if p.name != MANIFEST) == [
        "cases.jsonl",
        "summary.csv",
        "summary.json",
    ]


def _refused(capsys, argv, message, out) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()
    return err[0]


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        (f'name = "{"n" * 201}"\n', "name has 201 characters, over the limit of 200"),
        (
            'controllers = ["stiff_pid", "PID(kp=3)", " stiff_pid "]\n',
            "cases 'g_stiff_pid' and 'g_stiff_pid' compute the same run",
        ),
        (
            "[grid]\ncontrol_period = [0.002, 0.001, 2e-3]\n",
            "cases 'g_control_period0.002_pid' and 'g_control_period0.002_pid' compute",
        ),
        (
            '[grid]\n"noise.theta" = [0, 0.0]\n',
            "cases 'g_noise.theta0_pid' and 'g_noise.theta0.0_pid",
        ),
        ('[grid]\n"params.m_p" = [0.2, 1e-19]\n', "run 'g_params.m_p1e-19_pid': MuJoCo cannot"),
    ],
)
def test_a_sweep_file_that_cannot_run_as_written_is_one_line_naming_it(
    tmp_path, capsys, lines, message
):
    path = tmp_path / "g.toml"
    head = 'trajectory = "hold"\nduration = 0.1\n'
    if "controllers" not in lines:
        head += 'controllers = ["pid"]\n'
    path.write_text(head + lines)
    out = tmp_path / "out"
    argv = ["sweep", str(path), "--out", str(out), "--executor", "sequential", "--quiet"]
    assert _refused(capsys, argv, message, out).startswith(f"maryland-bench: error: {path}: ")


def test_a_controller_listed_twice_in_a_study_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["study", "convergence", "--controllers", "PID(kp=2),PID( kp = 2.0 )", "--out"]
    argv += [str(out), "--duration", "0.1", "--executor", "sequential", "--quiet"]
    _refused(capsys, argv, "compute the same run (a controller or a grid value listed twice)", out)


def test_a_malformed_stored_entry_is_one_line_and_its_case_rerun(tmp_path, capsys):
    path = tmp_path / "g.toml"
    path.write_text(
        'name = "g"\ntrajectory = "hold"\nduration = 0.1\ncontrollers = ["pid"]\n'
        "[grid]\ncontrol_period = [0.001, 0.002]\n"
    )
    out = tmp_path / "out"
    argv = ["sweep", str(path), "--out", str(out), "--executor", "sequential", "--quiet"]
    assert cli.main([*argv, "--no-figures"]) == 0
    store = out / "g" / "cases.jsonl"
    first, second = store.read_text().splitlines()
    edited = json.loads(second)
    edited["metrics"]["sse_torque"] = "lots"  # a hand edit the summary cannot read
    store.write_text(f"{first}\n[1, 2]\n{json.dumps(edited)}\n")
    capsys.readouterr()
    assert cli.main([*argv, "--no-figures"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"2 malformed line(s) in {store} ignored (their cases are rerun)",
        "1 stored case(s) reused; 1 stored case(s) rerun (computed by other code, or failed)",
    ], err
    rows = json.loads((out / "g" / "summary.json").read_text())["summary"]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert rows[1]["sse_torque"] == sum(json.loads(second)["metrics"]["sse_torque"])


# ----------------------------- resuming: stale results, --fresh, a lost worker, a torn line


SWEEP = """name = "grid"
trajectory = "hold"
duration = 0.1
controllers = ["stiff_pid"]
[grid]
"params.m_p" = {masses}
"""


def _sequential_sweep(path, out) -> list[str]:
    """The command line of a quiet sweep run case by case in this process."""
    quiet = ("--executor", "sequential", "--quiet", "--no-figures")
    return ["sweep", str(path), "--out", str(out), *quiet]


def test_resume_recomputes_what_other_code_computed(tmp_path, monkeypatch, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP.format(masses="[0.2, 0.3]"))
    argv = _sequential_sweep(path, tmp_path / "o")
    assert cli.main(argv) == 0
    calls = []
    real = sweep.case_result  # what a sweep keeps of each run it computes
    monkeypatch.setattr(
        sweep, "case_result", lambda record: calls.append(record.config.name) or real(record)
    )
    # Adding a grid value computes only the new case: keys hold no position.
    path.write_text(SWEEP.format(masses="[0.2, 0.25, 0.3]"))
    assert cli.main(argv) == 0
    assert calls == ["grid_params.m_p0.25_stiff_pid"]
    assert "2 stored case(s) reused; 0 stored case(s) rerun" in capsys.readouterr().err
    # Other code (a changed fingerprint): every stored case is recomputed, and it says so.
    monkeypatch.setattr(sweep, "case_fingerprint", lambda spec: "other-code")
    calls.clear()
    assert cli.main(argv) == 0
    assert len(calls) == 3
    assert "0 stored case(s) reused; 3 stored case(s) rerun" in capsys.readouterr().err
    entries = [json.loads(x) for x in (tmp_path / "o/grid/cases.jsonl").read_text().splitlines()]
    assert {e["code"] for e in entries[-3:]} == {"other-code"}
    assert all(e["version"] for e in entries)


def test_fresh_with_a_typo_destroys_nothing(tmp_path, capsys, bad_input):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP.format(masses="[0.2]"))
    argv = _sequential_sweep(path, tmp_path / "o")
    assert cli.main(argv) == 0
    store = tmp_path / "o/grid/cases.jsonl"
    kept = store.read_bytes()
    path.write_text(SWEEP.format(masses="[0.2]").replace("stiff_pid", "stiff_pdi"))
    bad_input(capsys, [*argv, "--fresh"], "unknown controller 'stiff_pdi'")
    assert store.read_bytes() == kept


def test_a_sweep_case_that_kills_its_worker_is_named_and_retried_on_resume(
    tmp_path, user_controllers
):
    path = tmp_path / "s.toml"
    path.write_text(
        f'name = "k"\ntrajectory = "hold"\nduration = 0.1\n'
        f'controllers = ["stiff_pid", "{user_controllers}:Killer", "pid"]\n'
    )
    argv = [
        "sweep",
        str(path),
        "--out",
        str(tmp_path / "o"),
        "--jobs",
        "2",
        "--quiet",
        "--no-figures",
    ]
    assert cli.main(argv) == 1
    summary = json.loads((tmp_path / "o/k/summary.json").read_text())["summary"]
    status = {row["name"]: (row["status"], row["reason"]) for row in summary}
    assert status["k_stiff_pid"][0] == status["k_pid"][0] == "ok"
    assert status["k_Killer"][0] == "failed" and "exited with status 3" in status["k_Killer"][1]
    # A lost worker is no result: the next run tries the case again.
    store = CaseStore(tmp_path / "o/k/cases.jsonl")
    before = len(store.path.read_text().splitlines())
    assert cli.main(argv) == 1
    assert len(store.path.read_text().splitlines()) == before + 1


def test_torn_line_does_not_swallow_the_next_entry(tmp_path):
    store = CaseStore(tmp_path / "c.jsonl")
    store.append({"key": "a", "status": "ok"})
    with store.path.open("a") as fh:
        fh.write('{"key": "b", "sta')  # a kill mid-write
    store.repair()
    store.append({"key": "c", "status": "ok"})
    assert set(store.load()) == {"a", "c"}


# ------------------------------------------------ a sweep file checked before any case runs


@pytest.mark.parametrize("name", ["../../escape", "/tmp/escape", "a/b", ".hidden", ""])
def test_sweep_name_must_be_a_plain_folder_name(tmp_path, capsys, name, bad_input):
    path = tmp_path / "s.toml"
    path.write_text(f'name = "{name}"\ncontrollers = ["pid"]\n')
    out = tmp_path / "o"
    bad_input(
        capsys,
        ["sweep", str(path), "--out", str(out), "--quiet"],
        "name must be a plain folder name",
        out,
        tmp_path.parent / "escape",
    )


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        ('duration = "long"\ncontrollers = ["pid"]\n', "duration must be a number of seconds"),
        ("controllers = [1, 2]\n", "every controller must be a spec string"),
        ('controllers = "pid"\n', "'controllers' must be a list of controller specs"),
        ('controllers = ["pid"]\nplant = 3\n', "plant must be a name"),
        ('controllers = ["pid"]\n[grid]\n"noise.sigma" = [1.0]\n', "unknown noise setting(s)"),
        ('controllers = ["pid"]\n[grid]\n"params.m_p" = ["heavy"]\n', "Params.m_p"),
    ],
)
def test_wrong_types_in_a_sweep_file_are_one_line(tmp_path, capsys, lines, message, bad_input):
    path = tmp_path / "s.toml"
    path.write_text(lines)
    out = tmp_path / "o"
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], message, out)


def test_a_huge_grid_is_refused_before_it_is_built(
    tmp_path, capsys, monkeypatch, bad_input, never_called
):
    monkeypatch.setattr(sweep_file, "grid", never_called)
    path = tmp_path / "s.toml"
    axis = "[" + ", ".join(str(0.1 + i * 1e-4) for i in range(1000)) + "]"
    path.write_text(f'controllers = ["pid"]\n[grid]\n"params.m_p" = {axis}\n"dt" = {axis}\n')
    bad_input(
        capsys,
        ["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"],
        "the grid has 1000000 cases, over the limit of 10000 (set MARYLAND_MAX_CASES",
    )


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        (
            'disturbances = [{kind = "motor_torque", time = 0.1}]\n',
            "missing disturbance key 'shape'",
        ),
        ("disturbances = 3\n", "disturbances must be a list of tables"),
        ("sensors = {encoder_counts = -1}\n", "sensors encoder_counts must be a whole number >= 1"),
        ('[grid]\n"sensors.delay" = [0.001, 0.0005]\n', "not a whole number of control periods"),
        ('deviation_from = "twin"\n', "run deviation_from must be one of ['start', 'undisturbed']"),
        (
            '[grid]\n"disturbances.1.value" = [[0.1, 0, 0]]\n',
            "grid key 'disturbances.1.value' must be disturbances.<1..0>.<key>",
        ),
        (
            'disturbances = [{kind = "motor_torque", shape = "step", time = 0.1, '
            'value = [0.1, 0, 0]}]\n[grid]\n"disturbances.1.colour" = ["red"]\n',
            "grid key 'disturbances.1.colour' must be disturbances.<1..1>.<key>",
        ),
    ],
)
def test_bad_rig_settings_in_a_sweep_file_are_one_line(tmp_path, capsys, lines, message, bad_input):
    path = tmp_path / "s.toml"
    path.write_text('controllers = ["stiff_pid"]\nduration = 0.2\n' + lines)
    out = tmp_path / "o"
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], message, out)


def test_a_store_that_is_a_link_or_held_by_another_sweep_is_refused(tmp_path):
    """P11: a cases.jsonl that was a symlink was appended to through the link; two sweeps
    on one --out both ran every case."""
    from maryland_mj.experiments.sweep import CaseStore

    elsewhere = tmp_path / "theirs.txt"
    elsewhere.write_text("someone's file\n")
    link = tmp_path / "o" / "cases.jsonl"
    link.parent.mkdir()
    link.symlink_to(elsewhere)
    with pytest.raises(ValueError, match="is a symbolic link"):
        CaseStore(link)
    store = CaseStore(tmp_path / "p" / "cases.jsonl")
    with store.locked(), pytest.raises(ValueError, match="another sweep is writing to"):
        with CaseStore(tmp_path / "p" / "cases.jsonl").locked():
            pass
    with store.locked():  # released when the first sweep ends
        pass


def test_a_stored_case_with_a_nan_is_rerun_not_reused(tmp_path):
    """P11: a NaN metric in a stored case stopped a resumed sweep after its runs."""
    from maryland_mj.experiments.sweep import CaseStore

    path = tmp_path / "cases.jsonl"
    path.write_text('{"key": "a", "metrics": {"sse_torque": [NaN, 1, 2]}}\n{"key": "b"}\n')
    store = CaseStore(path)
    assert list(store.load()) == ["b"] and store.malformed == 1


def test_a_sequential_sweep_of_a_controller_that_ends_its_process_reports_it(tmp_path):
    """In this process, the controller's os._exit(3) ended the sweep with status 3 and no
    word; a sweep of user code runs it in a worker even when sequential."""
    module = tmp_path / "killers.py"
    module.write_text(KILLER)
    always = RunConfig.of(controller=f"{module}:KillAlways", trajectory="hold", duration=0.05)
    fine = RunConfig.of(controller="stiff_pid", trajectory="hold", duration=0.05)
    out = run_sweep([Case(always, {}), Case(fine, {})], tmp_path / "c.jsonl", executor="sequential")
    assert out[0]["status"] == "failed" and "worker process died" in out[0]["reason"]
    assert out[1]["status"] == "ok"
