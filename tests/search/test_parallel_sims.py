"""Wave-parallel search (parallel_sims = W > 1): tree invariants, no virtual visit left
behind, determinism, and W = 1 as the sequential algorithm (see test_search)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.play import belief as belief_lib
from airec_jax.search import lane_search, relevance
from airec_jax.config import ConfigError, PlannerConfig, make_knobs
from airec_jax.play.batch import batch_keys, run_batch
from airec_jax.play.runner import batched_params

MAINT = registry.get("maintenance").domain
ASSEMBLY = registry.get("assembly").domain


def _search(domain, cfg, B=3, seed=0):
    """search_lanes, also returning the TreeSet (virtual visits included)."""
    knobs = make_knobs(domain)
    params = batched_params(domain, {}, B)
    keys = jax.random.split(jax.random.PRNGKey(seed), B)
    bel, cnt = jax.vmap(lambda k, p: belief_lib.initial_belief(domain, cfg, k, p))(keys, params)
    table = jax.vmap(lambda _: relevance.empty_table(domain))(jnp.arange(B))

    @jax.jit
    def run(keys, bel, cnt, table, params):
        eng = lane_search.Engine(domain, cfg, knobs, B)
        active = jnp.ones((B,), bool)
        lanes = eng.start(keys, bel, cnt, eng.first_sims(active))
        ts, lanes, outs, table = eng.run(eng.fresh(active), lanes, eng.empty_outs(), table,
                                         lane_search.lane_params(params, eng.W), keys, bel,
                                         cnt, lambda l: jnp.all(l.sim >= eng.N))
        return ts, outs
    return run(keys, bel, cnt, table, params)


# Each case compiles its own program (~25 s): two by default, each domain and each wave
# width once; the other two with -m slow (CI runs both).
@pytest.mark.parametrize("domain,W,burst", [
    pytest.param(MAINT, 16, 3, id="16-3-maintenance"),
    pytest.param(ASSEMBLY, 4, 1, id="4-1-assembly"),
    pytest.param(MAINT, 4, 1, id="4-1-maintenance", marks=pytest.mark.slow),
    pytest.param(ASSEMBLY, 16, 3, id="16-3-assembly", marks=pytest.mark.slow)])
def test_wave_tree_invariants(domain, W, burst):
    N = 48
    ts, outs = _search(domain, PlannerConfig(planner="rage", num_simulations=N,
                                             parallel_sims=W, rollout_burst=burst))
    t = ts.trees
    np.testing.assert_array_equal(np.asarray(t.node_visits[:, 0]), N)        # root = N
    np.testing.assert_array_equal(np.asarray(t.child_visits[:, 0].sum(1)), N)
    nodes = np.asarray(t.num_nodes)
    assert (nodes >= 2).all() and (nodes <= N + 1).all()
    # One hash entry per non-root node: insertion was deduplicated.
    np.testing.assert_array_equal(np.asarray((t.hash_keys != -1).sum(1)), nodes - 1)
    assert len(set(np.asarray(t.hash_vals[0])[np.asarray(t.hash_keys[0]) != -1])) == nodes[0] - 1
    # Every virtual visit was removed by its simulation's backup.
    assert int(jnp.abs(ts.vl_node).sum()) == 0 and int(jnp.abs(ts.vl_child).sum()) == 0
    # Every simulation index ran exactly once (each wrote its depth-1 record).
    assert int(ts.next_sim.min()) >= N


@pytest.mark.slow
def test_wave_episodes_deterministic_and_batch_independent():
    cfg = PlannerConfig(num_simulations=32, parallel_sims=8)
    p = batched_params(MAINT, {}, 6)
    knobs = make_knobs(MAINT)
    a = run_batch(MAINT, cfg, batch_keys(2, np.arange(6)), p, knobs)
    b = run_batch(MAINT, cfg, batch_keys(2, np.arange(6)), p, knobs, lanes=2)
    alone = run_batch(MAINT, cfg, batch_keys(2, np.array([4])), batched_params(MAINT, {}, 1),
                      knobs)
    for f in ("discounted_return", "actions", "observations", "steps"):
        np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
        np.testing.assert_array_equal(np.asarray(getattr(a, f))[4],
                                      np.asarray(getattr(alone, f))[0])


def test_parallel_sims_validation():
    with pytest.raises(ConfigError, match="parallel_sims must be at most"):
        PlannerConfig(num_simulations=8, parallel_sims=16)
    with pytest.raises(ConfigError, match="parallel_sims must be a positive integer"):
        PlannerConfig(parallel_sims=0)
    with pytest.raises(ConfigError, match="rollout_burst must be a positive integer"):
        PlannerConfig(rollout_burst=0)
