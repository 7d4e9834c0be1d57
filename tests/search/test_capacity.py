"""Capacity buckets: one executable per bucket of budgets, bit-identical to an exact one."""
import dataclasses

import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.play import stream
from airec_jax.search import capacity
from airec_jax.play.batch import compile_batch
from airec_jax.config import ConfigError, PlannerConfig
from tests.helpers import REJECTION_BUCKET_GROUP, rejection_bucket_batch

MAINT = registry.get("maintenance").domain
FIELDS = ("discounted_return", "actions", "observations", "rewards", "steps", "belief_size",
          "reinvigorated", "intent_posterior", "root_visits", "q_values")


def test_buckets(monkeypatch):
    assert [capacity.bucket(n, 8) for n in (1, 32, 33, 256, 257, 2048, 131072)] == \
        [32, 32, 256, 256, 2048, 2048, 131072]
    assert [capacity.bucket(n, 2) for n in (1, 32, 33, 64, 100, 1024, 1025)] == \
        [32, 32, 64, 64, 128, 1024, 2048]
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "2")
    assert capacity.bucket(1024) == 1024                  # the default: exact at 2^k
    for bad in ("1", "x", "-4"):
        monkeypatch.setenv("AIREC_CAPACITY_FACTOR", bad)
        with pytest.raises(ConfigError, match="AIREC_CAPACITY_FACTOR must be an integer"):
            capacity.bucket(10)
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    cfg = PlannerConfig(num_simulations=40, num_particles=300)
    ex = capacity.exec_config(MAINT, cfg)
    assert (ex.num_simulations, ex.num_particles) == (256, 2048)
    # A bucket whose child keys would overflow int32 keeps the exact capacity.
    big = PlannerConfig(num_simulations=140000)
    assert capacity.exec_config(MAINT, big).num_simulations in (140000, capacity.bucket(140000))
    A, O = MAINT.num_actions, MAINT.num_obs
    if (capacity.bucket(140000) + 1) * A * O >= 2 ** 31:
        assert capacity.exec_config(MAINT, big).num_simulations == 140000


def test_transforms_rule_by_hand():
    # K = max(1, P // 16): one transform at least, then one per 16 particles (floor).
    import jax
    import jax.numpy as jnp
    from airec_jax.config import transforms_for
    P = [1, 2, 15, 16, 17, 31, 32, 33, 100, 1024, 1025, 4096]
    K = [1, 1, 1, 1, 1, 1, 2, 2, 6, 64, 64, 256]
    assert [transforms_for(p) for p in P] == K
    # The static config (belief capacity P + K) and the traced budget of a bucket
    # executable (capacity.transforms of an int32 knob, under jit) both follow it.
    for p, k in zip(P, K):
        cfg = PlannerConfig(num_simulations=4096, num_particles=p)
        assert (cfg.num_transforms, cfg.belief_capacity) == (k, p + k)
        assert capacity.transforms(cfg, {}) == k
    big = PlannerConfig(num_simulations=4096)      # its static P (4096) is not the one read
    traced = jax.jit(lambda p: capacity.transforms(big, {capacity.PARTICLES: p}))
    assert [int(traced(jnp.int32(p))) for p in P] == K


@pytest.mark.xdist_group(REJECTION_BUCKET_GROUP)
def test_bucket_executable_equals_exact_and_is_shared(monkeypatch):
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    # A budget far inside its buckets, with the rejection update (tests.helpers).
    dom, cfg, keys, params, knobs, lanes = rejection_bucket_batch()
    assert dom is MAINT
    exact = stream.run_stream(MAINT, cfg, keys, params, knobs, lanes, lanes)
    shared = compile_batch(MAINT, cfg, keys, params, knobs, lanes=lanes)
    got = shared(keys, params, knobs)
    for f in FIELDS:
        np.testing.assert_array_equal(np.asarray(got[f]), np.asarray(exact[f]), err_msg=f)
    assert int(np.asarray(exact["reinvigorated"]).sum()) > 0   # the top-up ran
    assert np.all(np.asarray(exact["steps"]) >= 1)               # whole episodes played

    # Another budget of the same buckets runs on the same executable, with its own budget.
    other = compile_batch(MAINT, PlannerConfig(num_simulations=200, num_particles=1000,
                                               belief_update="rejection"),
                          keys, params, knobs, lanes=lanes)
    assert other._compiled is shared._compiled
    res = other(keys, params, knobs)
    assert int(np.asarray(res.root_visits)[:, 0].sum(-1).max()) == 200
    assert int(np.asarray(got.root_visits)[:, 0].sum(-1).max()) == 40


def test_compile_cell_reuses_the_bucket_executable(monkeypatch):
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    from airec_jax.play.runner import compile_cell, executable_key
    first = compile_cell("tiger", None, "pomcp", 24, 3, seed=1)
    again = compile_cell("tiger", None, "pomcp", 9, 3, seed=7)      # same bucket (32)
    assert again["reused"] and isinstance(first["seconds"], float)
    # The next bucket (256) is another executable: its key differs (the key is what
    # `airec sweep --compile-only` groups cells by; comparing keys compiles nothing).
    key = executable_key("tiger", None, "pomcp", 24, 3)
    assert executable_key("tiger", None, "pomcp", 9, 3, seed=7) == key
    assert executable_key("tiger", None, "pomcp", 40, 3) != key
    assert executable_key("tiger", None, "pomcp", 24, 4) != key     # another batch shape


def test_pgs_and_rage_share_one_executable(monkeypatch):
    # PGS is RAGE with IRE switched off by a traced flag (airec_jax.search.switches), so
    # one program serves both; POMCP keeps its own (no PGS look-ahead to pay for).
    from airec_jax.config import PlannerConfig
    from airec_jax.play.runner import executable_key
    from airec_jax.search import switches
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    key = lambda planner, sims=24, **kw: executable_key("maintenance", "medium", planner,
                                                         sims, 3, **kw)
    assert key("pgs") == key("rage") == key("pgs", sims=9) != key("pomcp")
    assert key("rage", ire=False) == key("rage")
    assert key("pgs", shaping=False) != key("pgs")           # another code path
    for planner, on in (("pgs", False), ("rage", True)):
        cfg = PlannerConfig(planner=planner, num_simulations=24)
        _, kn = capacity.shared(MAINT, cfg, {})
        assert bool(kn[switches.IRE_ON]) is on
        assert capacity.exec_config(MAINT, cfg).use_ire
    pomcp = PlannerConfig(num_simulations=24)
    assert switches.IRE_ON not in capacity.shared(MAINT, pomcp, {})[1]
    assert capacity.exec_config(MAINT, pomcp) == dataclasses.replace(pomcp, num_simulations=32,
                                                                     num_particles=32)
    assert switches.ire_on({}) is True and switches.ire_on(None) is True
