"""Lane-parallel search: B independent trees advanced one robot step per iteration.

The same algorithm as :mod:`airec_jax.search` (and bit-identical to it: same keys, same
arithmetic), restructured for throughput. Under ``vmap`` the reference runs each
simulation's descent and rollout as ``while_loop``s that last as long as the *longest*
lane, so short rollouts wait for long ones. Here every lane is a small state machine
(tree step, rollout step, or backup-and-start-next-simulation) and one explicitly
batched ``while_loop`` advances all lanes by one step per iteration until every lane has
run its N simulations. The loop predicate is a batch-level ``any``, so the big tree
arrays are never ``select``-ed; they change only through masked scatters. Idle lanes
(finished episodes, the fallback phase) start with their budget spent and cost nothing.
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from airec_jax import relevance, tree as tree_lib
from airec_jax.search import (SearchOutput, discounted_suffix, path_returns, power_table,
                               simulate_step)
from airec_jax.tree import EMPTY, ROOT


@chex.dataclass(frozen=True)
class Lane:
    """Per-lane simulation state (one lane = one tree = one episode). D = depth cap."""
    sim: chex.Array          # int32  index of the running simulation (N = finished)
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
    create: chex.Array       # bool   this simulation creates a node
    slot: chex.Array         # int32
    key: chex.Array          # int32
    d1_state: chex.Array     # int32[S]
    d1_action: chex.Array
    d1_obs: chex.Array
    d1_valid: chex.Array


def _start(domain, D, key, belief, count, sim):
    """The lane state at the start of simulation ``sim`` (as search.search draws it)."""
    S = domain.state_size
    k_part, k_sim = jax.random.split(jax.random.fold_in(key, sim))
    idx = jax.random.randint(k_part, (), 0, count)
    return Lane(
        sim=sim, k_sim=k_sim, in_tree=jnp.bool_(True), node=jnp.int32(ROOT),
        state=belief[idx], depth=jnp.int32(0), tree_len=jnp.int32(0),
        path_node=jnp.zeros((D,), jnp.int32), path_action=jnp.zeros((D,), jnp.int32),
        path_prefix=jnp.zeros((D,), jnp.float32), acc=jnp.float32(0.0),
        path_reward=jnp.zeros((D,), jnp.float32),
        term=jnp.bool_(False),
        ret=jnp.float32(0.0), disc=jnp.float32(1.0), create=jnp.bool_(False),
        slot=jnp.int32(0), key=jnp.int32(0), d1_state=jnp.zeros((S,), jnp.int32),
        d1_action=jnp.int32(0), d1_obs=jnp.int32(0), d1_valid=jnp.bool_(False))


def _advance(domain, cfg, knobs, D, g, gf, params, tree, lane: Lane):
    """One robot step of one lane: a tree step or a rollout step. Returns (lane, ends)."""
    A, O = domain.num_actions, domain.num_obs
    s, depth, node = lane.state, lane.depth, lane.node
    k_a, k_env = jax.random.split(jax.random.fold_in(lane.k_sim, depth))
    legal = domain.legal_actions(s, params)
    a_tree = tree_lib.ucb_action(k_a, tree, node, legal, knobs["exploration"])
    a_roll = relevance.rollout_action(domain, cfg, k_a, s, params)
    a = jnp.where(lane.in_tree, a_tree, a_roll)
    s2, z, r, term = simulate_step(domain, cfg, knobs, params, k_env, s, a)

    # Tree bookkeeping (used only when in_tree).
    ekey = tree_lib.edge_key(node, a, z, A, O)
    child, slot = tree_lib.lookup(tree, ekey)
    create = (lane.in_tree & (child == EMPTY) & (tree.child_visits[node, a] >= cfg.expand_after)
              & ~term & ~lane.create)
    nxt = jnp.where(child != EMPTY, child, jnp.where(create, tree.num_nodes, EMPTY))
    at_root = lane.in_tree & (depth == 0)
    d1 = at_root & (nxt != EMPTY) & ~term
    t = lane.in_tree
    new_depth = depth + 1
    lane2 = lane.replace(
        state=s2, depth=new_depth, term=term,
        node=jnp.where(t, nxt, node),
        in_tree=t & (nxt != EMPTY),
        tree_len=lane.tree_len + t.astype(jnp.int32),
        path_node=jnp.where(t, lane.path_node.at[depth].set(node), lane.path_node),
        path_action=jnp.where(t, lane.path_action.at[depth].set(a), lane.path_action),
        path_prefix=jnp.where(t, lane.path_prefix.at[depth].set(lane.acc), lane.path_prefix),
        acc=jnp.where(t, lane.acc + g[depth] * r, lane.acc),
        path_reward=(jnp.where(t, lane.path_reward.at[depth].set(r), lane.path_reward)
                     if cfg.use_ire else lane.path_reward),
        ret=jnp.where(t, lane.ret, lane.ret + lane.disc * r),
        disc=jnp.where(t, lane.disc, lane.disc * domain.discount),
        create=lane.create | create,
        slot=jnp.where(create, slot, lane.slot), key=jnp.where(create, ekey, lane.key),
        d1_state=jnp.where(d1, s2, lane.d1_state),
        d1_action=jnp.where(at_root, a, lane.d1_action),
        d1_obs=jnp.where(at_root, z, lane.d1_obs),
        d1_valid=lane.d1_valid | d1,
    )
    ends = term | (new_depth >= D)
    return lane2, ends


def search_lanes(domain, cfg, knobs, params, keys, belief, count, table, active):
    """B searches at once. All inputs carry a leading [B] axis (knobs are shared).

    belief: int32[B, C, S]; count: int32[B] (>= 1); table: (float32[B, E], float32[B, E]);
    active: bool[B] lanes to search (inactive lanes return an untouched empty tree).
    Returns a SearchOutput with a leading [B] axis.
    """
    N = cfg.num_simulations
    A, S = domain.num_actions, domain.state_size
    D = cfg.depth(domain.discount)
    capacity = N + 1
    tree_lib.check_key_space(capacity, A, domain.num_obs)
    B = keys.shape[0]
    entry_of = jnp.asarray(relevance.entry_of_action(domain)) if cfg.use_ire else None
    lane_ids = jnp.arange(B)

    g = power_table(domain.discount, D)
    gf = power_table(knobs["gamma_f"], D)
    E = table[0].shape[1]
    H = tree_lib.hash_slots(capacity)

    def backup(tree, table, pend):
        """Apply the finished simulations' backups (masked scatters, in place)."""
        rows, acts, G, ins, slot, key, ent, F = pend
        bidx = jnp.broadcast_to(lane_ids[:, None], rows.shape)
        tree = tree.replace(
            node_visits=tree.node_visits.at[bidx, rows].add(1, mode="drop"),
            child_visits=tree.child_visits.at[bidx, rows, acts].add(1, mode="drop"),
            child_value=tree.child_value.at[bidx, rows, acts].add(G, mode="drop"),
            hash_keys=tree.hash_keys.at[lane_ids, slot].set(key, mode="drop"),
            hash_vals=tree.hash_vals.at[lane_ids, slot].set(tree.num_nodes, mode="drop"),
            num_nodes=tree.num_nodes + ins.astype(jnp.int32),
        )
        if cfg.use_ire:
            table = (table[0].at[bidx, ent].add(1.0, mode="drop"),
                     table[1].at[bidx, ent].add(F, mode="drop"))
        return tree, table

    def pending(lanes, ends):
        """What the lanes that just ended must back up (nothing for the others)."""
        L = lanes.tree_len
        # ret only accumulates rollout steps, so it is the tail whenever the lane left the
        # tree (0 if it left on a terminal tree step); a lane still in the tree ended on a
        # terminal step or at the depth cap, with tail 0.
        tail = jnp.where(lanes.in_tree, 0.0, lanes.ret)
        G = jax.vmap(path_returns, in_axes=(0, 0, 0, 0, None))(
            lanes.path_prefix, lanes.acc, L, tail, g)
        valid = (jnp.arange(D)[None, :] < L[:, None]) & ends[:, None]
        rows = jnp.where(valid, lanes.path_node, capacity)     # out of range -> dropped
        ins = ends & lanes.create
        slot = jnp.where(ins, lanes.slot, H)
        if cfg.use_ire:
            # F_t = r_t + gamma_f F_{t+1} over tree steps; rollouts contribute nothing; a
            # terminal tree step passes its reward up but updates no entry.
            F = jax.vmap(discounted_suffix, in_axes=(0, 0, None))(lanes.path_reward, L, gf)
            tree_term = lanes.term & (L == lanes.depth)      # the last step was a tree step
            last = jnp.arange(D)[None, :] == (L - 1)[:, None]
            upd = valid & ~(last & tree_term[:, None])
            ent = jnp.where(upd, entry_of[lanes.path_action], -1)
            ent = jnp.where(ent >= 0, ent, E)
        else:
            F, ent = G, rows
        return rows, lanes.path_action, G, ins, slot, lanes.key, ent, F

    tree0 = jax.vmap(lambda _: tree_lib.empty_tree(capacity, A))(lane_ids)
    start = jax.vmap(lambda k, b, c, s: _start(domain, D, k, b, c, s))
    lanes0 = start(keys, belief, count, jnp.where(active, 0, N).astype(jnp.int32))
    outs0 = (jnp.zeros((B, N), jnp.int32), jnp.zeros((B, N), jnp.int32),
             jnp.zeros((B, N, S), jnp.int32), jnp.zeros((B, N), bool))
    pend0 = pending(lanes0, jnp.zeros((B,), bool))

    def cond(c):
        return jnp.any(c[1].sim < N)

    def body(c):
        tree, lanes, outs, table, pend = c
        # The previous iteration's backups land first, so this iteration's reads see
        # them (the sequential order) and the scatters can update the tree in place.
        tree, table = backup(tree, table, pend)
        running = lanes.sim < N
        lanes2, ends = jax.vmap(
            lambda p, t, l: _advance(domain, cfg, knobs, D, g, gf, p, t, l))(
                params, tree, lanes)
        ends = running & ends
        lanes2 = jax.tree.map(lambda new, old: jnp.where(
            running.reshape((B,) + (1,) * (new.ndim - 1)), new, old), lanes2, lanes)
        pend = pending(lanes2, ends)
        i = jnp.where(ends, lanes2.sim, N)
        d1a, d1o, d1s, d1v = outs
        outs = (d1a.at[lane_ids, i].set(lanes2.d1_action, mode="drop"),
                d1o.at[lane_ids, i].set(lanes2.d1_obs, mode="drop"),
                d1s.at[lane_ids, i].set(lanes2.d1_state, mode="drop"),
                d1v.at[lane_ids, i].set(lanes2.d1_valid, mode="drop"))
        # Lanes that ended start their next simulation (or park at N).
        nxt = start(keys, belief, count, jnp.where(ends, lanes2.sim + 1, lanes2.sim))
        lanes2 = jax.tree.map(lambda new, old: jnp.where(
            ends.reshape((B,) + (1,) * (new.ndim - 1)), new, old), nxt, lanes2)
        return tree, lanes2, outs, table, pend

    tree, _, outs, table, pend = jax.lax.while_loop(
        cond, body, (tree0, lanes0, outs0, table, pend0))
    tree, table = backup(tree, table, pend)
    return SearchOutput(tree=tree, d1_action=outs[0], d1_obs=outs[1], d1_state=outs[2],
                        d1_valid=outs[3], table=table)
