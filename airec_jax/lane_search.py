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


HEAD = 16   # path entries always backed up (see Engine.backup)
PATH_FIELDS = ("path_node", "path_action", "path_prefix", "path_reward")


def _start(domain, key, belief, count, sim, paths):
    """The lane state at the start of simulation ``sim`` (as search.search draws it).

    ``paths`` (the four [D] path arrays) are carried over, not cleared: only the first
    ``tree_len`` entries are ever read, and clearing them would cost O(D) per step."""
    S = domain.state_size
    k_part, k_sim = jax.random.split(jax.random.fold_in(key, sim))
    idx = jax.random.randint(k_part, (), 0, count)
    return Lane(
        sim=sim, k_sim=k_sim, in_tree=jnp.bool_(True), node=jnp.int32(ROOT),
        state=belief[idx], depth=jnp.int32(0), tree_len=jnp.int32(0),
        acc=jnp.float32(0.0), term=jnp.bool_(False),
        ret=jnp.float32(0.0), disc=jnp.float32(1.0), create=jnp.bool_(False),
        slot=jnp.int32(0), key=jnp.int32(0), d1_state=jnp.zeros((S,), jnp.int32),
        d1_action=jnp.int32(0), d1_obs=jnp.int32(0), d1_valid=jnp.bool_(False),
        **dict(zip(PATH_FIELDS, paths)))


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
        acc=jnp.where(t, lane.acc + g[depth] * r, lane.acc),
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
    # The path entry of a tree step, written by the caller with one scatter per array.
    return lane2, ends, (node, a, lane.acc, r)


class Engine:
    """The pieces of the lane-parallel search, shared by :func:`search_lanes` (one search
    per lane) and the streaming episode runner (:mod:`airec_jax.stream`), whose lanes
    also play their real steps and draw new episodes inside the same loop.

    All arrays carry a leading [B] lane axis; knobs are shared by the lanes."""

    def __init__(self, domain, cfg, knobs, B):
        self.domain, self.cfg, self.knobs, self.B = domain, cfg, knobs, B
        self.N = cfg.num_simulations
        self.D = cfg.depth(domain.discount)
        self.capacity = self.N + 1
        tree_lib.check_key_space(self.capacity, domain.num_actions, domain.num_obs)
        self.H = tree_lib.hash_slots(self.capacity)
        self.g = power_table(domain.discount, self.D)
        self.gf = power_table(knobs["gamma_f"], self.D)
        self.entry_of = jnp.asarray(relevance.entry_of_action(domain)) if cfg.use_ire else None
        self.lane_ids = jnp.arange(B)

    def empty_trees(self, n=None):
        A = self.domain.num_actions
        return jax.vmap(lambda _: tree_lib.empty_tree(self.capacity, A))(
            jnp.arange(self.B if n is None else n))

    def empty_outs(self):
        B, N, S = self.B, self.N, self.domain.state_size
        return (jnp.zeros((B, N), jnp.int32), jnp.zeros((B, N), jnp.int32),
                jnp.zeros((B, N, S), jnp.int32), jnp.zeros((B, N), bool))

    def start(self, keys, belief, count, sim, paths=None):
        """Lane states at the start of simulation ``sim`` [B] (N = parked); ``paths``
        (four [B, D] arrays) are kept, zeros if None."""
        if paths is None:
            D, n = self.D, keys.shape[0]
            paths = (jnp.zeros((n, D), jnp.int32), jnp.zeros((n, D), jnp.int32),
                     jnp.zeros((n, D), jnp.float32), jnp.zeros((n, D), jnp.float32))
        return jax.vmap(lambda k, b, c, s, p: _start(self.domain, k, b, c, s, p))(
            keys, belief, count, sim, paths)

    def backup(self, tree, table, pend, head_only=False):
        """Apply the finished simulations' backups (masked scatters, in place).

        A scatter costs per update, dropped or not, and tree paths are short, so the
        inner loop (:meth:`run`) backs up only the first ``HEAD`` path entries and leaves
        the loop when a path is longer; the full [B, D] backup happens outside it."""
        rows, acts, G, ins, slot, key, ent, F = pend
        lane_ids = self.lane_ids
        hi = min(self.D, HEAD) if head_only else self.D
        r, a = rows[:, :hi], acts[:, :hi]
        bidx = jnp.broadcast_to(lane_ids[:, None], r.shape)
        tree = tree.replace(
            node_visits=tree.node_visits.at[bidx, r].add(1, mode="drop"),
            child_visits=tree.child_visits.at[bidx, r, a].add(1, mode="drop"),
            child_value=tree.child_value.at[bidx, r, a].add(G[:, :hi], mode="drop"),
            hash_keys=tree.hash_keys.at[lane_ids, slot].set(key, mode="drop"),
            hash_vals=tree.hash_vals.at[lane_ids, slot].set(tree.num_nodes, mode="drop"),
            num_nodes=tree.num_nodes + ins.astype(jnp.int32))
        if self.cfg.use_ire:
            e = ent[:, :hi]
            table = (table[0].at[bidx, e].add(1.0, mode="drop"),
                     table[1].at[bidx, e].add(F[:, :hi], mode="drop"))
        return tree, table

    def long_pending(self, pend):
        """Some pending path is longer than the inner loop backs up."""
        if self.D <= HEAD:
            return jnp.bool_(False)
        return jnp.any(pend[0][:, HEAD:] < self.capacity)

    def run(self, tree, lanes, outs, table, params, keys, belief, count, stop):
        """Step the lanes until ``stop(lanes)``; every backup applied on return.

        Two nested loops and no ``cond``: a ``lax.cond`` that passes the tree through
        one branch makes XLA copy the whole tree every iteration. The inner loop applies
        head-only backups and exits early on a long path; the outer one applies it in
        full. belief, count, keys and params are loop-invariant here."""
        def inner(c):
            tree, lanes, outs, table, pend = c
            # The previous iteration's backups land first, so this iteration's reads see
            # them (the sequential order) and the scatters can update the tree in place.
            tree, table = self.backup(tree, table, pend, head_only=True)
            lanes, outs, pend = self.step(tree, lanes, outs, params, keys, belief, count)
            return tree, lanes, outs, table, pend

        def outer(c):
            c = jax.lax.while_loop(
                lambda c: ~stop(c[1]) & ~self.long_pending(c[4]), inner, c)
            tree, lanes, outs, table, pend = c
            tree, table = self.backup(tree, table, pend)
            return tree, lanes, outs, table, self.no_pending(lanes)

        c = jax.lax.while_loop(lambda c: ~stop(c[1]), outer,
                               (tree, lanes, outs, table, self.no_pending(lanes)))
        return c[:4]

    def pending(self, lanes, ends):
        """What the lanes that just ended must back up (nothing for the others)."""
        D, g, capacity = self.D, self.g, self.capacity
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
        slot = jnp.where(ins, lanes.slot, self.H)
        if self.cfg.use_ire:
            # F_t = r_t + gamma_f F_{t+1} over tree steps; rollouts contribute nothing; a
            # terminal tree step passes its reward up but updates no entry.
            F = jax.vmap(discounted_suffix, in_axes=(0, 0, None))(lanes.path_reward, L, self.gf)
            tree_term = lanes.term & (L == lanes.depth)      # the last step was a tree step
            last = jnp.arange(D)[None, :] == (L - 1)[:, None]
            upd = valid & ~(last & tree_term[:, None])
            ent = jnp.where(upd, self.entry_of[lanes.path_action], -1)
            ent = jnp.where(ent >= 0, ent, len(self.domain.entry_action))
        else:
            F, ent = G, rows
        return rows, lanes.path_action, G, ins, slot, lanes.key, ent, F

    def no_pending(self, lanes):
        return self.pending(lanes, jnp.zeros((self.B,), bool))

    def step(self, tree, lanes, outs, params, keys, belief, count):
        """Advance every running lane by one robot step; lanes whose simulation ended
        record their depth-1 outputs and start the next one (or park at N).
        Returns (lanes, outs, pend): pend must be backed up before the tree is read."""
        B, N = self.B, self.N
        lane_ids = self.lane_ids
        running = lanes.sim < N
        lanes2, ends, (node, a, acc, r) = jax.vmap(
            lambda p, t, l: _advance(self.domain, self.cfg, self.knobs, self.D, self.g,
                                     self.gf, p, t, l))(params, tree, lanes)
        ends = running & ends
        lanes2 = _where_lanes(running, lanes2, lanes, skip=PATH_FIELDS)
        # Tree steps append to the path: one B-element scatter per array, not a [B, D]
        # select (which cost O(D) per robot step).
        d = jnp.where(running & lanes.in_tree, lanes.depth, self.D)
        put = lambda arr, v: arr.at[lane_ids, d].set(v, mode="drop")
        lanes2 = lanes2.replace(
            path_node=put(lanes.path_node, node), path_action=put(lanes.path_action, a),
            path_prefix=put(lanes.path_prefix, acc),
            path_reward=put(lanes.path_reward, r) if self.cfg.use_ire else lanes.path_reward)
        pend = self.pending(lanes2, ends)
        i = jnp.where(ends, lanes2.sim, N)
        d1a, d1o, d1s, d1v = outs
        outs = (d1a.at[lane_ids, i].set(lanes2.d1_action, mode="drop"),
                d1o.at[lane_ids, i].set(lanes2.d1_obs, mode="drop"),
                d1s.at[lane_ids, i].set(lanes2.d1_state, mode="drop"),
                d1v.at[lane_ids, i].set(lanes2.d1_valid, mode="drop"))
        nxt = self.start(keys, belief, count, jnp.where(ends, lanes2.sim + 1, lanes2.sim),
                         tuple(getattr(lanes2, f) for f in PATH_FIELDS))
        return _where_lanes(ends, nxt, lanes2, skip=PATH_FIELDS), outs, pend


def _where_lanes(mask, new, old, skip=()):
    """Per-lane select of two pytrees with a leading [B] axis (Lane fields named in
    ``skip`` are taken from ``new`` unselected)."""
    sel = lambda n, o: jnp.where(mask.reshape((-1,) + (1,) * (n.ndim - 1)), n, o)
    if skip:
        return new.replace(**{f: sel(getattr(new, f), getattr(old, f))
                              for f in new.keys() if f not in skip})
    return jax.tree.map(sel, new, old)


def search_lanes(domain, cfg, knobs, params, keys, belief, count, table, active):
    """B searches at once. All inputs carry a leading [B] axis (knobs are shared).

    belief: int32[B, C, S]; count: int32[B] (>= 1); table: (float32[B, E], float32[B, E]);
    active: bool[B] lanes to search (inactive lanes return an untouched empty tree).
    Returns a SearchOutput with a leading [B] axis.
    """
    eng = Engine(domain, cfg, knobs, keys.shape[0])
    N = eng.N
    lanes0 = eng.start(keys, belief, count, jnp.where(active, 0, N).astype(jnp.int32))
    tree, _, outs, table = eng.run(eng.empty_trees(), lanes0, eng.empty_outs(), table, params,
                                   keys, belief, count, lambda l: jnp.all(l.sim >= N))
    return SearchOutput(tree=tree, d1_action=outs[0], d1_obs=outs[1], d1_state=outs[2],
                        d1_valid=outs[3], table=table)
