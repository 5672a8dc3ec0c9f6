"""Every promise of the README under bad input, crashes and kills: one test per class.

Bad input: exit 2, one line on stderr naming what was wrong, nothing written. A failed
run is reported as failed (exit 1), never as numbers; one bad run never takes the healthy
ones down.
"""

import json
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from maryland_mj import cli, simulate
from maryland_mj.bench import provenance, runs
from maryland_mj.controllers import PID
from maryland_mj.experiments import studies, sweep
from maryland_mj.experiments.sweep import CaseStore

REPO = Path(__file__).resolve().parents[1]
SHORT = ["--duration", "0.2", "--quiet", "--no-figures"]

USER = """
import os
import numpy as np
from maryland_mj.controllers import JointController

class Fine(JointController):
    def update(self, obs):
        return 300.0 * (obs.theta_des - obs.theta) + obs.voltage_ff

class Killer(JointController):
    def update(self, obs):
        if obs.t > 0.05:
            os._exit(3)
        return np.zeros(3)

class Exits(JointController):
    def update(self, obs):
        raise SystemExit("bye")

class NaNConfig(Fine):
    def __init__(self, gain=float("nan")):
        super().__init__(error="position")
        self.gain = gain
"""


def bad_input(capsys, argv, message, *absent):
    """Run the command; assert exit 2, exactly one stderr line containing `message`."""
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("maryland-bench") and message in lines[0], lines[0]
    for path in absent:
        assert not Path(path).exists(), path


@pytest.fixture
def user(tmp_path):
    path = tmp_path / "user.py"
    path.write_text(USER)
    return path


# 1. ------------------------------------------------- keywords typed against the constructor


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("PID(anti_windup=false)(kp=1)", "expected NAME(key=value, ...)"),
        ("pid(kp=1)(kd=2)", "expected NAME(key=value, ...)"),
        ("PID(anti_windup=off)", "anti_windup must be true or false, got 'off'"),
        ("PID(feedforward=off)", "feedforward must be true or false, got 'off'"),
        ("PID(kp=1, kp=2)", "keyword 'kp' given twice"),
        ("FOPID(n=1.5)", "n must be an integer, got 1.5"),
        ("FOPID(memory=1000.0)", "memory must be an integer, got 1000.0"),
        ("PID(kp=fast)", "kp must be a number, got 'fast'"),
        ("PID(kp='a')", "kp must be a number, got 'a'"),
        ("PID(kq=1)", "unknown keyword 'kq' for PID"),
        ("stiff_pid(anti_windup=no)", "anti_windup must be true or false, got 'no'"),
    ],
)
def test_controller_keywords_are_type_checked(tmp_path, capsys, spec, message):
    out = tmp_path / "out"
    bad_input(capsys, ["compare", "--controllers", spec, "--out", str(out), *SHORT], message, out)


def test_boolean_words_mean_what_they_say(tmp_path):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            "PID(kp=300, error=position, anti_windup=false)",
            "--out",
            str(out),
            *SHORT,
        ]
    )
    assert rc == 0
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["controller_config"]["anti_windup"] is False
    assert run["controller_config"]["error"] == "position"


# 2. ------------------------------------------------------------ stale results on resume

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
    real = sweep.run_case
    monkeypatch.setattr(sweep, "run_case", lambda cfg: calls.append(cfg["name"]) or real(cfg))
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


def test_fingerprint_follows_the_user_controller_file(user):
    before = provenance.case_fingerprint(f"{user}:Fine")
    assert before == provenance.case_fingerprint(f"{user}:Fine(kp=1)")
    user.write_text(USER + "\n# edited\n")
    assert provenance.case_fingerprint(f"{user}:Fine") != before
    assert provenance.case_fingerprint("pid") == provenance.case_fingerprint("fopid")


# 3. ----------------------------------------------------------- --fresh validates first


def test_fresh_with_a_typo_destroys_nothing(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP.format(masses="[0.2]"))
    argv = _sequential_sweep(path, tmp_path / "o")
    assert cli.main(argv) == 0
    store = tmp_path / "o/grid/cases.jsonl"
    kept = store.read_bytes()
    path.write_text(SWEEP.format(masses="[0.2]").replace("stiff_pid", "stiff_pdi"))
    bad_input(capsys, [*argv, "--fresh"], "unknown controller 'stiff_pdi'")
    assert store.read_bytes() == kept


# 4. --------------------------------------------- one crash takes only the guilty run down


def test_a_controller_that_kills_its_worker_fails_alone(tmp_path, user, capsys):
    out = tmp_path / "out"
    specs = f"stiff_pid,{user}:Killer,{user}:Fine,{user}:Exits"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            specs,
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--jobs",
            "2",
            *SHORT,
        ]
    )
    assert rc == 1
    runs = {r["name"]: r for r in json.loads((out / "metrics.json").read_text())["runs"]}
    assert runs["hold_stiff_pid_mujoco"]["status"] == "ok"
    assert runs["hold_Fine_mujoco"]["status"] == "ok"
    killer = runs["hold_Killer_mujoco"]
    assert killer["status"] == "failed" and "exited with status 3" in killer["reason"]
    assert killer["metrics"] == {}
    assert runs["hold_Exits_mujoco"]["reason"] == "SystemExit: bye"
    err = capsys.readouterr().err
    assert "FAILED hold_Killer_mujoco" in err and "FAILED hold_Exits_mujoco" in err


def test_system_exit_in_a_controller_is_a_failed_run_in_process(tmp_path, user):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"{user}:Exits",
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--jobs",
            "1",
            *SHORT,
        ]
    )
    assert rc == 1
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["status"] == "failed" and run["reason"] == "SystemExit: bye"


def test_a_sweep_case_that_kills_its_worker_is_named_and_retried_on_resume(tmp_path, user):
    path = tmp_path / "s.toml"
    path.write_text(
        f'name = "k"\ntrajectory = "hold"\nduration = 0.1\n'
        f'controllers = ["stiff_pid", "{user}:Killer", "pid"]\n'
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


def test_workers_are_spawned_once_a_deep_learning_library_is_loaded(tmp_path, user, monkeypatch):
    """A forked child deadlocks in a thread pool its parent started (torch's, ...): with
    such a library imported, the runs go to spawned workers, and still give their results."""
    from maryland_mj.bench import executors

    monkeypatch.setitem(sys.modules, "torch", types.ModuleType("torch"))
    assert executors._context().get_start_method() == "spawn"
    assert executors._context("fork").get_start_method() == "fork"
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"stiff_pid,{user}:Fine",
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--jobs",
            "2",
            *SHORT,
        ]
    )
    assert rc == 0
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["ok", "ok"]


# 5. -------------------------------------------------------- writes stay inside --out


@pytest.mark.parametrize("name", ["../../escape", "/tmp/escape", "a/b", ".hidden", ""])
def test_sweep_name_must_be_a_plain_folder_name(tmp_path, capsys, name):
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


# 6. ------------------------------------------------------ one line, never a traceback


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("def broken(:\n", "cannot load controller file"),
        ("import no_such_module_at_all\n", "No module named 'no_such_module_at_all'"),
        ("raise RuntimeError('boom at import')\n", "RuntimeError: boom at import"),
    ],
)
def test_broken_user_file_is_one_line(tmp_path, capsys, source, message):
    path = tmp_path / "mine.py"
    path.write_text(source)
    out = tmp_path / "out"
    bad_input(
        capsys, ["compare", "--controllers", f"{path}:X", "--out", str(out), *SHORT], message, out
    )


def test_relative_module_is_one_line(tmp_path, capsys):
    bad_input(
        capsys,
        ["compare", "--controllers", ".mod:Class", "--out", str(tmp_path / "o")],
        "cannot import controller module '.mod'",
    )


def _baseline(tmp_path, edit):
    doc = json.loads((REPO / "benchmarks/baseline.json").read_text())
    doc["runs"] = [r for r in doc["runs"] if r["name"] == "helix_stiff_pid_mujoco"]
    edit(doc)
    path = tmp_path / "b.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["runs"][0].pop("metrics"), "run 0 has no valid 'metrics'"),
        (lambda d: d["runs"][0].pop("name"), "run 0 has no valid 'name'"),
        (lambda d: d["runs"][0].pop("status"), "run 0 has no valid 'status'"),
        (lambda d: d["tolerances"].update(sse_torque={"rtol": -1, "atol": 0}), "tolerance of"),
        (lambda d: d["tolerances"].update(sse_torque="tight"), "tolerance of 'sse_torque'"),
        (lambda d: d.update(runs=[]), "has no runs: a check of nothing cannot fail"),
        (lambda d: d["runs"][0]["config"].update(colour="red"), "config is malformed"),
    ],
)
def test_malformed_baseline_is_one_line(tmp_path, capsys, edit, message):
    path = _baseline(tmp_path, edit)
    bad_input(capsys, ["check", "--baseline", str(path), "--quiet"], message)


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
def test_wrong_types_in_a_sweep_file_are_one_line(tmp_path, capsys, lines, message):
    path = tmp_path / "s.toml"
    path.write_text(lines)
    out = tmp_path / "o"
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], message, out)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--control-period", "inf"], "control_period must be > 0 s and finite, got inf"),
        (["--dt", "nan"], "dt must be > 0 s and finite"),
        (["--plant", ","], "--plant names no plant"),
        (["--plant", "mujoco,moon"], "unknown plant 'moon'"),
        (["--jobs", "0"], "argument --jobs: expected a whole number >= 1, got '0'"),
        (["--out", ""], "--out must name a folder, got an empty string"),
        (["--out", "/proc/maryland"], "is not writable"),
        (["--rerun", "missing/run.rrd"], "folder missing does not exist"),
    ],
)
def test_bad_command_line_is_one_line_and_writes_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    full = ["compare", "--controllers", "pid", "--out", str(out), *SHORT, *argv]
    bad_input(capsys, full, message, out)


def test_out_that_is_a_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("mine")
    bad_input(capsys, ["paper", "--out", str(target), "--quiet"], "is a file, not a folder")
    assert target.read_text() == "mine"


def test_tuned_gains_with_a_key_missing_is_one_line(tmp_path, capsys):
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps({"protocol": {"error": "speed"}, "controllers": {"pid": {}}}))
    bad_input(
        capsys,
        ["tuned", "--gains", str(path), "--out", str(tmp_path / "o")],
        "is malformed: missing",
        tmp_path / "o",
    )


# 7. ---------------------------------------------------- a check that can always fail


def test_a_metric_without_its_tolerance_is_still_checked(tmp_path, capsys):
    def edit(doc):
        doc["versions"]["mujoco"] = "0.0.0"  # another engine: the tolerances apply
        del doc["tolerances"]["max_tilt_rad"]
        doc["runs"][0]["metrics"]["max_tilt_rad"] *= 1.01
        doc["runs"][0]["metrics"]["electrical_energy_j"][2] *= 1.01  # never had its own

    path = _baseline(tmp_path, edit)
    assert cli.main(["check", "--baseline", str(path), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "max_tilt_rad drifted" in out and "electrical_energy_j[motor 3] drifted" in out


def test_a_metric_missing_from_the_baseline_is_a_problem(tmp_path, capsys):
    path = _baseline(tmp_path, lambda d: d["runs"][0]["metrics"].pop("max_tilt_rad"))
    assert cli.main(["check", "--baseline", str(path), "--quiet"]) == 1
    assert "metric 'max_tilt_rad' not in the baseline" in capsys.readouterr().out


# 8. --------------------------------------------------- bad input found before the work


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("FOPID(n=0)", "FOPID n must be an integer >= 1, got 0"),
        ("FOPID(wb=10.0, wh=1.0)", "FOPID band must satisfy 0 < wb < wh"),
        ("FOPID(memory=100000000, method=gl)", "exceeds the limit of 1000000"),
        ("FOPID(lam=2.5)", "FOPID lam must lie in [0, 2)"),
    ],
)
def test_bad_fopid_settings_fail_before_simulating(tmp_path, capsys, spec, message):
    out = tmp_path / "out"
    bad_input(capsys, ["compare", "--controllers", spec, "--out", str(out), *SHORT], message, out)


def _never(*args, **kwargs):
    raise AssertionError("the work started before the input was checked")


def test_unreachable_geometry_fails_before_simulating(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(runs, "simulate", _never)
    params = tmp_path / "p.toml"
    params.write_text("a = 0.12\nb = 0.30\n")  # reaches home, not the paper's low end
    out = tmp_path / "out"
    bad_input(
        capsys,
        ["paper", "--params", str(params), "--out", str(out), "--quiet", "--jobs", "1"],
        "trajectory 'paper' leaves the workspace at t=",
        out,
    )


# 9. -------------------------------------------------------------------- output hygiene


def test_stale_figures_and_scratch_folders_are_removed(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "torque_decoupled.png").write_bytes(b"old figure")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / f".figures-{dead.pid}-x").mkdir()
    (out / ".figures-notapid").mkdir()  # not ours: left alone
    rc = cli.main(
        ["compare", "--controllers", "pid", "--out", str(out), "--duration", "0.2", "--quiet"]
    )
    assert rc == 0
    assert not (out / "torque_decoupled.png").exists()
    assert (out / "torque_mujoco.png").read_bytes()[:4] == b"\x89PNG"
    assert not (out / f".figures-{dead.pid}-x").exists()
    assert (out / ".figures-notapid").exists()
    rc = cli.main(["compare", "--controllers", "pid", "--out", str(out), *SHORT])
    assert rc == 0 and not list(out.glob("*.png"))  # --no-figures: no stale figures either


def test_torn_line_does_not_swallow_the_next_entry(tmp_path):
    store = CaseStore(tmp_path / "c.jsonl")
    store.append({"key": "a", "status": "ok"})
    with store.path.open("a") as fh:
        fh.write('{"key": "b", "sta')  # a kill mid-write
    store.repair()
    store.append({"key": "c", "status": "ok"})
    assert set(store.load()) == {"a", "c"}


def test_non_finite_values_never_break_the_writer(tmp_path, user):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"{user}:NaNConfig",
            "--out",
            str(out),
            "--trajectory",
            "hold",
            *SHORT,
        ]
    )
    assert rc == 0
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["controller_config"]["gain"] == "nan"


KILL_DURING_PLOT = """
import os, signal, sys
from pathlib import Path
from matplotlib.figure import Figure
from maryland_mj.bench.plots import plot_study

def half_then_die(self, fname, **kw):
    Path(fname).write_bytes(b"\\x89PNG half")
    os.kill(os.getpid(), signal.SIGKILL)

Figure.savefig = half_then_die
rows = [{"x": "a", "controller": "pid", "mse_torque": 1.0, "mse_angle": 1.0,
         "max_overshoot_deg": 0.0}]
plot_study(rows, "x", "t", Path(sys.argv[1]))
"""


def test_sigkill_during_the_study_plot_leaves_the_old_png(tmp_path):
    png = tmp_path / "study.png"
    png.write_bytes(b"\x89PNG the old figure")
    proc = subprocess.run([sys.executable, "-c", KILL_DURING_PLOT, str(png)], check=False)
    assert proc.returncode == -signal.SIGKILL
    assert png.read_bytes() == b"\x89PNG the old figure"


# 10. ----------------------------------------------------------------- resource guards


def test_a_huge_grid_is_refused_before_it_is_built(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(studies, "grid", _never)
    path = tmp_path / "s.toml"
    axis = "[" + ", ".join(str(0.1 + i * 1e-4) for i in range(1000)) + "]"
    path.write_text(f'controllers = ["pid"]\n[grid]\n"params.m_p" = {axis}\n"dt" = {axis}\n')
    bad_input(
        capsys,
        ["sweep", str(path), "--out", str(tmp_path / "o"), "--quiet"],
        "the grid has 1000000 cases, over the limit of 10000 (set MARYLAND_MAX_CASES",
    )


def test_a_run_too_long_for_memory_is_refused(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    bad_input(
        capsys,
        ["compare", "--controllers", "pid", "--out", str(out), "--quiet", "--duration", "1e6"],
        "over the limit of 4 GiB (set MARYLAND_MAX_RUN_GIB",
    )
    monkeypatch.setenv("MARYLAND_MAX_RUN_GIB", "0.001")
    bad_input(
        capsys,
        ["compare", "--controllers", "pid", "--out", str(out), "--quiet"],
        "a run of 15 s at 0.001 s control period needs about",
    )


# 11. ---------------------------------------------------------------------- the rest


def test_workers_die_with_a_killed_parent(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "maryland_mj",
            "compare",
            "--controllers",
            "pid,fopid",
            "--out",
            str(out),
            "--quiet",
            "--no-figures",
            "--jobs",
            "2",
        ],
        start_new_session=True,
    )
    try:
        deadline = time.time() + 30
        children = []
        while time.time() < deadline and len(children) < 2:
            children = _children(proc.pid)
            time.sleep(0.1)
        assert len(children) >= 2, "the workers did not start"
        proc.kill()
        proc.wait()
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(c) for c in children):
            time.sleep(0.1)
        assert not [c for c in children if _alive(c)], "orphaned workers kept running"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_mujoco_messages_go_to_the_reason_and_a_log_not_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    params = tmp_path / "p.toml"
    params.write_text("[motor]\nv_max = 1e7\n")
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            "PID(kp=1e4)",
            "--params",
            str(params),
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--duration",
            "0.5",
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 1
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["status"] == "failed" and "The simulation is unstable" in run["reason"]
    assert "The simulation is unstable" in (out / "mujoco.log").read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_model_command_fails_on_an_unstable_model(monkeypatch, capsys):
    from maryland_mj.cli import tools

    monkeypatch.setattr(tools, "_hold_at_home", lambda model: (1e-9, 1.0, ["unstable"]))
    assert cli.main(["model"]) == 1
    assert "FAILED: the model is not stable held at home" in capsys.readouterr().out


def test_simulate_raises_what_it_documents():
    with pytest.raises(TypeError, match=r"params must be maryland_mj\.Params"):
        simulate(PID(), "hold", params={"a": 0.2})
    with pytest.raises(ValueError, match="control_period must be > 0 s and finite"):
        simulate(PID(), "hold", control_period=float("inf"))
    with pytest.raises(ValueError, match="duration must be a number of seconds"):
        simulate(PID(), "hold", duration="long")
    with pytest.raises(ValueError, match="unknown trajectory"):
        simulate(PID(), ["hold"])
    with pytest.raises(ValueError, match="PID kp must be a number, got 'a'"):
        PID(kp="a")


_STEP = '{"kind": "motor_torque", "shape": "step", "time": 0.1, "value": [0.1, 0, 0]}'


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--disturbance", _STEP.replace('"time"', '"when"')],
            "unknown disturbance key(s) ['when']",
        ),
        (["--disturbance", _STEP.replace('"step"', '"ramp"')], "has no shape 'ramp'"),
        (["--disturbance", _STEP.replace("[0.1, 0, 0]", "[0.1, 0]")], "must be 3 numbers"),
        (
            ["--disturbance", _STEP.replace("0.1, ", "5.0, ")],
            "time 5 s is outside the run [0, 0.2) s",
        ),
        (["--disturbance", "{not json"], "--disturbance is not valid JSON"),
        (["--encoder-counts", "-5"], "sensors encoder_counts must be a whole number >= 1, got -5"),
        (["--pwm-bits", "0"], "sensors pwm_bits must be a whole number >= 1"),
        (["--delay", "0.0025"], "sensors delay 0.0025 s is not a whole number of control periods"),
        (["--delay", "-0.001"], "sensors delay must be >= 0 s"),
        (["--delay", "1e9"], "sensors delay 1000000000.0 s must be shorter than the run"),
        (["--pwm-bits", "5000"], "sensors pwm_bits must be <= 52"),
        (
            [
                "--plant",
                "decoupled",
                "--disturbance",
                _STEP.replace("motor_torque", "payload").replace("[0.1, 0, 0]", "0.1"),
            ],
            "the decoupled plant has no platform",
        ),
        (  # two steps of −0.1 kg leave the 0.2 kg platform with nothing: the second is named
            [
                "--disturbance",
                _STEP.replace("motor_torque", "payload").replace("[0.1, 0, 0]", "-0.1"),
                "--disturbance",
                _STEP.replace("motor_torque", "payload")
                .replace("[0.1, 0, 0]", "-0.1")
                .replace('"time": 0.1', '"time": 0.15'),
            ],
            "disturbance 2: payload -0.1 kg leaves the platform (0.1 kg before it, 0 kg after)",
        ),
    ],
)
def test_bad_rig_options_are_one_line_and_write_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    full = ["compare", "--controllers", "stiff_pid", "--trajectory", "hold", "--out", str(out)]
    bad_input(capsys, [*full, *SHORT, *argv], message, out)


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
def test_bad_rig_settings_in_a_sweep_file_are_one_line(tmp_path, capsys, lines, message):
    path = tmp_path / "s.toml"
    path.write_text('controllers = ["stiff_pid"]\nduration = 0.2\n' + lines)
    out = tmp_path / "o"
    bad_input(capsys, ["sweep", str(path), "--out", str(out), "--quiet"], message, out)
