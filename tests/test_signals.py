"""`maryland_mj.signals`: SIGINT / SIGTERM end every command with 130 / 143, in-process
runs and pool runs alike, with no result claimed, no temporary file and no worker left.

The injection loop forks each command from one process that has imported everything
once (a fresh interpreter takes seconds to import MuJoCo and SciPy here), sends a signal
at a random time, and emulates the interpreter's exit in the child (the threads
`concurrent.futures` joins at exit included: a lock left held there hangs it).
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from maryland_mj import cli, signals
from maryland_mj.bench import executors, runs

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork, prctl")

HARNESS = textwrap.dedent(
    r"""
    import ctypes, json, os, random, signal, sys, threading, time
    from pathlib import Path

    import psutil

    from maryland_mj import cli

    tmp, count, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    ctypes.CDLL(None).prctl(36, 1)  # PR_SET_CHILD_SUBREAPER: orphaned workers come to us
    sweep = tmp / "s.toml"
    sweep.write_text('name = "s"\nduration = 0.05\ncontrollers = ["pid", "fopid", "stiff_pid"]\n')
    short = ["--quiet", "--duration", "0.05"]
    commands = [
        ["compare", "--controllers", "pid,fopid", "--jobs", "2", "--no-figures", *short],
        ["compare", "--controllers", "pid,stiff_pid", "--jobs", "1", "--no-figures", *short],
        ["sweep", str(sweep), "--executor", "sequential", "--quiet", "--no-figures"],
        ["sweep", str(sweep), "--jobs", "2", "--quiet"],
    ]

    def run(argv, out, log):
        fd = os.open(log, os.O_WRONLY | os.O_CREAT, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        code = 99
        try:
            code = cli.main([*argv, "--out", str(out)])
            print(f"RETURNED {time.monotonic()}", flush=True)
            threading._shutdown()  # what the interpreter's exit waits for
        except BaseException as exc:
            print(f"ESCAPED {type(exc).__name__}", flush=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)

    def timed(argv, out):
        start = time.perf_counter()
        pid = os.fork()
        if pid == 0:
            run(argv, out, tmp / "warm.log")
        os.waitpid(pid, 0)
        return time.perf_counter() - start

    spans = [timed(argv, tmp / f"warm{i}") for i, argv in enumerate(commands)]
    rng = random.Random(seed)
    results = []
    for k in range(count):
        i = k % len(commands)
        argv, out, log = commands[i], tmp / f"o{k}", tmp / f"log{k}"
        sig = rng.choice([signal.SIGINT, signal.SIGTERM])
        delay = rng.uniform(0.01, 0.9 * spans[i])
        pid = os.fork()
        if pid == 0:
            run(argv, out, log)
        time.sleep(delay)
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            continue  # finished before the signal: not an injection
        sent = time.monotonic()
        os.kill(pid, sig)
        deadline = time.time() + 20
        while not done and time.time() < deadline:
            time.sleep(0.01)
            done, status = os.waitpid(pid, os.WNOHANG)
        if not done:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        time.sleep(0.2)  # a worker killed with its parent needs a moment to go
        left = [p.pid for p in psutil.Process().children() if p.status() != "zombie"]
        for p in psutil.Process().children():
            p.kill()
        for p in psutil.Process().children():
            p.wait()
        text = log.read_text() if log.exists() else ""
        returned = [float(x.split()[1]) for x in text.splitlines() if x.startswith("RETURNED")]
        if returned and returned[0] < sent:
            continue  # the command was over when the signal came: not an injection
        results.append({
            "command": i, "signal": int(sig), "delay": round(delay, 3), "hung": not done,
            "status": os.waitstatus_to_exitcode(status) if done else None,
            "log": text, "left": left,
            "files": [str(p.relative_to(out)) for p in out.rglob("*")] if out.exists() else None,
        })
    print(json.dumps({"spans": spans, "results": results}))
    """
)

TEMPORARY = (".metrics.", ".summary.", ".s.", ".paper_")


def test_signals_at_random_times_end_with_130_or_143(tmp_path):
    """Dozens of SIGINT/SIGTERM injections: never exit 0, a hang or a leftover worker."""
    proc = subprocess.run(
        [sys.executable, "-c", HARNESS, str(tmp_path), "24", "25"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    results = report["results"]
    assert len(results) >= 16, report["spans"]
    for r in results:
        expected = 130 if r["signal"] == signal.SIGINT else 143
        # Killed by SIGTERM's default action before the handler is in place: 143 too.
        allowed = {expected, -signal.SIGTERM} if expected == 143 else {expected}
        if r["status"] not in allowed or r["hung"] or r["left"]:
            print(json.dumps(r, indent=1))  # whole, log included: the assertion abbreviates
        assert r["status"] in allowed, r
        assert not r["hung"], r
        assert not r["left"], r
        assert "Traceback" not in r["log"] and "ESCAPED" not in r["log"], r
        if r["status"] == expected:
            assert (
                r["log"]
                .strip()
                .splitlines()[-2 if "RETURNED" in r["log"] else -1]
                .endswith("interrupted" if expected == 130 else "terminated")
            ), r
        leftovers = [f for f in r["files"] or () if os.path.basename(f).startswith(TEMPORARY)]
        assert not leftovers, r


def test_sigterm_in_an_in_process_run_is_no_failed_run(monkeypatch, tmp_path, capsys):
    """The exception SIGTERM raises passes through `execute` (it is no run failure)."""
    calls = []

    def terminated_once(config, disturbed=True, controller=None):
        calls.append(config.name)
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("the signal should have stopped the run")

    monkeypatch.setattr(runs, "_simulate", terminated_once)
    monkeypatch.setattr(executors, "run_isolated", _in_process)
    out = tmp_path / "o"
    # Two jobs: the two PIDs (which could share a batch) go one per task, through `execute`.
    argv = ["compare", "--controllers", "stiff_pid,pid", "--out", str(out), "--quiet"]
    argv += ["--jobs", "2"]
    assert cli.main(argv) == 143
    assert capsys.readouterr().err.strip().splitlines() == ["maryland-bench: terminated"]
    assert calls == ["paper_stiff_pid_mujoco"]  # the second run never started
    assert not out.exists()


def test_a_swallowed_signal_still_decides_the_exit_code(tmp_path, capsys, monkeypatch):
    """A signal whose exception lands where Python ignores it (a finaliser) is not lost."""
    from maryland_mj.cli import runs as cli_runs

    real = cli_runs.simulate_runs

    def swallowed(*args, **kwargs):
        records = real(*args, **kwargs)
        try:
            os.kill(os.getpid(), signal.SIGINT)
        except KeyboardInterrupt:
            pass  # as `Exception ignored in ...` does
        return records

    monkeypatch.setattr(cli_runs, "simulate_runs", swallowed)
    out = tmp_path / "o"
    argv = ["compare", "--controllers", "pid", "--duration", "0.1", "--out", str(out), "--quiet"]
    assert cli.main([*argv, "--no-figures"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "maryland-bench: interrupted"
    assert not out.exists()


def _compare_pid(tmp_path) -> list[str]:
    """A short compare into tmp_path / "o"."""
    argv = ["compare", "--controllers", "pid", "--duration", "0.05", "--quiet", "--no-figures"]
    return [*argv, "--out", str(tmp_path / "o")]


def test_an_interruption_that_surfaces_as_another_error_still_exits_130(
    tmp_path, capsys, monkeypatch
):
    """A signal whose exception was swallowed in a library, which then fails on the state
    it left half-changed: the signal's exit status and line, not a traceback."""
    from maryland_mj.cli import runs as cli_runs

    def half_changed(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
        except KeyboardInterrupt:
            pass
        raise RuntimeError("a lock released twice")

    monkeypatch.setattr(cli_runs, "simulate_runs", half_changed)
    assert cli.main(_compare_pid(tmp_path)) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["maryland-bench: interrupted"]
    assert not (tmp_path / "o").exists()


def test_an_error_without_a_signal_keeps_its_traceback(tmp_path, monkeypatch):
    from maryland_mj.cli import runs as cli_runs

    def bug(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli_runs, "simulate_runs", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(_compare_pid(tmp_path))


def test_a_sigint_as_the_handler_is_taken_away_exits_130(tmp_path, capsys, monkeypatch):
    """The interpreter's own KeyboardInterrupt, in the instant after the command's handler
    was replaced by the one before it (the harness above once met it: status 99)."""
    real = signals.handled

    @contextlib.contextmanager
    def late():
        with real():
            yield
        raise KeyboardInterrupt  # Python's default SIGINT handler, back in place

    monkeypatch.setattr(signals, "handled", late)
    assert cli.main(_compare_pid(tmp_path)) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "maryland-bench: interrupted"


class _SignalsInFinaliser:
    """An object whose finaliser receives `signum` and is still running when the handler
    runs (so the handler's exception lands where Python ignores exceptions)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum

    def __del__(self) -> None:
        os.kill(os.getpid(), self.signum)
        for _ in range(100):  # bytecode after the signal: the handler runs in here
            pass


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="no interval timer")
def test_a_signal_swallowed_by_a_finaliser_is_raised_again_without_a_traceback(capsys):
    """As the import system's weakref callback once swallowed CI's Ctrl-C, printing
    'Exception ignored ... Traceback': now quiet, and raised again just after."""
    with signals.handled():
        with pytest.raises(KeyboardInterrupt):
            _SignalsInFinaliser(signal.SIGINT)  # its __del__ runs at once
            for _ in range(1000):  # the raise comes back within AGAIN_S
                time.sleep(signals.AGAIN_S)
            pytest.fail("the swallowed signal was not raised again")
        assert signals.received() == signal.SIGINT
    err = capsys.readouterr().err
    assert "Exception ignored" not in err and "Traceback" not in err, err


def test_a_signal_swallowed_while_deferred_waits_for_raise_pending():
    with signals.handled(), signals.deferred():
        _SignalsInFinaliser(signal.SIGTERM)  # recorded only: the handler does not raise
        time.sleep(20 * signals.AGAIN_S)
        with pytest.raises(signals.Terminated):
            signals.raise_pending()


def test_other_unraisable_exceptions_still_reach_the_hook_there_was():
    seen = []

    class Failing:
        def __del__(self):
            raise RuntimeError("a finaliser's own error")

    previous = sys.unraisablehook
    sys.unraisablehook = seen.append
    try:
        with signals.handled():
            Failing()
        assert [type(u.exc_value) for u in seen] == [RuntimeError]
    finally:
        sys.unraisablehook = previous
    assert sys.unraisablehook is previous  # handled() put it back


def test_publish_moves_nothing_in_once_a_signal_was_received(tmp_path):
    from maryland_mj.bench.outputs import publish

    out = tmp_path / "made" / "o"

    def write(scratch):
        (scratch / "metrics.json").write_text("{}")
        with signals.deferred():  # received while held (as amid a pool's wait)
            os.kill(os.getpid(), signal.SIGINT)

    with signals.handled(), pytest.raises(KeyboardInterrupt):
        publish(out, write, "metrics.json")
    assert not (tmp_path / "made").exists()  # the folders it made went with it


def _in_process(fun, items, jobs, done, started=None):
    for i, item in enumerate(items):
        done(i, fun(item))


def test_exit_codes_follow_the_first_signal():
    assert signals.exit_code(0) == (0, None)
    assert signals.exit_code(1, KeyboardInterrupt()) == (130, "interrupted")
    assert signals.exit_code(1, signals.Terminated()) == (143, "terminated")


def test_a_signal_while_numba_compiles_is_raised_once_it_is_done(monkeypatch):
    """Raised inside llvmlite's callbacks it would be swallowed with a traceback."""
    from maryland_mj.physics import motor_callbacks

    reached = []

    def build():
        os.kill(os.getpid(), signal.SIGTERM)
        reached.append("after the signal")  # the handler did not raise in here
        return "compiled"

    monkeypatch.setattr(motor_callbacks, "_build_compiled_callback", build)
    motor_callbacks._compiled_callback.cache_clear()
    try:
        with signals.handled(), pytest.raises(signals.Terminated):
            motor_callbacks._compiled_callback()
    finally:
        motor_callbacks._compiled_callback.cache_clear()
    assert reached == ["after the signal"]
