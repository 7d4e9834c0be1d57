"""Static-capacity search tree (struct of arrays, one tree per episode).

One search adds at most one belief node per simulation, so ``num_simulations + 1`` nodes
always suffice: the tree never overflows at any budget. Belief-node children are keyed by
(node, action, observation) in an open-addressing hash table with at least 2x as many
slots as nodes (load <= 0.5), so memory is O(N * A), never O(N * A * O).
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

EMPTY = -1          # empty hash slot / no child
ROOT = 0
UNVISITED_BONUS = 1e10   # UCB value of an action with n_a = 0
                         # (docs/models.md#search-and-statistics)


@chex.dataclass(frozen=True)
class Tree:
    """Search tree for one episode. M = capacity (N + 1), A = actions, H = hash slots.

    node_visits: int32[M]       visits of each belief node
    child_visits: int32[M, A]   n(node, a)
    child_value: float32[M, A]  sum of returns backed up through (node, a)
    hash_keys: int32[H]         (node * A + a) * O + z, or EMPTY
    hash_vals: int32[H]         the child node of that key
    num_nodes: int32[]          nodes in use (the root is node 0)
    """
    node_visits: chex.Array
    child_visits: chex.Array
    child_value: chex.Array
    hash_keys: chex.Array
    hash_vals: chex.Array
    num_nodes: chex.Array


def hash_slots(capacity: int) -> int:
    """Smallest power of two >= 2 * capacity."""
    return 1 << max(1, (2 * capacity - 1).bit_length())


def check_key_space(capacity: int, num_actions: int, num_obs: int) -> None:
    if capacity * num_actions * num_obs >= 2 ** 31:
        raise ValueError(
            f"num_simulations too large for this domain: (N+1)*A*O = "
            f"{capacity * num_actions * num_obs} must stay below 2^31")


def empty_tree(capacity: int, num_actions: int) -> Tree:
    h = hash_slots(capacity)
    return Tree(
        node_visits=jnp.zeros((capacity,), jnp.int32),
        child_visits=jnp.zeros((capacity, num_actions), jnp.int32),
        child_value=jnp.zeros((capacity, num_actions), jnp.float32),
        hash_keys=jnp.full((h,), EMPTY, jnp.int32),
        hash_vals=jnp.full((h,), EMPTY, jnp.int32),
        num_nodes=jnp.int32(1),
    )


def edge_key(node, action, obs, num_actions: int, num_obs: int):
    return (node * num_actions + action) * num_obs + obs


def _hash(key, num_slots: int):
    bits = num_slots.bit_length() - 1
    h = key.astype(jnp.uint32) * jnp.uint32(0x9E3779B1)
    return (h >> jnp.uint32(32 - bits)).astype(jnp.int32)


def _probe(read_key, read_val, key, num_slots: int):
    """Linear probing from the key's hash until the key or an empty slot."""
    def cond(slot):
        k = read_key(slot)
        return (k != EMPTY) & (k != key)

    slot = jax.lax.while_loop(cond, lambda s: (s + 1) & (num_slots - 1), _hash(key, num_slots))
    return jnp.where(read_key(slot) == key, read_val(slot), EMPTY), slot


def lookup_at(hash_keys, hash_vals, row, key):
    """:func:`lookup` in tree ``row`` of batched hash arrays [B, H] (no gather of the
    tree: the probe reads only the slots it visits)."""
    return _probe(lambda s: hash_keys[row, s], lambda s: hash_vals[row, s], key,
                  hash_keys.shape[-1])


def lookup(tree: Tree, key):
    """Find ``key``: returns (child node or EMPTY, slot). On a miss ``slot`` is the empty
    slot where the key would be inserted (linear probing; the table is never full)."""
    return _probe(lambda s: tree.hash_keys[s], lambda s: tree.hash_vals[s], key,
                  tree.hash_keys.shape[0])


def insert(tree: Tree, do_insert, slot, key) -> Tree:
    """Add a node as the child stored at ``slot`` (from a missed lookup) if do_insert."""
    node = tree.num_nodes
    return tree.replace(
        hash_keys=tree.hash_keys.at[slot].set(jnp.where(do_insert, key, tree.hash_keys[slot])),
        hash_vals=tree.hash_vals.at[slot].set(jnp.where(do_insert, node, tree.hash_vals[slot])),
        num_nodes=node + do_insert.astype(jnp.int32),
    )


def q_values(tree: Tree, node):
    """Mean value of each action at ``node`` (0 for unvisited actions). float32[A]."""
    n = tree.child_visits[node]
    return jnp.where(n > 0, tree.child_value[node] / jnp.maximum(n, 1), 0.0)


def argmax_random_ties(key, scores, mask):
    """Index of a maximal masked score, exact ties broken uniformly at random."""
    return random_choice(key, maximal(scores, mask))


def maximal(scores, mask):
    """bool: the masked entries with the maximal masked score."""
    scores = jnp.where(mask, scores, -jnp.inf)
    return (scores == jnp.max(scores)) & mask


def random_choice(key, candidates):
    """A uniformly random index among ``candidates`` (bool[A], not all False), from
    the uniforms ``jax.random.uniform(key, (A,))`` (the same draws as the uniform
    rollout policy's, so one call can serve both)."""
    u = jax.random.uniform(key, candidates.shape)
    return first_max(jnp.where(candidates, u, -1.0))


def first_max(v, axis: int = -1):
    """``jnp.argmax(v, axis)`` (the first index of the maximum) for NaN-free ``v``, as
    two plain reductions: the maximum, then the smallest index that holds it. The same
    index bit for bit, and on a CPU 3-4x cheaper inside the lane loop than argmax's
    variadic (value, index) reduction (8 lanes, the uniform draw included: 152 -> 48 ns
    per lane at 7 actions, 321 -> 80 ns at 16; ``scripts/rng_microbench.py``,
    ``results/bench/rng_microbench_first_max.txt``). int32."""
    n = v.shape[axis]
    top = jnp.max(v, axis=axis, keepdims=True)
    shape = [1] * v.ndim
    shape[axis] = n
    index = jnp.arange(n, dtype=jnp.int32).reshape(shape)
    return jnp.min(jnp.where(v == top, index, n), axis=axis)


def ucb_action(key, tree: Tree, node, legal, exploration):
    """UCB1: Q(a) + c sqrt(ln(N_v + 1) / n_a); n_a = 0 gives +1e10; random ties."""
    return ucb_rows(key, tree.child_visits[node], tree.child_value[node],
                    tree.node_visits[node], legal, exploration)


def ucb_rows(key, n, value, nv, legal, exploration, virtual=None, virtual_node=None):
    """UCB1 from a node's rows: n int32[A], value float32[A], nv int32[].

    ``virtual`` int32[A] / ``virtual_node`` int32[]: visits of simulations still in
    flight (wave-parallel search). They enter the exploration term only (WU-UCT): an
    action being explored looks explored, the mean Q stays that of finished visits."""
    return random_choice(key, ucb_ties(n, value, nv, legal, exploration, virtual, virtual_node))


def ucb_ties(n, value, nv, legal, exploration, virtual=None, virtual_node=None):
    """bool[A]: the legal actions of maximal UCB1 score (:func:`ucb_rows` before its
    random tie-break)."""
    ne = n if virtual is None else n + virtual
    nve = nv if virtual_node is None else nv + virtual_node
    q = jnp.where(n > 0, value / jnp.maximum(n, 1), 0.0)
    bonus = exploration * jnp.sqrt(jnp.log(nve.astype(jnp.float32) + 1.0)
                                   / jnp.maximum(ne, 1).astype(jnp.float32))
    scores = jnp.where(ne > 0, q + bonus, UNVISITED_BONUS)
    return maximal(scores, legal)
