"""Shared fixtures: compiled models are cached per session (compiling costs ~10 ms)."""

import pytest

from maryland_mj import load_model


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def model_uniform():
    return load_model(variant="uniform")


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
