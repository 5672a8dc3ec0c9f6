"""Where independent work runs: in this process, a local process pool, or a Dask cluster.

Runs of a study, cases of a sweep and the cost evaluations of a tuning all go through
this module. `EXECUTORS` names the choices; `process_pool` is the one place that decides
how local workers start (forked on Linux: they inherit the imported modules and start in
milliseconds; spawned elsewhere, and where a deep-learning library is loaded);
`dask_client` connects to a `dask.distributed` scheduler (no home-made scheduler);
`open_map` gives an order-preserving ``map`` over any of them, for optimisers that
evaluate a batch of points at a time; `batched_map` hands such a map's items to a
function that evaluates many at once (`fun.many`) in one batch where one worker runs them
(one item per task on a pool of several), and `run_isolated_batches` runs batches of
items so that only an item whose process dies fails.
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
from collections.abc import Callable, Iterable, Iterator

from .. import signals

__all__ = [
    "EXECUTORS",
    "BatchTask",
    "WorkerDied",
    "batched_map",
    "chunks",
    "dask_client",
    "default_jobs",
    "open_map",
    "process_pool",
    "run_alone",
    "run_isolated",
    "run_isolated_batches",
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
    command's SIGTERM handler.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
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
    """The process running an item ended without a result (killed, or exited)."""

    def __init__(self, exitcode: int | None) -> None:
        if exitcode is not None and exitcode < 0:
            how = f"killed by signal {-exitcode} ({signal.Signals(-exitcode).name})"
        else:
            how = f"exited with status {exitcode}"
        super().__init__(f"its worker process died ({how})")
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
) -> None:
    """`fun` on every item in a process pool, so that one item cannot take the others down.

    `done(i, result)` is called as each item finishes; `result` is a `WorkerDied` for
    an item whose own process died. When a worker dies the pool breaks and every item in
    flight loses its result: those are run again, each in a process of its own, which
    tells the guilty item (it dies again) from the healthy ones. `started()` is called
    once every item is submitted (to overlap other work with the workers').

    SIGINT / SIGTERM are held while the pool is in use (`signals.deferred`: raised amid
    `concurrent.futures`' locks they would leave one held and hang the exit) and raised
    here between waits of at most `POLL_S`; the workers are then killed, not awaited.
    """
    lost: list[int] = []
    with signals.deferred():
        pool = process_pool(jobs)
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
        pool.shutdown(wait=True)
    for i in sorted(lost):
        try:
            result = run_alone(fun, items[i])
        except WorkerDied as exc:
            result = exc
        done(i, result)


def run_isolated_batches(
    fun: Callable,
    items: list,
    batches: list[list[int]],
    jobs: int,
    done: Callable[[int, object], None],
    started: Callable[[], None] | None = None,
) -> None:
    """`run_isolated` of `items` grouped into `batches` (lists of item positions).

    A batch of several items goes to one worker as ``fun.many(its items)`` (a list of
    results equal to `fun` item by item), one of a single item as `fun(item)`.
    `done(i, result)` is called per item. A batch whose process dies is run again in a
    process of its own (`run_isolated`); if it dies there too, each of its items is run
    alone, so that only the guilty one gets a `WorkerDied`.
    """
    task = BatchTask(fun)

    def batch_done(b: int, result) -> None:
        members = batches[b]
        if isinstance(result, WorkerDied) and len(members) > 1:
            for i in members:  # the batch died twice: each item alone tells the guilty one
                try:
                    done(i, run_alone(fun, items[i]))
                except WorkerDied as exc:
                    done(i, exc)
            return
        results = [result] if isinstance(result, WorkerDied) else result
        for i, one in zip(members, results, strict=True):
            done(i, one)

    grouped = [[items[i] for i in members] for members in batches]
    run_isolated(task, grouped, jobs, batch_done, started=started)


class BatchTask:
    """What a worker runs for one batch of `run_isolated_batches` (picklable when `fun` is)."""

    def __init__(self, fun: Callable) -> None:
        self.fun = fun

    def __call__(self, items: list) -> list:
        if len(items) == 1:
            return [self.fun(items[0])]
        return list(self.fun.many(items))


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


Map = Callable[[Callable, Iterable], list]


class _PoolMap:
    """An order-preserving ``map(fun, items) -> list`` that knows how many items it runs
    at once (`workers`: 1 in this process, the pool's processes, the cluster's threads)."""

    def __init__(self, run: Map, workers: Callable[[], int]) -> None:
        self._run, self._workers = run, workers

    def __call__(self, fun: Callable, items: Iterable) -> list:
        return self._run(fun, items)

    @property
    def workers(self) -> int:
        return max(1, int(self._workers()))


@contextlib.contextmanager
def open_map(
    executor: str, *, jobs: int | None = None, address: str | None = None, isolate: bool = False
) -> Iterator[Map]:
    """An order-preserving ``map(fun, items) -> list`` on the chosen executor.

    Parameters
    ----------
    executor : str
        One of `EXECUTORS`.
    jobs : int, optional
        Processes of the "process" executor (default: all cores); 1 runs in this process
        unless `isolate` ("sequential" is one job).
    address : str, optional
        Scheduler address of the "dask" executor.
    isolate : bool
        Run one job ("sequential", or "process" with one job) in one worker process
        instead of this one (user code: a controller that ends its process then takes
        down the worker, which is reported, not the command).

    Yields
    ------
    callable
        ``map(fun, items)``; `fun` must be picklable for "process" and "dask". Its
        ``workers`` attribute is how many items it runs at once (for `batched_map`).
    """
    check_executor(executor, address)
    one_job = executor == "sequential" or (executor == "process" and default_jobs(jobs) == 1)
    if one_job and not isolate:
        yield _PoolMap(lambda fun, items: list(map(fun, items)), lambda: 1)
    elif executor in ("sequential", "process"):
        workers = 1 if executor == "sequential" else default_jobs(jobs)
        with process_pool(workers) as pool:
            yield _PoolMap(lambda fun, items: list(pool.map(fun, items)), lambda: workers)
    else:
        with dask_client(address) as client:

            def dask_map(fun, items):
                futures = client.map(fun, list(items), pure=False)
                try:
                    return client.gather(futures)
                finally:
                    client.cancel(futures)

            # Asked at each map: a cluster's workers may come and go.
            yield _PoolMap(dask_map, lambda: sum(client.nthreads().values()))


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


def batched_map(pool_map: Map) -> Map:
    """`pool_map` for functions that evaluate many items at once: one batch per map
    where the map has one worker, one item per task where it has several.

    A function with a ``many(items) -> list`` method (equal item by item to calling it
    on each, e.g. `experiments.tuning.TuningCost`, which runs its items as one
    `simulate_batch`) gets all the items of a map in one call when ``pool_map.workers``
    is 1 (the batch shares the per-period Python work: 1.11x the cost evaluations per
    second of one run at a time, `benchmarks/tuning_rate.py`). A map of several
    workers keeps one item per task, which lets the pool balance runs that stop early
    (diverging points) and cases of unequal cost: a `tune --budget 400` of PID and
    FOPID with one chunk per worker took 749 s against 472 s one item per task, with the
    same gains bit for bit, on 2 processes (docs/batching.md). Any other function is
    mapped item by item. The results come back in item order either way.

    Parameters
    ----------
    pool_map : callable
        A map of `open_map` (or any order-preserving ``map``; without ``workers``, one
        worker).

    Returns
    -------
    callable
        ``map(fun, items) -> list``.
    """

    def mapped(fun: Callable, items: Iterable) -> list:
        items = list(items)
        if not hasattr(fun, "many") or len(items) < 2 or getattr(pool_map, "workers", 1) > 1:
            return list(pool_map(fun, items))
        (values,) = pool_map(BatchTask(fun), [items])
        return values

    return mapped
