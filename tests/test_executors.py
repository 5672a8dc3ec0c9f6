"""`maryland_mj.bench.executors`: runs in worker processes, where one crash takes only the
guilty run down (reported failed, never as numbers), workers are spawned rather than forked
once a deep-learning library is loaded, and no worker outlives a killed parent.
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

from maryland_mj import cli

# ------------------------------------------------- one crash takes only the guilty run down


def test_a_controller_that_kills_its_worker_fails_alone(
    tmp_path, user_controllers, capsys, short_options
):
    out = tmp_path / "out"
    specs = f"stiff_pid,{user_controllers}:Killer,{user_controllers}:Fine,{user_controllers}:Exits"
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
            *short_options,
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


def test_workers_are_spawned_once_a_deep_learning_library_is_loaded(
    tmp_path, user_controllers, monkeypatch, short_options
):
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
            f"stiff_pid,{user_controllers}:Fine",
            "--trajectory",
            "hold",
            "--out",
            str(out),
            "--jobs",
            "2",
            *short_options,
        ]
    )
    assert rc == 0
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["ok", "ok"]


# ---------------------------------------------------------------------- no orphaned workers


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


def test_a_pool_never_has_more_workers_than_tasks():
    from maryland_mj.bench.executors import default_jobs, max_jobs

    assert default_jobs(6, 1) == 1 and default_jobs(6, 4) == 4 and default_jobs(2, 10) == 2
    assert default_jobs(None, 1) == 1 and default_jobs(None) >= 1
    assert max_jobs() >= 4


@pytest.mark.parametrize("address", ["inproc://x", "nonsense", "tcp://host", "tcp://:8786"])
def test_a_malformed_scheduler_address_is_bad_input_before_anything(address):
    """P11: inproc://x gave an unpack error; 'nonsense' a client that hung 20 s."""
    from maryland_mj.bench.executors import check_executor

    with pytest.raises(ValueError, match="is no scheduler address: give tcp://host:port"):
        check_executor("dask", address)
    check_executor("dask", "tcp://127.0.0.1:8786")
    check_executor("dask", "tcp://[::1]:8786")


def _pid_or_die(x):
    """This worker's process id, or its death for a negative item."""
    if x < 0:
        os._exit(3)
    return os.getpid()


def _run(workers, items):
    out = {}
    workers.run(_pid_or_die, items, out.__setitem__)
    return [out[i] for i in range(len(items))]


def test_held_workers_serve_every_run_and_a_broken_pool_is_replaced():
    """`open_workers` holds its pool: a tuning's maps reuse warm workers; a worker that
    dies fails its item alone and the next run gets a fresh pool."""
    from maryland_mj.bench.executors import Processes, WorkerDied

    with Processes(2).held() as workers:
        first = set(_run(workers, [1, 2, 3, 4]))
        pool = workers._pool
        held = set(pool._processes)  # its worker processes' ids
        again = set(_run(workers, [1, 2, 3, 4]))
        assert workers._pool is pool and first | again <= held  # the same workers
        assert os.getpid() not in held
        broken = _run(workers, [1, -1, 2])
        assert isinstance(broken[1], WorkerDied) and "exited with status 3" in str(broken[1])
        assert set(_run(workers, [1, 2])).isdisjoint(held) and workers._pool is not pool
    assert workers._pool is None  # stopped with the block


def _handlers() -> tuple:
    return (
        signal.getsignal(signal.SIGINT),
        signal.getsignal(signal.SIGTERM),
        signal.getsignal(signal.SIGALRM),
        sys.unraisablehook is sys.__unraisablehook__,
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers")
def test_a_worker_forked_inside_the_command_keeps_none_of_its_handlers():
    """Ctrl-C is the parent's, SIGTERM kills, and nothing of `signals.handled` (its
    SIGTERM handler, its timer's, its unraisable hook) is left in the worker."""
    from maryland_mj import signals
    from maryland_mj.bench.executors import process_pool

    with signals.handled():
        pool = process_pool(1)
        try:
            got = pool.submit(_handlers).result(timeout=60)
        finally:
            pool.shutdown(wait=True)
    assert got == (signal.SIG_IGN, signal.SIG_DFL, signal.SIG_DFL, True)
