"""Where independent work runs: in this process, a local process pool, or a Dask cluster.

Runs of a study, cases of a sweep and the cost evaluations of a tuning all go through
this module, by way of `runs.execute_many` (which plans their batches). `EXECUTORS` names
the choices and `open_workers` opens one as a `Workers`: `InProcess`, `Processes` (a
local pool in which a task whose process dies is reported alone, `run_isolated`) or
`Cluster` (a `dask.distributed` client: no home-made scheduler). `process_pool` is the
one place that decides how local workers start (forked on Linux: they inherit the
imported modules and start in milliseconds; spawned elsewhere, and where a deep-learning
library is loaded).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import re
import signal
import sys
import uuid
from collections.abc import Callable, Iterator
from typing import Protocol

from .. import signals

__all__ = [
    "EXECUTORS",
    "IN_PROCESS",
    "Cluster",
    "InProcess",
    "Processes",
    "WorkerDied",
    "Workers",
    "chunks",
    "dask_client",
    "default_jobs",
    "open_workers",
    "process_pool",
    "run_alone",
    "run_isolated",
    "worker_setup",
]

EXECUTORS = ("sequential", "process", "dask")
"""Where work runs: this process, a local process pool, a Dask cluster (by address)."""


JOBS_PER_CORE = 4
"""The most worker processes `--jobs` may ask for, per core (more only thrash)."""


def max_jobs() -> int:
    """The largest `--jobs` this machine accepts (`JOBS_PER_CORE` per core)."""
    return JOBS_PER_CORE * (os.cpu_count() or 1)


def default_jobs(jobs: int | None, tasks: int | None = None) -> int:
    """Worker processes to use: `jobs`, or all cores; never more than the tasks."""
    workers = max(1, int(jobs)) if jobs is not None else (os.cpu_count() or 1)
    return max(1, min(workers, tasks)) if tasks else workers


FORK_UNSAFE = ("torch", "tensorflow", "jax")
"""Libraries whose thread pools deadlock in a forked child once the parent has used them
(a learned policy's `predict`): with one of them imported, workers are spawned instead."""


def _context(start_method: str | None = None):
    if start_method is None:
        unsafe = any(name in sys.modules for name in FORK_UNSAFE)
        start_method = "fork" if sys.platform == "linux" and not unsafe else "spawn"
    return multiprocessing.get_context(start_method)


def worker_setup() -> None:
    """Run first in every worker: die with the parent, and take SIGTERM as the default does.

    PR_SET_PDEATHSIG (Linux) makes the kernel kill a worker whose parent died, even by
    SIGKILL, so no orphan keeps computing. A forked worker would otherwise inherit the
    command's handlers (`signals.handled`: SIGTERM's, the timer's, the unraisable hook).
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    if hasattr(signal, "SIGALRM"):
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
    sys.unraisablehook = sys.__unraisablehook__
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)


_PR_SET_PDEATHSIG = 1


def process_pool(jobs: int, start_method: str | None = None) -> cf.ProcessPoolExecutor:
    """A process pool of `jobs` workers that die with us.

    Workers are forked on Linux (they inherit the imported modules and the compiled motor
    callback, loaded here once for all of them) and spawned elsewhere, or when a library
    of `FORK_UNSAFE` is loaded; `start_method` forces one.
    """
    context = _context(start_method)
    if context.get_start_method() == "fork":
        from ..physics.motor_callbacks import load_compiled_motor

        load_compiled_motor()
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=worker_setup)


class WorkerDied(RuntimeError):
    """The process running an item ended without a result (killed, or exited), or the
    cluster worker running it was lost (`how` says so)."""

    def __init__(self, exitcode: int | None = None, how: str | None = None) -> None:
        if how is None and exitcode is not None and exitcode < 0:
            how = f"its worker process died (killed by signal {-exitcode} "
            how += f"({signal.Signals(-exitcode).name}))"
        elif how is None:
            how = f"its worker process died (exited with status {exitcode})"
        super().__init__(how)
        self.exitcode = exitcode


def _alone(fun, item, conn) -> None:
    worker_setup()
    try:
        conn.send((True, fun(item)))
    except BaseException as exc:  # sent back, raised in the parent
        conn.send((False, exc))
    finally:
        conn.close()


def run_alone(fun: Callable, item):
    """`fun(item)` in a process of its own; WorkerDied if that process dies without a result."""
    ctx = _context()
    receive, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_alone, args=(fun, item, send), daemon=True)
    proc.start()
    send.close()
    try:
        ok, value = receive.recv()
    except EOFError:
        proc.join()
        raise WorkerDied(proc.exitcode) from None
    except BaseException:  # interrupted: the process goes with the command
        proc.kill()
        proc.join()
        raise
    finally:
        receive.close()
    proc.join()
    if not ok:
        raise value
    return value


def _stop(pool: cf.ProcessPoolExecutor) -> None:
    """Cancel what is queued and kill the workers (the standard shutdown waits for them)."""
    processes = list(getattr(pool, "_processes", {}).values())  # no public handle before 3.14
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.kill()
    pool.shutdown(wait=False, cancel_futures=True)


POLL_S = 0.05
"""How often a wait on a pool looks for a signal received meanwhile (s)."""


def run_isolated(
    fun: Callable,
    items: list,
    jobs: int,
    done: Callable[[int, object], None],
    started: Callable[[], None] | None = None,
    pool: cf.ProcessPoolExecutor | None = None,
) -> bool:
    """`fun` on every item in a process pool, so that one item cannot take the others down.

    `done(i, result)` is called as each item finishes; `result` is a `WorkerDied` for
    an item whose own process died. When a worker dies the pool breaks and every item in
    flight loses its result: those are run again, each in a process of its own, which
    tells the guilty item (it dies again) from the healthy ones. `started()` is called
    once every item is submitted (to overlap other work with the workers'). A `pool`
    given (`process_pool`, held by the caller: `Processes.held`) is used instead of one
    of `jobs` workers, and left open unless it broke; it is stopped on an exception.

    SIGINT / SIGTERM are held while the pool is in use (`signals.deferred`: raised amid
    `concurrent.futures`' locks they would leave one held and hang the exit) and raised
    here between waits of at most `POLL_S`; the workers are then killed, not awaited.
    Returns whether the pool broke (a worker died).
    """
    lost: list[int] = []
    own = pool is None
    with signals.deferred():
        pool = process_pool(jobs) if pool is None else pool
        try:
            futures = {pool.submit(fun, item): i for i, item in enumerate(items)}
            if started is not None:
                started()
            pending = set(futures)
            while pending:
                signals.raise_pending()
                finished, pending = cf.wait(pending, POLL_S, cf.FIRST_COMPLETED)
                for future in finished:
                    try:
                        result = future.result()
                    except cf.process.BrokenProcessPool:
                        lost.append(futures[future])
                    else:
                        done(futures[future], result)
            signals.raise_pending()
        except BaseException:  # interrupted: stop the workers now, not after their runs
            _stop(pool)
            raise
        if own or lost:  # a broken pool runs nothing more
            pool.shutdown(wait=True)
    for i in sorted(lost):
        try:
            result = run_alone(fun, items[i])
        except WorkerDied as exc:
            result = exc
        done(i, result)
    return bool(lost)


_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):[0-9]{1,5}$")
"""A Dask scheduler's address as `--scheduler` takes it (distributed's own parser raised
an unpack error for inproc://x, and a half-made client hung for 20 s on 'nonsense')."""


def check_executor(executor: str, address: str | None) -> None:
    """Raise ValueError for an unknown executor or a Dask executor without an address."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; choose one of {EXECUTORS}")
    if executor == "dask" and not address:
        raise ValueError("the dask executor needs a scheduler address (--scheduler tcp://...)")
    if executor == "dask" and not _ADDRESS.match(address):
        raise ValueError(
            f"--scheduler {address!r} is no scheduler address: give tcp://host:port (or tls://)"
        )


@contextlib.contextmanager
def dask_client(address: str):
    """A `distributed.Client` connected to the scheduler at `address`, closed on exit.

    Raises
    ------
    ValueError
        dask.distributed is not installed, or the scheduler cannot be reached.
    """
    try:
        from distributed import Client
    except ImportError as exc:
        raise ValueError(
            "the dask executor needs dask.distributed (pip install 'maryland-mj[dask]')"
        ) from exc
    try:
        client = Client(address, timeout="10s")
    except Exception as exc:  # OSError, or a malformed address (inproc://x: an unpack error)
        raise ValueError(
            f"cannot reach the Dask scheduler at {address!r}: {type(exc).__name__}: {exc} "
            "(give tcp://host:port)"
        ) from None
    try:
        yield client
    finally:
        client.close()


class Workers(Protocol):
    """Where `runs.execute_many` runs its tasks (a task is one batch of runs)."""

    workers: int
    """How many tasks run at once (what the batch plan is made for)."""

    def run(
        self,
        fun: Callable,
        items: list,
        done: Callable[[int, object], None],
        started: Callable[[], None] | None = None,
    ) -> None:
        """`fun` of every item; ``done(i, result)`` as each finishes, `result` a
        `WorkerDied` for an item whose process (or cluster worker) died; `started()` once
        all are under way. An exception `fun` raises is raised here."""


class InProcess:
    """Tasks in this process, one after the other: nothing is isolated (what a task does
    to its process, it does to the command), nothing crosses a process boundary."""

    workers = 1

    def run(self, fun, items, done, started=None) -> None:
        if started is not None:
            started()
        for i, item in enumerate(items):
            done(i, fun(item))


IN_PROCESS = InProcess()
"""This process, as `Workers`."""


class Processes:
    """`workers` local worker processes, in which a task whose process dies is reported
    alone (`run_isolated`: the others' results are kept).

    Each `run` starts a pool of its own, unless the workers are `held`: then one pool
    serves every run until the block ends (replaced when a worker dies), so that its
    workers keep what they loaded and computed. A tuning maps a few points at a time:
    fresh workers per map cost ~0.5 s each (a FOPID's 6 points of 0.01 s: 542 ms a map
    against 16 ms on held workers).
    """

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))
        self._pool: cf.ProcessPoolExecutor | None = None
        self._holding = False

    @contextlib.contextmanager
    def held(self) -> Iterator[Processes]:
        """One pool for every `run` inside the block; its workers are stopped after it."""
        self._holding = True
        try:
            yield self
        except BaseException:
            if self._pool is not None:
                _stop(self._pool)
            raise
        else:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
        finally:
            self._holding, self._pool = False, None

    def run(self, fun, items, done, started=None) -> None:
        if not self._holding:  # a pool no larger than the tasks: forked workers all start
            run_isolated(fun, items, min(self.workers, len(items)) or 1, done, started)
            return
        pool, self._pool = self._pool or process_pool(self.workers), None
        if not run_isolated(fun, items, self.workers, done, started, pool=pool):
            self._pool = pool  # kept unless it broke, or was stopped by an exception


class Cluster:
    """The workers of a connected `distributed.Client`. A task is tried twice (its worker
    lost once, it runs again elsewhere); lost twice (`KilledWorker`), it is reported as
    `WorkerDied`. An exception of the task's own is raised, as `Processes` raises it: a
    run's failure is a record, so what raises is a bug (or the tuning's `TuningFailed`)."""

    def __init__(self, client) -> None:
        self.client = client

    @property
    def workers(self) -> int:
        # Asked at each plan: a cluster's workers may come and go.
        return max(1, sum(self.client.nthreads().values()))

    def run(self, fun, items, done, started=None) -> None:
        from distributed import KilledWorker, as_completed

        token = uuid.uuid4().hex[:12]
        futures = []
        try:
            futures = [
                self.client.submit(fun, item, key=f"maryland-{token}-{i}", pure=False, retries=1)
                for i, item in enumerate(items)
            ]
            if started is not None:
                started()
            index = {future.key: i for i, future in enumerate(futures)}
            for future in as_completed(futures):
                if future.status == "finished":
                    done(index[future.key], future.result())
                    continue
                exc = future.exception()
                if not isinstance(exc, KilledWorker):
                    raise exc
                lost = f"its Dask worker died ({type(exc).__name__}: {exc})"
                done(index[future.key], WorkerDied(how=lost))
        except BaseException:
            if futures:
                self.client.cancel(futures)
            raise


@contextlib.contextmanager
def open_workers(
    executor: str, *, jobs: int | None = None, address: str | None = None, isolate: bool = False
) -> Iterator[Workers]:
    """The chosen executor as `Workers`, for `runs.execute_many`.

    Parameters
    ----------
    executor : str
        One of `EXECUTORS`.
    jobs : int, optional
        Processes of the "process" executor (default: all cores); 1 runs in this process
        unless `isolate` ("sequential" is one job).
    address : str, optional
        Scheduler address of the "dask" executor (connected here, closed on exit).
    isolate : bool
        Run one job ("sequential", or "process" with one job) in a worker process
        instead of this one (user code: a controller that ends its process then takes
        down the worker, which is reported, not the command).

    Yields
    ------
    Workers
        `InProcess`, `Processes` (its pool held for the block) or `Cluster`.
    """
    check_executor(executor, address)
    workers = 1 if executor == "sequential" else default_jobs(jobs)
    if executor == "dask":
        with dask_client(address) as client:
            yield Cluster(client)
    elif workers == 1 and not isolate:
        yield IN_PROCESS
    else:
        with Processes(workers).held() as processes:
            yield processes


def chunks(items: list, n: int) -> list[list]:
    """`items` in at most `n` consecutive chunks whose sizes differ by at most one."""
    n = max(1, min(n, len(items)))
    size, extra = divmod(len(items), n)
    out, start = [], 0
    for i in range(n):
        stop = start + size + (i < extra)
        out.append(items[start:stop])
        start = stop
    return out
