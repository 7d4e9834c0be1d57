import json
import os
import time

import pytest

# Tests compile far more than they play: wide capacity buckets let their small budgets
# share executables (results do not depend on the bucket; test_capacity pins that).
os.environ.setdefault("AIREC_CAPACITY_FACTOR", "8")
# The CLI started as a subprocess uses one JAX CPU device, as the test process does, so a
# CLI run and an in-process run of the same cell share one executable through the
# compilation cache (the device-count flag is not part of its key). Tests of sharding
# set their own device count.
os.environ.setdefault("AIREC_CPU_DEVICES", "1")

from airec_jax.play.runner import enable_compilation_cache

enable_compilation_cache()


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core, at most 4 (each holds its own JAX and its
    executables in memory; beyond a few, compiles compete for memory bandwidth)."""
    return max(1, min(os.cpu_count() or 1, 4))


@pytest.fixture(scope="session")
def repo_root():
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# --compile-report PATH: one JSON line per test (its wall seconds, the XLA compile seconds
# spent in this process and the functions compiled), to see which tests pay for which
# programs; `python3 scripts/compile_report.py PATH` sums it up. Compiles in a CLI
# subprocess are not seen (they count in wall seconds only). Appends, one line at a time,
# so xdist workers can share the file.
def pytest_addoption(parser):
    parser.addoption("--compile-report", metavar="PATH", default=None,
                     help="append one JSON line per test: wall and XLA compile seconds")


def pytest_configure(config):
    path = config.getoption("--compile-report")
    if path:
        config.pluginmanager.register(_CompileReport(path), "airec-compile-report")


class _CompileReport:
    def __init__(self, path):
        import jax
        from jax._src import dispatch
        self.path, self.events, self.t0 = path, [], 0.0
        event = dispatch.BACKEND_COMPILE_EVENT

        def listener(name, seconds, **kw):
            if name == event:
                self.events.append((kw.get("fun_name"), round(seconds, 2)))
        jax.monitoring.register_event_duration_secs_listener(listener)

    def pytest_runtest_setup(self, item):
        self.events, self.t0 = [], time.time()

    def pytest_runtest_teardown(self, item):
        line = json.dumps({"id": item.nodeid, "wall": round(time.time() - self.t0, 2),
                           "compile": round(sum(s for _, s in self.events), 2),
                           "compiled": self.events})
        with open(self.path, "a") as f:
            f.write(line + "\n")
