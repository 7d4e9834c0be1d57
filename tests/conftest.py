import os

import pytest

from airec_jax.runner import enable_compilation_cache

enable_compilation_cache()


@pytest.fixture(scope="session")
def repo_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
