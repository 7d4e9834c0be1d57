"""The search core against numbers computed by hand (issue #11 item 6).

The other search tests compare the searches with each other (bit for bit) or check
statistics; a bug shared by both searches, or one that only shifts a number, passes them.
Here every expected value is derived in the comments from the rules
(docs/models.md#search-and-statistics, docs/models.md#ire): UCB scores, a rollout's
discounted return, the Q values, visit counts and IRE table after 1-4 simulations of both
searches on a deterministic toy domain, and the IRE revision.
"""
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.search import lane_search, relevance, search, tree as tree_lib
from airec_jax.config import PlannerConfig, make_knobs
from tests.chain_domain import CHAIN

ASM = registry.get("assembly").domain


# ---- (a) UCB: Q(a) + c sqrt(ln(N_v + 1) / n_a), n_a = 0 first, random exact ties --------
@functools.lru_cache(maxsize=None)
def _ucb():
    return jax.jit(tree_lib.ucb_rows)


def ucb_pick(n, value, nv, c, legal=(True, True, True), virtual=None, virtual_node=None,
             seed=0):
    f = _ucb()
    v = None if virtual is None else jnp.asarray(virtual, jnp.int32)
    vn = None if virtual_node is None else jnp.int32(virtual_node)
    return int(f(jax.random.PRNGKey(seed), jnp.asarray(n, jnp.int32),
                 jnp.asarray(value, jnp.float32), jnp.int32(nv),
                 jnp.asarray(legal, bool), jnp.float32(c), v, vn))


def bonus(c, nv, n):
    return c * math.sqrt(math.log(nv + 1) / n)


@pytest.mark.parametrize("n0,n1,nv,c,q0", [
    # ln 5 = 1.6094: bonuses 2*sqrt(1.6094/3) = 1.4648 and 2*sqrt(1.6094) = 2.5373, so
    # action 1 (visited once) ties action 0 (Q 5, three visits) at Q1 = 5 - 1.0725 = 3.9275.
    (3, 1, 4, 2.0, 5.0),
    # N_v (node visits, 10) is not the sum of the rows (7): ln 11 = 2.3979; bonuses
    # 30*sqrt(2.3979/5) = 20.775, 30*sqrt(2.3979/2) = 32.849: tie at Q1 = -1 - 12.074.
    (5, 2, 10, 30.0, -1.0),
    # One visit each side but different counts of the node: ln 2 = 0.6931, n = 1 and 4:
    # 0.5*0.8326 = 0.4163 and 0.5*0.4163 = 0.2081: tie at Q1 = 0.25 + 0.2081.
    (1, 4, 1, 0.5, 0.25),
])
def test_ucb_scores_tie_where_the_hand_formula_says(n0, n1, nv, c, q0):
    # Q1 at which both scores are equal; 1e-3 above it action 1 wins, below it action 0.
    q1_tie = q0 + bonus(c, nv, n0) - bonus(c, nv, n1)
    for eps, want in ((1e-3, 1), (-1e-3, 0)):
        q1 = q1_tie + eps
        got = ucb_pick([n0, n1, 0], [q0 * n0, q1 * n1, 0.0], nv, c, (True, True, False))
        assert got == want, (q1_tie, eps, got)


def test_ucb_mean_is_value_over_visits():
    # Equal bonuses (n = 2 each): value (9, 8) -> Q (4.5, 4), action 0. With n (3, 2) the
    # means are (3, 4): c = 0 leaves only them, action 1 (the larger mean, not sum).
    assert ucb_pick([2, 2, 0], [9.0, 8.0, 0.0], 4, 1.0, (True, True, False)) == 0
    assert ucb_pick([3, 2, 0], [9.0, 8.0, 0.0], 5, 0.0, (True, True, False)) == 1


def test_ucb_untried_first_and_illegal_never():
    # An untried legal action scores 1e10: it beats any visited one, whatever its mean.
    assert ucb_pick([5, 0, 3], [5e6, 0.0, 3e6], 8, 30.0) == 1
    # An untried action that is illegal is never chosen (Q 1e6 beats Q 3.3e5 + bonus).
    assert ucb_pick([5, 0, 3], [5e6, 0.0, 1e6], 8, 30.0, (True, False, True)) == 0


def test_ucb_exact_ties_are_broken_uniformly():
    # Actions 0 and 2 both untried (score 1e10), 1 illegal: 400 keys pick 0 and 2 about
    # 200 times each (binomial sd 10), never 1.
    f = jax.jit(jax.vmap(tree_lib.ucb_rows, in_axes=(0, None, None, None, None, None)))
    picks = np.asarray(f(jax.random.split(jax.random.PRNGKey(1), 400),
                         jnp.zeros((3,), jnp.int32), jnp.zeros((3,), jnp.float32),
                         jnp.int32(0), jnp.asarray([True, False, True]), jnp.float32(30.0)))
    counts = np.bincount(picks, minlength=3)
    assert counts[1] == 0 and abs(counts[0] - 200) < 50, counts


def test_ucb_virtual_visits_enter_the_bonus_only():
    # WU-UCT (wave-parallel search): n_a + virtual_a and N_v + virtual_node in the bonus,
    # the mean from finished visits. Rows n (2, 2), value (8, 7) -> Q (4, 3.5); one
    # virtual visit on action 0 and the node: bonuses c sqrt(ln 6 / 3) and c sqrt(ln 6 / 2)
    # (ln 6 = 1.7918: 0.7728c and 0.9465c); c = 2: 4 + 1.5456 = 5.5456 > 3.5 + 1.8930 =
    # 5.3930, action 0; c = 4: 4 + 3.0912 = 7.0912 < 3.5 + 3.7860 = 7.2860, action 1.
    # Without the virtual visits both bonuses are equal: action 0.
    args = ([2, 2, 0], [8.0, 7.0, 0.0], 4)
    legal = (True, True, False)
    assert ucb_pick(*args, 2.0, legal, virtual=[1, 0, 0], virtual_node=1) == 0
    assert ucb_pick(*args, 4.0, legal, virtual=[1, 0, 0], virtual_node=1) == 1
    assert ucb_pick(*args, 4.0, legal) == 0
    # An action with only a virtual visit is no longer "untried": Q 0 + c sqrt(ln 6 / 1).
    assert ucb_pick([2, 0, 0], [8.0, 0.0, 0.0], 4, 1.0, legal, virtual=[0, 1, 0],
                    virtual_node=1) == 0


# ---- (b) a rollout's discounted return: r0 + g r1 + g^2 r2 ..., starting at discount 1 --
@functools.lru_cache(maxsize=None)
def _rollout(cap):
    cfg = PlannerConfig(num_simulations=1)
    knobs = make_knobs(CHAIN)
    return jax.jit(lambda t, depth: search.rollout(
        CHAIN, cfg, knobs, {}, jax.random.PRNGKey(0), jnp.full((1,), t, jnp.int32),
        depth, cap))


@pytest.mark.parametrize("t,depth,want", [
    (1, 1, 2 + 0.5 * 4 + 0.25 * 8),   # 6: three steps, the last terminal
    (2, 0, 4 + 0.5 * 8),              # 8
    (3, 5, 8.0),                      # one (terminal) step: discount 1 on the first reward
    (1, 4, 2 + 0.5 * 4),              # 4: the depth cap 6 stops it after depths 4 and 5
    (1, 6, 0.0),                      # at the cap: no step at all
])
def test_rollout_discounted_return(t, depth, want):
    assert float(_rollout(6)(jnp.int32(t), jnp.int32(depth))) == want


# ---- (c) backups of both searches after 1-4 simulations, by hand -----------------------
# Chain (tests/chain_domain.py), gamma 0.5, one observation, expand_after 1
# (docs/models.md#search-and-statistics: a child is created on the second visit of its
# action and descended into at once).
#
# sim 1: both root actions untried: a random one, a. No child (first visit): the return
#   is r0(a) + 0.5 * rollout(t=1) = r0(a) + 3, i.e. 4 for action 0 and 6 for action 1.
#   IRE: F = r0(a) (a rollout contributes nothing).
# sim 2: the other action. Root rows n = (1, 1), value = (4, 6).
# sim 3: equal bonuses, so the larger Q: action 1, its second visit: node 1 = (root, 1, 0)
#   is created and entered (t = 1, only action 0 legal): r = 2, no second creation, rollout
#   from t = 2 (8). Node 1's edge: 2 + 0.5 * 8 = 6; root edge: 3 + 0.5 * 6 = 6.
#   Root n = (1, 2), value = (4, 12). IRE (gamma_f = 0.25): node 1's step F = 2, the root's
#   F = 3 + 0.25 * 2 = 3.5: table n = (2, 2), S = (1 + 2, 3 + 3.5) = (3, 6.5).
# sim 4, root Q = (4, 6), bonuses c sqrt(ln 4 / 1) = 1.1774c and c sqrt(ln 4 / 2) = 0.8326c:
#   action 0 iff 4 + 1.1774c > 6 + 0.8326c, i.e. c > 5.80.
#   c = 10: action 0, second visit: node 2 = (root, 0, 0) created and entered: r = 2,
#     rollout from t = 2 (8): node 2's edge 6, root edge 1 + 0.5 * 6 = 4. Root n = (2, 2),
#     value = (8, 12). IRE: F = 2 at node 2, 1 + 0.25 * 2 = 1.5 at the root, both entry 0:
#     n = (4, 2), S = (3 + 2 + 1.5, 6.5) = (6.5, 6.5).
#   c = 4: action 1 again: node 1 (second visit of its action 0): node 2 = (1, 0, 0) is
#     created and entered at t = 2: r = 4, rollout from t = 3 (8, terminal). Node 2's edge:
#     4 + 0.5 * 8 = 8; node 1's: 2 + 0.5 * 8 = 6; root's: 3 + 0.5 * 6 = 6. Root n = (1, 3),
#     value = (4, 18). IRE: F = 4 at node 2, 2 + 0.25 * 4 = 3 at node 1 (entry 0), 3 + 0.25
#     * 3 = 3.75 at the root (entry 1): n = (2 + 2, 2 + 1) = (4, 3), S = (3 + 4 + 3,
#     6.5 + 3.75) = (10, 10.25).
#   (A UCB using ln instead of sqrt(ln) takes action 0 at c = 4: 4 + 1.386c > 6 + 0.693c.)
# Node visits and rows per node: node_visits[k], child_visits[k], child_value[k].
EXPECTED = {
    (3, 10.0): dict(nodes=2, nv=[3, 1], n=[[1, 2], [1, 0]], v=[[4, 12], [6, 0]],
                    tn=[2, 2], ts=[3, 6.5], d1=[None, None, 1]),
    (4, 10.0): dict(nodes=3, nv=[4, 1, 1], n=[[2, 2], [1, 0], [1, 0]],
                    v=[[8, 12], [6, 0], [6, 0]], tn=[4, 2], ts=[6.5, 6.5],
                    d1=[None, None, 1, 0]),
    (4, 4.0): dict(nodes=3, nv=[4, 2, 1], n=[[1, 3], [2, 0], [1, 0]],
                   v=[[4, 18], [12, 0], [8, 0]], tn=[4, 3], ts=[10, 10.25],
                   d1=[None, None, 1, 1]),
}
# Each budget is one compile of each search (the exploration constant is traced), so the
# cases stop at N = 3 and 4; sims 1 and 2 are pinned inside them: the root rows after 3
# simulations hold sim 1 and 2's returns (4 and 6) beside sim 3's.
SIM_CASES = list(EXPECTED)
GAMMA_F = 0.25   # != the domain's 0.5, so the two discounts cannot stand in for each other


def _cfg(sims):
    # pomcp with IRE switched on: uniform rollouts, no shaping, the feature table updated.
    return PlannerConfig(planner="pomcp", num_simulations=sims, ire=True)


@functools.lru_cache(maxsize=None)
def _reference(sims):
    cfg = _cfg(sims)
    belief = jnp.zeros((1, 1), jnp.int32)      # one particle: t = 0
    return jax.jit(lambda key, knobs: search.search(
        CHAIN, cfg, knobs, {}, key, belief, jnp.int32(1), relevance.empty_table(CHAIN)))


@functools.lru_cache(maxsize=None)
def _lanes(sims, B=2):
    cfg = _cfg(sims)
    belief = jnp.zeros((B, 1, 1), jnp.int32)
    table = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape),
                         relevance.empty_table(CHAIN))
    return jax.jit(lambda keys, knobs: lane_search.search_lanes(
        CHAIN, cfg, knobs, {}, keys, belief, jnp.ones((B,), jnp.int32), table,
        jnp.ones((B,), bool)))


def _outputs(which, sims, c, seed):
    """The searches' outputs as numpy, one per tree: reference (1 tree), lanes (2 trees)."""
    knobs = make_knobs(CHAIN, exploration=c, gamma_f=GAMMA_F)
    if which == "reference":
        out = _reference(sims)(jax.random.PRNGKey(seed), knobs)
        outs = [jax.tree.map(np.asarray, out)]
    else:
        keys = jnp.stack([jax.random.PRNGKey(seed), jax.random.PRNGKey(seed + 7)])
        out = jax.tree.map(np.asarray, _lanes(sims)(keys, knobs))
        outs = [jax.tree.map(lambda x: x[b], out) for b in range(2)]
    return outs


@pytest.mark.parametrize("which", ["reference", "lanes"])
@pytest.mark.parametrize("sims,c", SIM_CASES, ids=[f"N{n}-c{c:g}" for n, c in SIM_CASES])
def test_backups_after_few_simulations(which, sims, c):
    for out in _outputs(which, sims, c, seed=3):
        t = out.tree
        e = EXPECTED[(sims, c)]
        k = e["nodes"]
        assert int(t.num_nodes) == k
        np.testing.assert_array_equal(t.node_visits[:k], e["nv"])
        np.testing.assert_array_equal(t.child_visits[:k], e["n"])
        np.testing.assert_array_equal(t.child_value[:k], np.asarray(e["v"], np.float32))
        np.testing.assert_array_equal(t.node_visits[k:], 0)
        # Q = value / n, 0 where unvisited.
        q = np.asarray(tree_lib.q_values(out.tree, 0))
        np.testing.assert_array_equal(q, np.asarray(e["v"][0]) / np.asarray(e["n"][0]))
        np.testing.assert_array_equal(out.table[0], np.asarray(e["tn"], np.float32))
        np.testing.assert_array_equal(out.table[1], np.asarray(e["ts"], np.float32))
        # Depth-1 particles (docs/models.md#belief-update-and-local-moves): each
        # simulation that reached a depth-1 node records its root action and the state on
        # arrival (t = 1).
        for i, a in enumerate(e["d1"]):
            assert bool(out.d1_valid[i]) == (a is not None), (i, out.d1_valid)
            if a is not None:
                assert int(out.d1_action[i]) == a and out.d1_state[i].tolist() == [1]
                assert int(out.d1_obs[i]) == 0


# ---- (d) the IRE revision after a real step (docs/models.md#ire) on given inputs ------
# Assembly's table, entries in table order with their features:
#   e0 a9 f0 | e1 a10 f1 | e2 a2, e3 a11: f2 | e4 a3, e5 a12: f3 | e6 a4, e7 a13: f4 |
#   e8 a5, e9 a14: f5 | e10 a6, e11 a15: f6 | e12 a7, e13 a16: f7 | e14 a8, e15 a17: f8.
# v = S/n if n > 0, squared if positive; -8 if n = 0; feature value = mean over its entries;
# on iff >= tau = -6.
TABLE_N = [4, 2, 0, 5, 0, 0, 1, 2, 2, 1, 1, 0, 1, 1, 0, 0]
TABLE_S = [2, -14, 0, -20, 0, 0, 3, -30, -13, -6, 1, 0, 3, -21, 0, 0]
# means:    0.5, -7, -, -4, -, -, 3, -15, -6.5, -6, 1, -, 3, -21, -, -
# v:        0.25, -7, -8, -4, -8, -8, 9, -15, -6.5, -6, 1, -8, 9, -21, -8, -8
# features: f0 0.25 on; f1 -7 off; f2 (-8 - 4)/2 = -6 on (the boundary is on);
#           f3 -8 off; f4 (9 - 15)/2 = -3 on; f5 (-6.5 - 6)/2 = -6.25 off;
#           f6 (1 - 8)/2 = -3.5 on; f7 (9 - 21)/2 = -6 on (unsquared: (3 - 21)/2 = -9, off);
#           f8 -8 off.
FEATURE_ON = [1, 0, 1, 0, 1, 0, 1, 1, 0]
# Reset: n -> 1 where n > 0, S -> raw mean * transition_rate (never the squared value).
RAW_MEAN = [0.5, -7, 0, -4, 0, 0, 3, -15, -6.5, -6, 1, 0, 3, -21, 0, 0]


@pytest.mark.parametrize("rate", [1.0, 0.5])
def test_ire_revision_by_hand(rate):
    knobs = make_knobs(ASM, transition_rate=rate)
    table = (jnp.asarray(TABLE_N, jnp.float32), jnp.asarray(TABLE_S, jnp.float32))
    on, (n2, s2) = jax.jit(lambda t, k: relevance.revise_features(
        ASM, k, jax.random.PRNGKey(0), t))(table, knobs)
    assert np.asarray(on).astype(int).tolist() == FEATURE_ON
    np.testing.assert_array_equal(np.asarray(n2), (np.asarray(TABLE_N) > 0).astype(np.float32))
    np.testing.assert_array_equal(np.asarray(s2), np.asarray(RAW_MEAN, np.float32) * rate)
    # Final root choice (docs/models.md#assembly-ire): the inactive entries in table order
    # are a10, a3, a12, a5, a14, a8, a17; the merge walk removes an action only if it
    # exceeds every inactive action listed before it: 10, 12, 14, 17 go, 3, 5, 8 stay.
    mask = np.asarray(relevance.final_action_mask(ASM, on))
    assert np.flatnonzero(~mask).tolist() == [10, 12, 14, 17]
