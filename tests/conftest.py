"""Shared fixtures: compiled models are cached per session (compiling costs ~10 ms)."""

import pytest

from maryland_mj import load_model


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def model_uniform():
    return load_model(variant="uniform")
