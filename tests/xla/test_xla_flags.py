"""airec_jax/xla/xla_flags.py: the small-loop threshold reaches XLA, merges with the user's
XLA_FLAGS, stands back when it cannot take effect, and changes no result."""
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

import airec_jax
from airec_jax.xla import xla_flags

KEY = xla_flags.KEY


def test_threshold_is_added_or_merged_never_doubled():
    t = xla_flags.THRESHOLD
    assert xla_flags.with_threshold("") == f"--xla_backend_extra_options={KEY}={t}"
    assert xla_flags.with_threshold("--xla_force_host_platform_device_count=2") == (
        f"--xla_force_host_platform_device_count=2 --xla_backend_extra_options={KEY}={t}")
    # The user's own extra options are kept, ours joins them in the same flag.
    assert xla_flags.with_threshold("--xla_backend_extra_options=a=1,b --x=1") == (
        f"--xla_backend_extra_options=a=1,b,{KEY}={t} --x=1")
    # The user's own threshold wins.
    assert xla_flags.with_threshold(f"--xla_backend_extra_options={KEY}=5") is None
    # Off takes out only the key as we set it, whatever else is there.
    ours = f"{KEY}={t}"
    assert xla_flags.without_ours(f"--x=1 --xla_backend_extra_options={ours}") == "--x=1"
    assert xla_flags.without_ours(f"--xla_backend_extra_options=a=1,{ours} --x=1") == (
        "--xla_backend_extra_options=a=1 --x=1")
    assert xla_flags.without_ours(f"--xla_backend_extra_options={KEY}=5") == (
        f"--xla_backend_extra_options={KEY}=5")


@pytest.fixture
def restore_state():
    state = xla_flags.STATE
    yield
    xla_flags.STATE = state


def test_apply_stands_back_when_off_late_or_set_by_the_user(monkeypatch, restore_state):
    jax.devices()               # XLA has read the real XLA_FLAGS; "--x=1" is never parsed
    monkeypatch.setenv("XLA_FLAGS", "--x=1")
    monkeypatch.setenv(xla_flags.ENV_OFF, "0")
    assert xla_flags.apply() == "off" and os.environ["XLA_FLAGS"] == "--x=1"
    assert "off" in xla_flags.describe() and "XLA default" in xla_flags.describe()
    monkeypatch.setattr(xla_flags, "_backends_started", lambda: False)
    inherited = f"--x=1 --xla_backend_extra_options={KEY}={xla_flags.THRESHOLD}"
    monkeypatch.setenv("XLA_FLAGS", inherited)
    assert xla_flags.apply() == "off" and os.environ["XLA_FLAGS"] == "--x=1"
    monkeypatch.undo()
    monkeypatch.setenv("XLA_FLAGS", "--x=1")
    monkeypatch.setenv(xla_flags.ENV_OFF, "1")
    # In this process JAX's backends are up: the flag could no longer take effect.
    assert xla_flags.apply() == "late" and os.environ["XLA_FLAGS"] == "--x=1"
    monkeypatch.setattr(xla_flags, "_backends_started", lambda: False)
    assert xla_flags.apply() == "set"
    assert os.environ["XLA_FLAGS"] == f"--x=1 --xla_backend_extra_options={KEY}={xla_flags.THRESHOLD}"
    assert xla_flags.apply() == "user"           # already there: left as it is


def test_the_threshold_is_in_effect_in_this_process():
    """conftest imports airec_jax before JAX starts: a loop over a 64 KiB carry, far above
    XLA's default 1024-byte threshold, is compiled as one small call."""
    assert f"{KEY}={xla_flags.THRESHOLD}" in os.environ["XLA_FLAGS"]
    f = jax.jit(lambda x: jax.lax.fori_loop(0, 3, lambda i, x: x.at[i].add(1.0), x))
    assert 'xla_cpu_small_call="true"' in f.lower(jnp.zeros(16384)).compile().as_text()


@pytest.mark.slow
def test_episodes_are_identical_with_the_flag_off(tmp_path):
    """The same CLI cell with the threshold on (inherited) and off (AIREC_XLA_SMALL_LOOPS=0
    takes the inherited key out): every episode equal."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(airec_jax.__file__)))
    outs = {}
    for side, value in (("on", "1"), ("off", "0")):
        env = dict(os.environ, AIREC_XLA_SMALL_LOOPS=value, PYTHONPATH=root)
        out = tmp_path / f"{side}.json"
        p = subprocess.run([sys.executable, "-m", "airec_jax.cli", "run", "--domain",
                            "maintenance", "--sims", "32", "--episodes", "3", "--json",
                            str(out)], cwd=root, env=env, capture_output=True, text=True,
                           timeout=600)
        assert p.returncode == 0, p.stderr
        outs[side] = json.loads(out.read_text())
    assert f"{KEY}={xla_flags.THRESHOLD}" in outs["on"]["xla_loops"]
    assert "XLA default" in outs["off"]["xla_loops"], outs["off"]["xla_loops"]
    for k in ("episode_returns", "episode_undiscounted_returns", "episode_steps"):
        assert outs["on"][k] == outs["off"][k], k
