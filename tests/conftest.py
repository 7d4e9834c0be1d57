import os

import pytest

# Tests compile far more than they play: wide capacity buckets let their small budgets
# share executables (results do not depend on the bucket; test_capacity pins that).
os.environ.setdefault("AIREC_CAPACITY_FACTOR", "8")
# The CLI started as a subprocess uses one JAX CPU device, as the test process does, so a
# CLI run and an in-process run of the same cell share one executable through the
# compilation cache (the device-count flag is not part of its key). Tests of sharding
# set their own device count.
os.environ.setdefault("AIREC_CPU_DEVICES", "1")

from airec_jax.runner import enable_compilation_cache

enable_compilation_cache()


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most 4 (each holds its own JAX and its
    executables in memory; beyond a few, compiles compete for memory bandwidth)."""
    return max(1, min(os.cpu_count() or 1, 4))


@pytest.fixture(scope="session")
def repo_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
