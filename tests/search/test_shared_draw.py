"""The POMCP lane step draws UCB's tie-break and the uniform rollout action from one set of
uniforms (airec_jax/search/lane_step.py): one ``random_choice`` over the lane's candidates
must give, bit for bit, what the two separate choices give, in the tree and out of it."""
import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.search import tree as tree_lib
from airec_jax.search.relevance import uniform_rollout_action


class _Legal:
    num_actions = 7

    def __init__(self, legal):
        self.legal = legal

    def legal_actions(self, state, params):
        return self.legal


def test_one_draw_equals_ucb_and_uniform_rollout_separately():
    rng = np.random.default_rng(0)
    A, trials = 7, 2000
    keys = jax.random.split(jax.random.key(0), trials)
    # Rows with many exact ties: unvisited actions (UCB 1e10) and repeated values.
    n = jnp.asarray(rng.integers(0, 3, (trials, A)), jnp.int32)
    value = jnp.asarray(rng.integers(-2, 3, (trials, A)), jnp.float32) * n
    nv = n.sum(1) + jnp.asarray(rng.integers(0, 2, trials), jnp.int32)
    legal = jnp.asarray(rng.random((trials, A)) < 0.8)
    legal = legal.at[jnp.arange(trials), rng.integers(0, A, trials)].set(True)
    c = jnp.asarray(1.0 + rng.integers(0, 3, trials), jnp.float32)
    in_tree = jnp.asarray(rng.random(trials) < 0.5)

    def separate(k, n, v, nv, lg, c, t):
        return jnp.where(t, tree_lib.ucb_rows(k, n, v, nv, lg, c),
                         uniform_rollout_action(_Legal(lg), k, None, None))

    def one(k, n, v, nv, lg, c, t):
        return tree_lib.random_choice(k, jnp.where(t, tree_lib.ucb_ties(n, v, nv, lg, c), lg))

    args = (keys, n, value, nv, legal, c, in_tree)
    a = np.asarray(jax.jit(jax.vmap(separate))(*args))
    b = np.asarray(jax.jit(jax.vmap(one))(*args))
    np.testing.assert_array_equal(a, b)
    assert np.asarray(legal)[np.arange(trials), b].all()
    assert len(set(a.tolist())) == A            # every action is drawn somewhere


def test_ties_are_the_maximal_legal_scores():
    n = jnp.asarray([0, 2, 2, 0, 1, 0, 2], jnp.int32)
    value = jnp.asarray([0.0, 4.0, 4.0, 0.0, 1.0, 0.0, -2.0], jnp.float32)
    legal = jnp.asarray([False, True, True, True, True, True, True])
    # Unvisited legal actions 3 and 5 score 1e10: they are the ties; 0 is illegal.
    assert tree_lib.ucb_ties(n, value, jnp.int32(5), legal, 1.0).tolist() == \
        [False, False, False, True, False, True, False]
    visited = jnp.asarray([1, 2, 2, 1, 1, 1, 2], jnp.int32)
    ties = tree_lib.ucb_ties(visited, value, jnp.int32(10), legal, 0.0)
    assert ties.tolist() == [False, True, True, False, False, False, False]   # Q = 2 twice
    picks = {int(tree_lib.random_choice(jax.random.key(i), ties)) for i in range(64)}
    assert picks == {1, 2}                                    # both ties, uniformly drawn


def test_first_max_is_argmax_bit_for_bit():
    """tree.first_max replaces jnp.argmax in the lane loop (random_choice, the W > 1
    insertion winner): the same index on NaN-free input, ties to the first, bool rows
    with no True at index 0, along any axis, float and bool alike."""
    rng = np.random.default_rng(0)
    floats = rng.integers(0, 4, (64, 9)).astype(np.float32)      # many exact ties
    floats[3] = -1.0                                              # a row of one value
    bools = rng.random((64, 16)) < 0.2
    bools[5] = False                                              # no candidate at all
    for v in (floats, bools, floats.T, bools.T):
        for axis in (0, 1, -1):
            got = np.asarray(jax.jit(lambda x: tree_lib.first_max(x, axis=axis))(v))
            np.testing.assert_array_equal(got, np.argmax(v, axis=axis))
            assert got.dtype == np.int32
    u = jax.random.uniform(jax.random.key(1), (256, 16))
    cand = jax.random.bernoulli(jax.random.key(2), 0.5, (256, 16))
    old = jax.vmap(lambda r, c: jnp.argmax(jnp.where(c, r, -1.0)))(u, cand)
    new = jax.vmap(lambda r, c: tree_lib.first_max(jnp.where(c, r, -1.0)))(u, cand)
    np.testing.assert_array_equal(np.asarray(new), np.asarray(old))
