"""The maryland-bench command: paper study, compare, outputs, failures, regression check.

Outputs: one command's set, never a mix of two, no stale figure, a file kept whole through a
kill. Failures: a failed run is reported as failed (exit 1), never as numbers. Regression
check: a malformed baseline is one line, and the check can always fail."""

import csv
import json
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from maryland_mj import cli
from maryland_mj.bench import baseline, runs
from maryland_mj.bench.outputs import MANIFEST
from maryland_mj.bench.provenance import ENGINE_KEYS, versions
from maryland_mj.bench.registry import build_controller, parse_spec, split_specs
from maryland_mj.bench.runs import RunConfig, RunRecord
from maryland_mj.physics.sensors import quantises

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert cli.main(["paper", "--out", str(out), "--quiet"]) == 0
    return out


def test_paper_outputs(paper_out):
    doc = json.loads((paper_out / "metrics.json").read_text())
    runs = {r["name"]: r for r in doc["runs"]}
    assert set(runs) == {
        "paper_pid_mujoco",
        "paper_fopid_mujoco",
        "paper_pid_decoupled",
        "paper_fopid_decoupled",
    }
    assert {r["controller"] for r in doc["runs"]} == {"pid", "fopid"}
    assert {r["plant"] for r in doc["runs"]} == {"mujoco", "decoupled"}
    for r in doc["runs"]:
        assert r["status"] == "ok" and r["trajectory"] == "paper"
        m = r["metrics"]
        for key in ("sse_torque", "mse_torque", "sse_angle", "mse_angle"):
            assert len(m[key]) == 3
        assert "max_closure_violation_m" in m and "max_tilt_rad" in m
        assert r["config"]["dt"] == 0.001
    assert {"maryland_mj", "mujoco", "python"} <= set(doc["versions"])
    rows = list(csv.DictReader((paper_out / "metrics.csv").open()))
    assert len(rows) == 12 and rows[0]["motor"] == "1"
    for name in (
        "trajectory.png",
        "torque_mujoco.png",
        "torque_decoupled.png",
        "angle_error_mujoco.png",
        "angle_error_decoupled.png",
        "platform_path.png",
    ):
        assert (paper_out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in paper_out.glob(".*")] == [MANIFEST]  # no scratch files left


def test_paper_reproduces_exactly(paper_out, tmp_path):
    assert (
        cli.main(["paper", "--out", str(tmp_path), "--quiet", "--no-figures", "--jobs", "1"]) == 0
    )
    a = json.loads((paper_out / "metrics.json").read_text())["runs"]
    b = json.loads((tmp_path / "metrics.json").read_text())["runs"]
    assert [r["metrics"] for r in a] == [r["metrics"] for r in b]


USER_CONTROLLER = """
import numpy as np
from maryland_mj.controllers import JointController

class MyPD(JointController):
    def __init__(self, kp=50.0, kd=1.0):
        super().__init__(error="position")
        self.kp, self.kd = kp, kd

    def update(self, obs):
        return self.kp * (obs.theta_des - obs.theta) + self.kd * (obs.omega_des - obs.omega)

class Explodes(JointController):
    def update(self, obs):
        if obs.t > 0.1:
            raise RuntimeError("my controller broke")
        return np.zeros(3)
"""


def test_compare_with_user_controller_and_failure(tmp_path, capsys):
    path = tmp_path / "mine.py"
    path.write_text(USER_CONTROLLER)
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"pid,{path}:MyPD(kp=200,kd=2),{path}:Explodes",
            "--trajectory",
            "helix",
            "--duration",
            "1",
            "--out",
            str(out),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 1  # one run failed
    doc = json.loads((out / "metrics.json").read_text())
    status = {r["name"]: (r["status"], r["reason"]) for r in doc["runs"]}
    assert status["helix_pid_mujoco"][0] == "ok"
    assert status["helix_MyPD_kp200_kd2_mujoco"][0] == "ok"
    assert status["helix_Explodes_mujoco"] == ("failed", "RuntimeError: my controller broke")
    assert "FAILED helix_Explodes_mujoco" in capsys.readouterr().err


def test_bad_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["compare", "--controllers", "pid,nonsense", "--out", str(out)]) == 2
    assert "unknown controller 'nonsense'" in capsys.readouterr().err
    assert (
        cli.main(["compare", "--controllers", "pid", "--trajectory", "loop", "--out", str(out)])
        == 2
    )
    assert cli.main(["compare", "--controllers", "PID(kq=1)", "--out", str(out)]) == 2
    assert cli.main(["compare", "--controllers", "pid", "--dt", "-1", "--out", str(out)]) == 2
    assert "dt must be > 0" in capsys.readouterr().err
    assert cli.main(["compare", "--controllers", "pid", "--duration", "0", "--out", str(out)]) == 2
    assert not out.exists()


def test_controller_specs():
    assert split_specs("pid, fopid(method=gl, n=5),a:B") == ["pid", "fopid(method=gl, n=5)", "a:B"]
    assert parse_spec("PID(kp=3, error=position, anti_windup=False)") == (
        "PID",
        {"kp": 3, "error": "position", "anti_windup": False},
    )
    c = build_controller("FOPID(kp=1, lam=0.7, method=refined)")
    assert (c.kp, c.lam, c.method) == (1.0, 0.7, "refined")
    with pytest.raises(ValueError, match="unbalanced"):
        split_specs("pid(kp=1")
    with pytest.raises(ValueError, match="cannot import controller module"):
        build_controller("no_such_module_xyz:Thing")
    with pytest.raises(ValueError, match=r"not a subclass of controllers\.Controller"):
        build_controller("pathlib:Path")


def test_regression_check_passes_on_committed_baseline(capsys):
    rc = cli.main(["check", "--baseline", str(REPO / "benchmarks" / "baseline.json"), "--quiet"])
    assert rc == 0, capsys.readouterr().out


def test_regression_check_catches_a_torque_drift(tmp_path, capsys):
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["runs"] = [r for r in doc["runs"] if r["name"] == "helix_stiff_pid_mujoco"]
    doc["runs"][0]["metrics"]["sse_torque"][1] *= 1.01
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(doc))
    assert cli.main(["check", "--baseline", str(path), "--quiet"]) == 1
    text = capsys.readouterr().out
    assert "helix_stiff_pid_mujoco: sse_torque[motor 2] drifted" in text


def _rerun_as_stored(doc, change):
    """RunRecords holding the baseline's own metrics, `change(name, metrics)` applied."""
    records = []
    for run in doc["runs"]:
        metrics = json.loads(json.dumps(run["metrics"]))
        change(run["name"], metrics)
        records.append(
            RunRecord(RunConfig.from_dict(run["config"]), run["status"], metrics=metrics)
        )
    return records


def _scale(factor, metric="sse_torque"):
    def change(name, metrics):
        metrics[metric] = [v * factor for v in metrics[metric]]

    return change


def test_the_committed_baseline_records_the_engine_that_made_it():
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    assert set(ENGINE_KEYS) <= set(doc["versions"])


@pytest.mark.parametrize("same_engine", [True, False])
def test_check_is_exact_under_the_recording_engine_and_tolerant_under_another(same_engine):
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["versions"] = versions()
    if not same_engine:
        doc["versions"]["numpy_simd"] = "another CPU"
    last_bit = _rerun_as_stored(doc, _scale(1 + 2e-16))
    assert bool(baseline.compare(doc, last_bit)) is same_engine
    # A change of the physics (1e-6 relative, far below any integrator's error) is always seen.
    assert baseline.compare(doc, _rerun_as_stored(doc, _scale(1 + 1e-6)))


def test_a_quantised_run_gets_the_quantised_cross_engine_tolerance():
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["versions"] = {**versions(), "mujoco": "another"}
    rig = [r["name"] for r in doc["runs"] if quantises(r["config"].get("sensors"))]
    assert rig == ["hold_stiff_pid_rig"]

    def on_rig(factor):
        return lambda name, m: _scale(factor)(name, m) if name in rig else None

    assert not baseline.compare(doc, _rerun_as_stored(doc, on_rig(1 + 1e-3)))
    problems = baseline.compare(doc, _rerun_as_stored(doc, on_rig(1 + 1e-2)))
    assert problems and all(p.startswith("hold_stiff_pid_rig: sse_torque") for p in problems)


def test_check_says_when_the_engine_is_not_the_recording_one(tmp_path, capsys):
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["runs"] = [r for r in doc["runs"] if r["name"] == "helix_stiff_pid_mujoco"]
    doc["versions"]["mujoco"] = "3.0.0"
    path = tmp_path / "b.json"
    path.write_text(json.dumps(doc))
    assert cli.main(["check", "--baseline", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"note: this engine is not the one that made {path} (mujoco 3.0.0 → ")
    assert out[-1].endswith("within the cross-engine tolerance")


def test_update_baseline_rewrites(tmp_path):
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["runs"] = doc["runs"][-1:]
    path = tmp_path / "b.json"
    path.write_text(json.dumps(doc))
    shutil.copy(path, tmp_path / "orig.json")
    assert cli.main(["check", "--baseline", str(path), "--update-baseline", "--quiet"]) == 0
    new = json.loads(path.read_text())
    assert len(new["runs"]) == 1 and new["runs"][0]["status"] == "ok"
    assert cli.main(["check", "--baseline", str(path), "--quiet"]) == 0


def test_example_controller_runs(tmp_path):
    example = REPO / "examples" / "my_controller.py"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"{example}:GravityPD(kp=250),{example}:Silent",
            "--trajectory",
            "circle",
            "--duration",
            "2",
            "--out",
            str(tmp_path),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 0
    runs = {r["name"]: r for r in json.loads((tmp_path / "metrics.json").read_text())["runs"]}
    tracked = runs["circle_GravityPD_kp250_mujoco"]["metrics"]
    fallen = runs["circle_Silent_mujoco"]["metrics"]
    assert max(tracked["max_abs_angle_error"]) < 0.05  # rad
    assert max(fallen["max_abs_angle_error"]) > 1.0


def test_paper_with_user_parameter_file(tmp_path):
    params = tmp_path / "table1.toml"
    params.write_text("m_p = 0.3\n[motor]\nkt = 0.1\n")
    rc = cli.main(
        ["paper", "--params", str(params), "--out", str(tmp_path / "o"), "--quiet", "--no-figures"]
    )
    assert rc == 0
    runs = json.loads((tmp_path / "o" / "metrics.json").read_text())["runs"]
    assert {r["config"]["params"]["m_p"] for r in runs} == {0.3}
    assert {r["config"]["params"]["motor"]["kt"] for r in runs} == {0.1}
    params.write_text("m_p = -1\n")
    assert cli.main(["paper", "--params", str(params), "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


CRASHER = """
import os
import numpy as np
from maryland_mj.controllers import Controller

class Crash(Controller):
    def update(self, obs):
        os._exit(3)
"""


@pytest.mark.parametrize("jobs", ["1", None])
def test_a_run_that_kills_its_process_fails_alone_with_one_job(tmp_path, capsys, jobs):
    """Every run gets a process of its own, `--jobs 1` and a single run included: one that
    dies (`os._exit` in a controller) is reported failed, the healthy ones are written."""
    crash = tmp_path / "crash.py"
    crash.write_text(CRASHER)
    out = tmp_path / "o"
    specs = f"stiff_pid,{crash}:Crash" if jobs else f"{crash}:Crash"
    argv = ["compare", "--controllers", specs, "--duration", "0.1", "--out", str(out)]
    argv += ["--quiet", "--no-figures"] + (["--jobs", jobs] if jobs else [])
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"FAILED paper_Crash_mujoco: WorkerDied: {_died(3)}"]
    runs = {r["name"]: r for r in json.loads((out / "metrics.json").read_text())["runs"]}
    assert runs["paper_Crash_mujoco"]["status"] == "failed"
    assert not runs["paper_Crash_mujoco"]["metrics"]
    if jobs:
        assert runs["paper_stiff_pid_mujoco"]["status"] == "ok"
    assert sorted(p.name for p in out.iterdir() if p.name != MANIFEST) == [
        "metrics.csv",
        "metrics.json",
    ]


def _died(status: int) -> str:
    return f"its worker process died (exited with status {status})"


ANNOTATED = """
from collections.abc import Callable
from maryland_mj.controllers import PolicyController

class Scaled(PolicyController):
    def __init__(self, scale: Callable[[float], float] = abs, gain: list[float] | None = None):
        super().__init__(lambda x: x[:3] * 0.0)
"""


def test_constructors_annotated_with_generics_are_read(tmp_path, capsys):
    """`Callable[..., X]` or `list[float]` is no scalar type, and no crash of the parser."""
    path = tmp_path / "annotated.py"
    path.write_text(ANNOTATED)
    assert build_controller(f"{path}:Scaled").name == "Scaled"
    out = tmp_path / "o"
    spec = "maryland_mj.controllers.policy:PolicyController"
    argv = ["compare", "--controllers", spec, "--out", str(out)]
    assert cli.main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing 1 required positional argument: 'policy'" in err[0], err
    assert not out.exists()


# ------------------------------------------------ one command's outputs, never a mix of two


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_write_failure_half_way_leaves_the_previous_outputs_whole(tmp_path, capsys, monkeypatch):
    from maryland_mj.bench import outputs, plots

    out = tmp_path / "out"
    argv = ["compare", "--controllers", "pid", "--duration", "0.2", "--out", str(out)]
    argv += ["--quiet", "--jobs", "1"]
    assert cli.main([*argv, "--plant", "mujoco,decoupled"]) == 0
    before = _snapshot(out)
    assert "torque_decoupled.png" in before and "metrics.json" in before

    def half(records, trajectory, folder, jobs=None):  # one figure drawn, then the disk fills
        (Path(folder) / "trajectory.png").write_bytes(b"new figure")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(plots, "render_study_figures", half)
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["maryland-bench: failed: [Errno 28] No space left on device"], err
    assert _snapshot(out) == before  # the old set, whole: no new figure beside old metrics

    real = outputs.atomic_write

    def full_at_the_index(path, data):
        if Path(path).name == "metrics.json":
            raise OSError(28, "No space left on device")
        real(path, data)

    monkeypatch.undo()
    monkeypatch.setattr(outputs, "atomic_write", full_at_the_index)
    assert cli.main(argv) == 1
    assert _snapshot(out) == before


def test_a_baseline_of_failed_runs_alone_cannot_pass(tmp_path, capsys):
    doc = json.loads((REPO / "benchmarks" / "baseline.json").read_text())
    doc["runs"] = doc["runs"][4:6]  # two MuJoCo runs, both recorded as failed
    for run in doc["runs"]:
        run.update(status="failed", reason="SimulationDiverged: at t=1 s", metrics={})
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(doc))
    assert cli.main(["check", "--baseline", str(path), "--quiet", "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"maryland-bench: error: baseline file {path}: no run has status 'ok': a check of "
        "failed runs alone compares no number and cannot fail (rewrite it with "
        "--update-baseline)"
    ]
    configs, _ = baseline.load(path, to_check=False)  # what --update-baseline reruns
    assert [c.name for c in configs] == [run["name"] for run in doc["runs"]]


def test_an_interrupt_while_writing_leaves_no_empty_out(tmp_path, capsys, monkeypatch):
    from maryland_mj.bench import plots

    def interrupted(records, trajectory, folder, jobs=None):
        (Path(folder) / "trajectory.png").write_bytes(b"half")
        raise KeyboardInterrupt  # Ctrl-C while the figures are drawn

    monkeypatch.setattr(plots, "render_study_figures", interrupted)
    out = tmp_path / "new" / "deeper"
    argv = ["compare", "--controllers", "pid", "--duration", "0.2", "--out", str(out)]
    assert cli.main([*argv, "--quiet", "--jobs", "1"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "maryland-bench: interrupted"
    assert list(tmp_path.iterdir()) == []  # neither folder it made


# ----------------------------------------- a failed run; bad geometry found before the work


def test_system_exit_in_a_controller_is_a_failed_run_in_process(
    tmp_path, user_controllers, short_options
):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"{user_controllers}:Exits",
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--jobs",
            "1",
            *short_options,
        ]
    )
    assert rc == 1
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["status"] == "failed" and run["reason"] == "SystemExit: bye"


def test_unreachable_geometry_fails_before_simulating(
    tmp_path, capsys, monkeypatch, bad_input, never_called
):
    monkeypatch.setattr(runs, "simulate", never_called)
    params = tmp_path / "p.toml"
    params.write_text("a = 0.12\nb = 0.30\n")  # reaches home, not the paper's low end
    out = tmp_path / "out"
    bad_input(
        capsys,
        ["paper", "--params", str(params), "--out", str(out), "--quiet", "--jobs", "1"],
        "trajectory 'paper' leaves the workspace at t=",
        out,
    )


# --------------------------------------- a malformed baseline, a check that can always fail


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
def test_malformed_baseline_is_one_line(tmp_path, capsys, edit, message, bad_input):
    path = _baseline(tmp_path, edit)
    bad_input(capsys, ["check", "--baseline", str(path), "--quiet"], message)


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


# --------------------------------------------------------------------------- output hygiene


def test_stale_figures_and_scratch_folders_are_removed(tmp_path, short_options):
    out = tmp_path / "out"
    both = ["compare", "--controllers", "pid", "--out", str(out), "--duration", "0.2"]
    assert cli.main([*both, "--plant", "mujoco,decoupled", "--quiet"]) == 0
    assert (out / "torque_decoupled.png").is_file()  # an earlier command's figure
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
    rc = cli.main(["compare", "--controllers", "pid", "--out", str(out), *short_options])
    assert rc == 0 and not list(out.glob("*.png"))  # --no-figures: no stale figures either


def test_non_finite_values_never_break_the_writer(tmp_path, user_controllers, short_options):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"{user_controllers}:NaNConfig",
            "--out",
            str(out),
            "--trajectory",
            "hold",
            *short_options,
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


def test_compare_prints_the_platform_error_the_suite_scores(tmp_path, capsys):
    argv = ["compare", "--controllers", "stiff_pid", "--trajectory", "helix", "--duration"]
    argv += ["0.5", "--out", str(tmp_path), "--no-figures", "--quiet"]
    assert cli.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("RMS|e_p| mm")
    rms = json.loads((tmp_path / "metrics.json").read_text())["runs"][0]["metrics"]
    row = next(line for line in lines if line.startswith("helix_stiff_pid_mujoco"))
    assert float(row.split()[-1]) == pytest.approx(1e3 * rms["platform_rms_error_m"], rel=1e-3)


def test_figures_the_tool_did_not_write_are_never_removed(tmp_path, capsys):
    """A user's files that match the figure patterns, in a folder the tool wrote once."""
    out = tmp_path / "out"
    out.mkdir()
    theirs = [out / "torque_notes.png", out / "trajectory.png"]
    for path in theirs:
        path.write_text("the user's")
    argv = ["compare", "--controllers", "stiff_pid", "--trajectory", "hold"]
    argv += ["--duration", "0.1", "--out", str(out), "--quiet"]
    assert cli.main(argv) == 0
    written = {p.name for p in out.glob("torque_*.png")}
    assert cli.main([*argv, "--no-figures"]) == 0  # now the tool's own figures go
    assert not any((out / name).exists() for name in written if name != "torque_notes.png")
    assert (out / "torque_notes.png").read_text() == "the user's"
    capsys.readouterr()


def test_paper_says_the_caveat_and_the_verdict_next_to_table_ii(tmp_path, capsys):
    assert cli.main(["paper", "--out", str(tmp_path), "--quiet", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("The paper's Table I (geometry, masses) is lost")
    runs = {
        r["name"]: r["metrics"] for r in json.loads((tmp_path / "metrics.json").read_text())["runs"]
    }
    pid = 1e3 * runs["paper_pid_mujoco"]["platform_rms_error_m"]
    ratio = sum(runs["paper_pid_mujoco"]["sse_torque"]) / sum(
        runs["paper_fopid_mujoco"]["sse_torque"]
    )
    line = next(x for x in out.splitlines() if x.startswith("  platform RMS error: pid"))
    assert f"pid {pid:.4g} mm" in line and f"the motors {ratio:.3g}" in line
    assert "does not hold on this plant (neither tracks" in line
