"""The episode batch sharded over 2 host devices gives the single-device results."""
import json
import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, jax, jax.numpy as jnp, numpy as np
from airec_jax.model import registry
from airec_jax.config import PlannerConfig, make_knobs
from airec_jax.play.batch import run_batch, run_batch_sharded, batch_keys
from airec_jax.play.runner import run_cell
assert jax.device_count() == 2, jax.devices()
# Tiger (one small executable per device count): sharding is the same for every domain.
dom = registry.get("tiger").domain
cfg = PlannerConfig(planner="pomcp", num_simulations=16)
# 7 episodes: padded to 8 for the two devices, the padding dropped.
params = jax.tree.map(lambda x: jnp.broadcast_to(x, (7,)), dom.make_params())
keys, knobs = batch_keys(5, np.arange(7)), make_knobs(dom)
a = run_batch(dom, cfg, keys, params, knobs)
b = run_batch_sharded(dom, cfg, keys, params, knobs, lanes=2)
assert b.discounted_return.shape == (7,)
same = all(np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
           for f in ("discounted_return", "actions", "observations", "steps"))
cell = run_cell("tiger", None, "pomcp", 16, 4, 0)
print(json.dumps({"same": same, "device": cell["device"], "returns": cell["episode_returns"]}))
"""


@pytest.mark.slow
def test_two_host_devices_match_one():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    p = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                       env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["same"]
    assert out["device"].endswith("x2")
    from airec_jax.play.runner import run_cell
    single = run_cell("tiger", None, "pomcp", 16, 4, 0)
    assert single["episode_returns"] == out["returns"]


def test_one_device_per_usable_core(monkeypatch):
    # A job pinned to some cores (taskset, a batch scheduler) gets one device per core it
    # may use, not per core of the machine; AIREC_CPU_DEVICES and XLA_FLAGS still win.
    from airec_jax.play import runner
    monkeypatch.delenv("AIREC_CPU_DEVICES", raising=False)
    if hasattr(os, "sched_getaffinity"):
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3})
        monkeypatch.setattr(os, "cpu_count", lambda: 64)
        assert runner.usable_cpu_cores() == 1
    for env, want in (({}, f"count={runner.usable_cpu_cores()}"),
                      ({"AIREC_CPU_DEVICES": "3"}, "count=3")):
        monkeypatch.setenv("XLA_FLAGS", "--foo")
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        runner.use_all_cpu_cores()
        assert os.environ["XLA_FLAGS"] == f"--foo --xla_force_host_platform_device_count={want[6:]}"
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    runner.use_all_cpu_cores()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2"
