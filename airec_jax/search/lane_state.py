"""The state of the lane engine (:mod:`airec_jax.search.lane_search`): per-lane simulation
state, the batch of trees, what a lane step leaves to write into them, and the per-lane
select and start helpers. Data only; the step, backup and scheduling rules live in
:mod:`airec_jax.search.lane_step`, :mod:`airec_jax.search.lane_backup` and :mod:`airec_jax.search.lane_search`.
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from airec_jax.search import tree as tree_lib
from airec_jax.search.search_core import D1Record, sim_start
from airec_jax.search.tree import ROOT

PATH_FIELDS = ("path_node", "path_action", "path_prefix", "path_reward")


@chex.dataclass(frozen=True)
class Lane:
    """Per-lane simulation state. D = depth cap."""
    sim: chex.Array          # int32  index of the running simulation (>= N: parked)
    k_sim: chex.Array        # key    the running simulation's key
    in_tree: chex.Array      # bool   descending (True) or rolling out (False)
    node: chex.Array         # int32  current belief node while in_tree
    state: chex.Array        # int32[S]
    depth: chex.Array        # int32
    tree_len: chex.Array     # int32  tree steps taken so far
    path_node: chex.Array    # int32[D]
    path_action: chex.Array  # int32[D]
    path_prefix: chex.Array  # float32[D]  discounted prefix sums at each tree step
    acc: chex.Array          # float32     prefix after the last tree step
    path_reward: chex.Array  # float32[D]  shaped rewards of the tree steps (IRE only)
    term: chex.Array         # bool   the simulation hit a terminal step
    ret: chex.Array          # float32 discounted rollout return so far
    disc: chex.Array         # float32
    create: chex.Array       # bool   this simulation created its node
    d1_state: chex.Array     # int32[S]
    d1_action: chex.Array
    d1_obs: chex.Array
    d1_valid: chex.Array


@chex.dataclass(frozen=True)
class TreeSet:
    """The B trees of a search and their bookkeeping.

    trees: a Tree with a leading [B] axis.
    next_sim: int32[B]  the next simulation index a lane of the tree takes.
    vl_node, vl_child: int32[B, M], int32[B, M, A]  virtual visits (W > 1 only, else
      zero-size placeholders).
    """
    trees: tree_lib.Tree
    next_sim: chex.Array
    vl_node: chex.Array
    vl_child: chex.Array


@chex.dataclass(frozen=True)
class Pending:
    """What a lane step leaves to write into the trees before they are read again
    (:mod:`airec_jax.search.lane_backup`): the backups, added at the end of the same
    step, and the node insertions (slot, key, node), carried to the start of the next;
    the paths themselves stay in the lanes.

    length: int32[lanes]  tree steps of the simulation that ended (0: nothing to back up).
    returns: float32[lanes, D]  the returns G_t of its tree steps.
    last_ok: bool[lanes]  its last tree step updates its IRE entry (not terminal), or None.
    slot, key, node: int32[lanes]  the node each lane inserts (slot = hash slots: none).
    """
    length: chex.Array
    returns: chex.Array
    last_ok: chex.Array | None
    slot: chex.Array
    key: chex.Array
    node: chex.Array


@chex.dataclass(frozen=True)
class LoopState:
    """The carry of the lane search loop: trees, lanes, the depth-1 record [B, N], the
    IRE tables [B, E] and the last step's Pending, of which only the node insertions
    (slot, key, node) are still to be written (its backups landed in that step; XLA drops
    the carried fields no iteration reads)."""
    trees: TreeSet
    lanes: Lane
    d1: D1Record
    table: tuple
    pend: Pending


def start_lane(domain, key, count, sim, paths, row):
    """The lane state at the start of simulation ``sim`` (as search.search draws it);
    ``row(idx)`` returns belief particle ``idx`` of the lane's tree (a one-row gather:
    indexing the whole [C, S] belief per lane would cost O(N) per robot step).

    ``paths`` (the four [D] path arrays) are carried over, not cleared: only the first
    ``tree_len`` entries are ever read, and clearing them would cost O(D) per step."""
    S = domain.state_size
    idx, k_sim = sim_start(key, sim, count)
    return Lane(
        sim=sim, k_sim=k_sim, in_tree=jnp.bool_(True), node=jnp.int32(ROOT),
        state=row(idx), depth=jnp.int32(0), tree_len=jnp.int32(0),
        acc=jnp.float32(0.0), term=jnp.bool_(False),
        ret=jnp.float32(0.0), disc=jnp.float32(1.0), create=jnp.bool_(False),
        d1_state=jnp.zeros((S,), jnp.int32),
        d1_action=jnp.int32(0), d1_obs=jnp.int32(0), d1_valid=jnp.bool_(False),
        **dict(zip(PATH_FIELDS, paths)))


def paths_of(lanes):
    """The four path arrays of ``lanes``, in PATH_FIELDS order."""
    return tuple(getattr(lanes, f) for f in PATH_FIELDS)


def where_lanes(mask, new, old, skip=()):
    """Per-lane select of two pytrees with a leading axis (Lane fields named in ``skip``
    are taken from ``new`` unselected)."""
    sel = lambda n, o: jnp.where(mask.reshape((-1,) + (1,) * (n.ndim - 1)), n, o)
    if skip:
        return new.replace(**{f: sel(getattr(new, f), getattr(old, f))
                              for f in new.keys() if f not in skip})
    return jax.tree.map(sel, new, old)


def lane_params(params, W):
    """Per-tree params [B] -> per-lane params [B * W]."""
    return jax.tree.map(lambda x: jnp.repeat(x, W, axis=0), params)
