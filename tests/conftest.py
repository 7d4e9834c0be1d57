import os

import pytest

# Tests compile far more than they play: wide capacity buckets let their small budgets
# share executables (results do not depend on the bucket; test_capacity pins that).
os.environ.setdefault("AIREC_CAPACITY_FACTOR", "8")

from airec_jax.runner import enable_compilation_cache

enable_compilation_cache()


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most 4 (each holds its own JAX and its
    executables in memory; beyond a few, compiles compete for memory bandwidth)."""
    return max(1, min(os.cpu_count() or 1, 4))


@pytest.fixture(scope="session")
def repo_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
