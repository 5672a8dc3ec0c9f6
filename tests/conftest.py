"""Shared fixtures: compiled models are cached per session (compiling costs ~10 ms); the
checker of the command line's bad-input contract; a user's controller file; workers that
count the tasks they are given."""

from pathlib import Path

import pytest

from maryland_mj import load_model


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def model_uniform():
    return load_model(variant="uniform")


class _CountingWorkers:
    """`executors.Workers` of `workers` tasks at once that runs them here and counts the
    runs of each task."""

    def __init__(self, workers):
        self.workers, self.tasks = workers, []

    def run(self, fun, items, done, started=None):
        for i, item in enumerate(items):
            self.tasks.append(len(item))
            done(i, fun(item))


@pytest.fixture
def counting_workers():
    """The class of `Workers` that count their tasks' runs: ``counting_workers(2)``."""
    return _CountingWorkers


@pytest.fixture
def dask_scheduler():
    """The address of a two-worker Dask LocalCluster bound to loopback (skipped without
    dask.distributed)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=50,
    ) as cluster:
        yield cluster.scheduler_address


# ---------------------------------------------------- the command line's bad-input contract


def _bad_input(capsys, argv, message, *absent):
    """Run the command; assert exit 2, exactly one stderr line containing `message`, and
    that none of the paths `absent` was written."""
    from maryland_mj import cli

    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("maryland-bench") and message in lines[0], lines[0]
    for path in absent:
        assert not Path(path).exists(), path


@pytest.fixture
def bad_input():
    """The checker `bad_input(capsys, argv, message, *absent)` of a command refused as bad
    input: exit 2, one line on stderr naming what was wrong, nothing written."""
    return _bad_input


@pytest.fixture
def short_options():
    """Command-line options of a short run: 0.2 s, quiet, no figures."""
    return ["--duration", "0.2", "--quiet", "--no-figures"]


def _never_called(*args, **kwargs):
    raise AssertionError("the work started before the input was checked")


@pytest.fixture
def never_called():
    """A stand-in for the work (`simulate`, a grid builder, ...) that must not start,
    because the input is to be refused first."""
    return _never_called


# ----------------------------------------------------------------- a user's controller file

USER_CONTROLLERS = """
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


@pytest.fixture
def user_controllers_source():
    """The source of `user_controllers`: Fine (a position P of gain 300 plus the
    feed-forward voltage), Killer (kills its process after 0.05 s), Exits (raises
    SystemExit), NaNConfig (Fine with a NaN setting)."""
    return USER_CONTROLLERS


@pytest.fixture
def user_controllers(tmp_path, user_controllers_source):
    """A user's controller file, `user_controllers_source` written to tmp_path/user.py."""
    path = tmp_path / "user.py"
    path.write_text(user_controllers_source)
    return path
