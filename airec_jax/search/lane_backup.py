"""The lane engine's backups: what the lanes whose simulation ended add to their trees
(:class:`airec_jax.search.lane_state.Pending`), and writing it in with masked scatters, in place.

A scatter costs per update, dropped or not, and tree paths are short, so the inner loop
of :meth:`airec_jax.search.lane_search.Engine.run` backs up only the first ``HEAD`` path entries
and leaves the loop when a path is longer; the full [lanes, D] backup happens outside it.
The rules themselves (returns, IRE targets, the scatter-add) are the reference search's,
from :mod:`airec_jax.search.search_core`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from airec_jax.search import phases
from airec_jax.search.lane_state import Pending
from airec_jax.search.search_core import add_backup, backup_of

HEAD = 16   # path entries always backed up (see apply)


def pending(eng, lanes, ends, slot, key, node) -> Pending:
    """What the lanes that just ended must back up (nothing for the others), and the
    nodes the lanes insert (slot, key, node: int32[lanes])."""
    # ret only accumulates rollout steps, so it is the tail whenever the lane left the
    # tree (0 if it left on a terminal tree step); a lane still in the tree ended on a
    # terminal step or at the depth cap, with tail 0.
    tail = jnp.where(lanes.in_tree, 0.0, lanes.ret)
    tree_term = lanes.term & (lanes.tree_len == lanes.depth)   # the last step was a tree step
    b = jax.vmap(lambda l, tl, tt, e: backup_of(eng, l, l.tree_len, tl, tt, e))(
        lanes, tail, tree_term, ends)
    return Pending(backup=b, slot=slot, key=key, node=node)


def no_pending(eng, lanes) -> Pending:
    none = jnp.full((eng.LW,), eng.H, jnp.int32)
    return pending(eng, lanes, jnp.zeros((eng.LW,), bool), none, none, none)


def long_pending(eng, pend: Pending):
    """Some pending path is longer than the inner loop backs up."""
    if eng.D <= HEAD:
        return jnp.bool_(False)
    return jnp.any(pend.backup.rows[:, HEAD:] < eng.capacity)


def apply(eng, ts, table, pend: Pending, head_only=False):
    """Apply the pending node insertions and backups (the first HEAD path entries if
    ``head_only``), and remove the backed-up lanes' virtual visits. Returns (ts, table)."""
    hi = min(eng.D, HEAD) if head_only else eng.D
    b = jax.tree.map(lambda x: x[:, :hi], pend.backup)
    bidx = jnp.broadcast_to(eng.tree_of[:, None], b.rows.shape)
    t = ts.trees
    # Node insertions of the previous step: written here, at the start of the next step,
    # because a scatter into the hash table in the step that also probes it makes XLA
    # copy the table (O(N)) every iteration.
    none = jnp.full_like(pend.slot, eng.H)
    t = phases.scatter("node_insert", lambda t, slot: t.replace(
        hash_keys=t.hash_keys.at[eng.tree_of, slot].set(pend.key, mode="drop"),
        hash_vals=t.hash_vals.at[eng.tree_of, slot].set(pend.node, mode="drop")),
        t, pend.slot, none)
    # Doubled (cost model): the same scatters again with every row and entry dropped.
    drop = (jnp.full_like(b.rows, eng.capacity),
            None if b.entries is None else jnp.full_like(b.entries, eng.n_entries))
    t, table = phases.scatter(
        "backup", lambda tt, ix: add_backup(*tt, b.replace(rows=ix[0], entries=ix[1]),
                                            at=(bidx,)),
        (t, table), (b.rows, b.entries), drop)
    ts = ts.replace(trees=t)
    if eng.W > 1:
        ts = ts.replace(vl_node=ts.vl_node.at[bidx, b.rows].add(-1, mode="drop"),
                        vl_child=ts.vl_child.at[bidx, b.rows, b.actions].add(-1, mode="drop"))
    return ts, table
