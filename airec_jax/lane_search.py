"""Lane-parallel search: B trees, W lanes per tree, advanced one robot step per iteration.

The same algorithm as :mod:`airec_jax.search` (and, with W = 1, bit-identical to it: same
keys, same arithmetic), restructured for throughput. Under ``vmap`` the reference runs
each simulation's descent and rollout as ``while_loop``s that last as long as the
*longest* lane, so short rollouts wait for long ones. Here every lane is a small state
machine (tree step, rollout step, or backup-and-start-next-simulation) and one explicitly
batched ``while_loop`` advances all lanes by one step per iteration. The big tree arrays
are never ``select``-ed; they change only through masked scatters.

Wave-parallel simulations (``cfg.parallel_sims = W > 1``): W lanes share each tree and
run W of its simulations at once (each lane takes the tree's next simulation index when
its own ends). A lane inside the tree adds a *virtual visit* to every (node, action) it
passes until its backup lands, and UCB counts those visits in its exploration term only
(WU-UCT, Liu et al. 2020), so concurrent lanes spread over the tree while the mean values
stay those of finished simulations. Node insertion happens at once and is deduplicated:
per tree and iteration one lane creates its child; lanes that reached the same
(node, action, observation) descend into that new node, the others roll out. With W = 1
there are no virtual visits and no contention, which is why W = 1 equals the sequential
search exactly.
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from airec_jax import relevance, tree as tree_lib
from airec_jax.search import (SearchOutput, discounted_suffix, path_returns, power_table,
                               simulate_step, step_keys)
from airec_jax.tree import EMPTY, ROOT

HEAD = 16   # path entries always backed up (see Engine.backup)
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


def _start(domain, key, count, sim, paths, row):
    """The lane state at the start of simulation ``sim`` (as search.search draws it);
    ``row(idx)`` returns belief particle ``idx`` of the lane's tree (a one-row gather:
    indexing the whole [C, S] belief per lane would cost O(N) per robot step).

    ``paths`` (the four [D] path arrays) are carried over, not cleared: only the first
    ``tree_len`` entries are ever read, and clearing them would cost O(D) per step."""
    S = domain.state_size
    k_part, k_sim = jax.random.split(jax.random.fold_in(key, sim))
    idx = jax.random.randint(k_part, (), 0, count)
    return Lane(
        sim=sim, k_sim=k_sim, in_tree=jnp.bool_(True), node=jnp.int32(ROOT),
        state=row(idx), depth=jnp.int32(0), tree_len=jnp.int32(0),
        acc=jnp.float32(0.0), term=jnp.bool_(False),
        ret=jnp.float32(0.0), disc=jnp.float32(1.0), create=jnp.bool_(False),
        d1_state=jnp.zeros((S,), jnp.int32),
        d1_action=jnp.int32(0), d1_obs=jnp.int32(0), d1_valid=jnp.bool_(False),
        **dict(zip(PATH_FIELDS, paths)))


def _act(domain, cfg, knobs, params, lane: Lane, n, value, nv, vn, vnv):
    """Choose the lane's action (UCB from its node's rows in the tree, or the rollout
    policy) and simulate it. Returns (action, next state, obs, reward, terminal)."""
    s, depth = lane.state, lane.depth
    k_a, k_env = step_keys(lane.k_sim, depth)
    legal = domain.legal_actions(s, params)
    a_tree = tree_lib.ucb_rows(k_a, n, value, nv, legal, knobs["exploration"], vn, vnv)
    a_roll = relevance.rollout_action(domain, cfg, k_a, s, params)
    a = jnp.where(lane.in_tree, a_tree, a_roll)
    s2, z, r, term = simulate_step(domain, cfg, knobs, params, k_env, s, a)
    return a, s2, z, r, term


def _roll(domain, cfg, knobs, params, lane: Lane):
    """One rollout step of a lane outside the tree: exactly what :func:`_act` and
    :func:`_update` do for such a lane (same keys), without the tree's rows."""
    s, depth = lane.state, lane.depth
    k_a, k_env = step_keys(lane.k_sim, depth)
    a = relevance.rollout_action(domain, cfg, k_a, s, params)
    s2, _, r, term = simulate_step(domain, cfg, knobs, params, k_env, s, a)
    return (s2, depth + 1, term, lane.ret + lane.disc * r, lane.disc * domain.discount)


def _update(domain, D, g, lane: Lane, a, s2, z, r, term, nxt, created):
    """The lane after its step; ``nxt`` is the child it descends into (EMPTY: rollout)."""
    depth, node, t = lane.depth, lane.node, lane.in_tree
    at_root = t & (depth == 0)
    d1 = at_root & (nxt != EMPTY) & ~term
    new_depth = depth + 1
    lane2 = lane.replace(
        state=s2, depth=new_depth, term=term,
        node=jnp.where(t, nxt, node),
        in_tree=t & (nxt != EMPTY),
        tree_len=lane.tree_len + t.astype(jnp.int32),
        acc=jnp.where(t, lane.acc + g[depth] * r, lane.acc),
        ret=jnp.where(t, lane.ret, lane.ret + lane.disc * r),
        disc=jnp.where(t, lane.disc, lane.disc * domain.discount),
        create=lane.create | created,
        d1_state=jnp.where(d1, s2, lane.d1_state),
        d1_action=jnp.where(at_root, a, lane.d1_action),
        d1_obs=jnp.where(at_root, z, lane.d1_obs),
        d1_valid=lane.d1_valid | d1,
    )
    return lane2, term | (new_depth >= D)


class Engine:
    """The pieces of the lane-parallel search, shared by :func:`search_lanes` and the
    streaming episode runner (:mod:`airec_jax.stream`), whose lanes also play their real
    steps and draw new episodes inside the same loop.

    B trees, W = cfg.parallel_sims lanes per tree; lane l works on tree l // W. Tree-level
    inputs (keys, beliefs, params, tables) carry a leading [B] axis; knobs are shared."""

    def __init__(self, domain, cfg, knobs, B):
        self.domain, self.cfg, self.knobs, self.B = domain, cfg, knobs, B
        self.W = cfg.parallel_sims
        self.LW = B * self.W
        self.N = cfg.num_simulations
        self.D = cfg.depth(domain.discount)
        self.capacity = self.N + 1
        tree_lib.check_key_space(self.capacity, domain.num_actions, domain.num_obs)
        self.H = tree_lib.hash_slots(self.capacity)
        self.g = power_table(domain.discount, self.D)
        self.gf = power_table(knobs["gamma_f"], self.D)
        self.entry_of = jnp.asarray(relevance.entry_of_action(domain)) if cfg.use_ire else None
        self.tree_of = jnp.arange(self.LW) // self.W        # lane -> tree

    # ---- construction ------------------------------------------------------------------
    def empty_trees(self, n=None):
        A = self.domain.num_actions
        return jax.vmap(lambda _: tree_lib.empty_tree(self.capacity, A))(
            jnp.arange(self.B if n is None else n))

    def fresh(self, active):
        """TreeSet of B empty trees; lanes of inactive trees start parked."""
        A, M = self.domain.num_actions, self.capacity
        vm = (self.B, M) if self.W > 1 else (self.B, 0)
        return TreeSet(trees=self.empty_trees(),
                       next_sim=jnp.where(active, self.W, self.N).astype(jnp.int32),
                       vl_node=jnp.zeros(vm, jnp.int32),
                       vl_child=jnp.zeros(vm + ((A,) if self.W > 1 else (0,)), jnp.int32))

    def empty_outs(self):
        B, N, S = self.B, self.N, self.domain.state_size
        return (jnp.zeros((B, N), jnp.int32), jnp.zeros((B, N), jnp.int32),
                jnp.zeros((B, N, S), jnp.int32), jnp.zeros((B, N), bool))

    def first_sims(self, active, n_trees=None):
        """int32[n * W]: the first simulation of each lane (N = parked)."""
        W = self.W
        n = self.B if n_trees is None else n_trees
        w = jnp.arange(n * W) % W
        return jnp.where(jnp.repeat(active, W) & (w < self.N), w, self.N).astype(jnp.int32)

    def start(self, keys, belief, count, sim, tree_of=None, paths=None):
        """Lane states at the start of simulation ``sim`` [lanes] (>= N: parked).

        keys, belief, count are per tree; ``tree_of`` maps lanes to them (default: this
        engine's lane -> tree map). ``paths`` (four [lanes, D] arrays) are kept, zeros if
        None."""
        tree_of = self.tree_of if tree_of is None else tree_of
        n, D = sim.shape[0], self.D
        if paths is None:
            paths = (jnp.zeros((n, D), jnp.int32), jnp.zeros((n, D), jnp.int32),
                     jnp.zeros((n, D), jnp.float32), jnp.zeros((n, D), jnp.float32))
        return jax.vmap(lambda t, s, p: _start(self.domain, keys[t], count[t], s, p,
                                               lambda i: belief[t, i]))(tree_of, sim, paths)

    # ---- backups -----------------------------------------------------------------------
    def backup(self, ts: TreeSet, table, pend, head_only=False):
        """Apply the finished simulations' backups (masked scatters, in place), and
        remove their virtual visits.

        A scatter costs per update, dropped or not, and tree paths are short, so the
        inner loop (:meth:`run`) backs up only the first ``HEAD`` path entries and leaves
        the loop when a path is longer; the full [lanes, D] backup happens outside it."""
        (rows, acts, G, ent, F), (slot, key, val) = pend
        hi = min(self.D, HEAD) if head_only else self.D
        r, a = rows[:, :hi], acts[:, :hi]
        bidx = jnp.broadcast_to(self.tree_of[:, None], r.shape)
        t = ts.trees
        ts = ts.replace(trees=t.replace(
            # Node insertions of the previous step: written here, at the start of the next
            # step, because a scatter into the hash table in the step that also probes it
            # makes XLA copy the table (O(N)) every iteration.
            hash_keys=t.hash_keys.at[self.tree_of, slot].set(key, mode="drop"),
            hash_vals=t.hash_vals.at[self.tree_of, slot].set(val, mode="drop"),
            node_visits=t.node_visits.at[bidx, r].add(1, mode="drop"),
            child_visits=t.child_visits.at[bidx, r, a].add(1, mode="drop"),
            child_value=t.child_value.at[bidx, r, a].add(G[:, :hi], mode="drop")))
        if self.W > 1:
            ts = ts.replace(vl_node=ts.vl_node.at[bidx, r].add(-1, mode="drop"),
                            vl_child=ts.vl_child.at[bidx, r, a].add(-1, mode="drop"))
        if self.cfg.use_ire:
            e = ent[:, :hi]
            table = (table[0].at[bidx, e].add(1.0, mode="drop"),
                     table[1].at[bidx, e].add(F[:, :hi], mode="drop"))
        return ts, table

    def long_pending(self, pend):
        """Some pending path is longer than the inner loop backs up."""
        if self.D <= HEAD:
            return jnp.bool_(False)
        return jnp.any(pend[0][0][:, HEAD:] < self.capacity)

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
        return rows, lanes.path_action, G, ent, F

    def no_pending(self, lanes):
        none = jnp.full((self.LW,), self.H, jnp.int32)
        return self.pending(lanes, jnp.zeros((self.LW,), bool)), (none, none, none)

    # ---- one robot step of every lane --------------------------------------------------
    def step(self, ts: TreeSet, lanes, outs, params, keys, belief, count):
        """Advance every running lane by one robot step; lanes whose simulation ended
        record their depth-1 outputs and start their tree's next one (or park).
        params: per lane. Returns (ts, lanes, outs, pend); pend must be backed up before
        the tree is read again."""
        B, W, N, LW = self.B, self.W, self.N, self.LW
        A, O = self.domain.num_actions, self.domain.num_obs
        tid, t = self.tree_of, ts.trees
        lane_ids = jnp.arange(LW)
        running = lanes.sim < N
        node = lanes.node
        n, value, nv = t.child_visits[tid, node], t.child_value[tid, node], t.node_visits[tid, node]
        vn = ts.vl_child[tid, node] if W > 1 else None
        vnv = ts.vl_node[tid, node] if W > 1 else None
        a, s2, z, r, term = jax.vmap(
            lambda p, l, *rows: _act(self.domain, self.cfg, self.knobs, p, l, *rows),
            in_axes=(0, 0, 0, 0, 0, None if vn is None else 0, None if vnv is None else 0))(
                params, lanes, n, value, nv, vn, vnv)

        # Tree bookkeeping of the lanes taking a tree step.
        intree = running & lanes.in_tree
        ekey = tree_lib.edge_key(node, a, z, A, O)
        child, slot = jax.vmap(tree_lib.lookup_at, in_axes=(None, None, 0, 0))(
            t.hash_keys, t.hash_vals, tid, ekey)
        n_a = jnp.take_along_axis(n, a[:, None], axis=1)[:, 0]
        want = intree & (child == EMPTY) & (n_a >= self.cfg.expand_after) & ~term & ~lanes.create
        if W > 1:
            # One insertion per tree and iteration: the first wanting lane; lanes that
            # reached the same key share its node, the others roll out.
            wb = want.reshape(B, W)
            first = jnp.argmax(wb, axis=1)
            win = want & (lane_ids % W == first[tid])
            same = want & ~win & (ekey == ekey[tid * W + first[tid]]) & wb.any(1)[tid]
        else:
            win, same = want, jnp.zeros_like(want)
        new_id = t.num_nodes[tid]
        nxt = jnp.where(child != EMPTY, child, jnp.where(win | same, new_id, EMPTY))
        insert = (jnp.where(win, slot, self.H), ekey, new_id)     # applied by backup()
        t = t.replace(num_nodes=t.num_nodes + jnp.zeros((B,), jnp.int32).at[tid].add(
            win.astype(jnp.int32)))
        ts = ts.replace(trees=t)
        if W > 1:
            vrow = jnp.where(intree, node, self.capacity)
            ts = ts.replace(vl_node=ts.vl_node.at[tid, vrow].add(1, mode="drop"),
                            vl_child=ts.vl_child.at[tid, vrow, a].add(1, mode="drop"))

        lanes2, ends = jax.vmap(
            lambda l, *x: _update(self.domain, self.D, self.g, l, *x))(
                lanes, a, s2, z, r, term, nxt, win)
        ends = running & ends
        lanes2 = where_lanes(running, lanes2, lanes, skip=PATH_FIELDS)
        lanes2, ends = self.burst(lanes2, ends, running, params)
        # Tree steps append to the path: one scatter per array, not a [lanes, D] select.
        d = jnp.where(intree, lanes.depth, self.D)
        put = lambda arr, v: arr.at[lane_ids, d].set(v, mode="drop")
        lanes2 = lanes2.replace(
            path_node=put(lanes.path_node, node), path_action=put(lanes.path_action, a),
            path_prefix=put(lanes.path_prefix, lanes.acc),
            path_reward=put(lanes.path_reward, r) if self.cfg.use_ire else lanes.path_reward)
        pend = (self.pending(lanes2, ends), insert)
        i = jnp.where(ends, lanes2.sim, N)
        d1a, d1o, d1s, d1v = outs
        outs = (d1a.at[tid, i].set(lanes2.d1_action, mode="drop"),
                d1o.at[tid, i].set(lanes2.d1_obs, mode="drop"),
                d1s.at[tid, i].set(lanes2.d1_state, mode="drop"),
                d1v.at[tid, i].set(lanes2.d1_valid, mode="drop"))

        # Lanes that ended take their tree's next simulation indices, in lane order.
        if W > 1:
            eb = ends.reshape(B, W).astype(jnp.int32)
            rank = (jnp.cumsum(eb, axis=1) - eb).reshape(LW)
            nxt_sim = ts.next_sim[tid] + rank
            ts = ts.replace(next_sim=ts.next_sim + eb.sum(1))
        else:
            nxt_sim = ts.next_sim
            ts = ts.replace(next_sim=ts.next_sim + ends.astype(jnp.int32))
        nxt_sim = jnp.minimum(nxt_sim, N)
        new = self.start(keys, belief, count, jnp.where(ends, nxt_sim, lanes2.sim),
                         paths=tuple(getattr(lanes2, f) for f in PATH_FIELDS))
        return ts, where_lanes(ends, new, lanes2, skip=PATH_FIELDS), outs, pend

    def burst(self, lanes, ends, running, params):
        """``cfg.burst(domain) - 1`` further rollout steps of every running lane that is
        outside the tree and not yet at the end of its simulation. Returns (lanes, ends)."""
        for _ in range(self.cfg.burst(self.domain) - 1):
            roll = running & ~ends & ~lanes.in_tree
            s2, depth, term, ret, disc = jax.vmap(
                lambda p, l: _roll(self.domain, self.cfg, self.knobs, p, l))(params, lanes)
            stepped = lanes.replace(state=s2, depth=depth, term=term, ret=ret, disc=disc)
            lanes = where_lanes(roll, stepped, lanes, skip=PATH_FIELDS)
            ends = ends | (roll & (term | (depth >= self.D)))
        return lanes, ends

    def tree_done(self, lanes):
        """bool[B]: every lane of the tree is parked (its search is complete)."""
        return jnp.all((lanes.sim >= self.N).reshape(self.B, self.W), axis=1)

    def run(self, ts, lanes, outs, table, params, keys, belief, count, stop):
        """Step the lanes until ``stop(lanes)``; every backup applied on return.

        Two nested loops and no ``cond``: a ``lax.cond`` that passes the tree through
        one branch makes XLA copy the whole tree every iteration. The inner loop applies
        head-only backups and exits early on a long path; the outer one applies it in
        full. belief, count, keys (per tree) and params (per lane) are loop-invariant."""
        def inner(c):
            ts, lanes, outs, table, pend = c
            # The previous iteration's backups land first, so this iteration's reads see
            # them (the sequential order) and the scatters can update the tree in place.
            ts, table = self.backup(ts, table, pend, head_only=True)
            ts, lanes, outs, pend = self.step(ts, lanes, outs, params, keys, belief, count)
            return ts, lanes, outs, table, pend

        def outer(c):
            c = jax.lax.while_loop(
                lambda c: ~stop(c[1]) & ~self.long_pending(c[4]), inner, c)
            ts, lanes, outs, table, pend = c
            ts, table = self.backup(ts, table, pend)
            return ts, lanes, outs, table, self.no_pending(lanes)

        c = jax.lax.while_loop(lambda c: ~stop(c[1]), outer,
                               (ts, lanes, outs, table, self.no_pending(lanes)))
        return c[:4]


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


def search_lanes(domain, cfg, knobs, params, keys, belief, count, table, active):
    """B searches at once. All inputs carry a leading [B] axis (knobs are shared).

    belief: int32[B, C, S]; count: int32[B] (>= 1); table: (float32[B, E], float32[B, E]);
    active: bool[B] trees to search (inactive ones return an untouched empty tree).
    Returns a SearchOutput with a leading [B] axis.
    """
    eng = Engine(domain, cfg, knobs, keys.shape[0])
    lanes0 = eng.start(keys, belief, count, eng.first_sims(active))
    ts, _, outs, table = eng.run(eng.fresh(active), lanes0, eng.empty_outs(), table,
                                 lane_params(params, eng.W), keys, belief, count,
                                 lambda l: jnp.all(l.sim >= eng.N))
    return SearchOutput(tree=ts.trees, d1_action=outs[0], d1_obs=outs[1], d1_state=outs[2],
                        d1_valid=outs[3], table=table)
