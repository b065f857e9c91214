import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture
def plants():
    """A list to append plants to; each is closed after the test (their callbacks unregistered)."""
    made = []
    yield made
    for p in made:
        p.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _own_run_cache(tmp_path_factory, monkeypatch):
    """Each test its own run cache (testbed.app.runs.cache): never the repository's results/cache."""
    monkeypatch.setenv("TESTBED_CACHE", str(tmp_path_factory.mktemp("run-cache")))
