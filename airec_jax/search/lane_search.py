"""Lane-parallel search: B trees, W lanes per tree, advanced one robot step per iteration.
This module owns the scheduling (:class:`Engine`: construction, lane starts, the search
loop) and the entry point :func:`search_lanes`; the lane state, step and backup live in
:mod:`airec_jax.search.lane_state`, :mod:`airec_jax.search.lane_step` and :mod:`airec_jax.search.lane_backup`,
the rules shared with the reference in :mod:`airec_jax.search.search_core`.

The same algorithm as :mod:`airec_jax.search.search` (and, with W = 1, bit-identical to it: same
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

import jax
import jax.numpy as jnp

from airec_jax import rng
from airec_jax.search import lane_backup, tree as tree_lib
from airec_jax.search.lane_state import LoopState, TreeSet, lane_params, start_lane, where_lanes
from airec_jax.search.lane_step import tree_step
from airec_jax.search.search_core import D1Record, SearchSetup

__all__ = ["Engine", "lane_params", "search_lanes", "where_lanes"]


class Engine(SearchSetup):
    """The lane-parallel search's shapes and schedule, shared by :func:`search_lanes` and
    the streaming episode runner (:mod:`airec_jax.play.stream`), whose lanes also play their
    real steps and draw new episodes inside the same loop.

    B trees, W = cfg.parallel_sims lanes per tree; lane l works on tree l // W. Tree-level
    inputs (keys, beliefs, params, tables) carry a leading [B] axis; knobs are shared."""

    def __init__(self, domain, cfg, knobs, B):
        super().__init__(domain, cfg, knobs)
        self.B = B
        self.W = cfg.parallel_sims
        self.LW = B * self.W
        self.H = tree_lib.hash_slots(self.capacity)
        self.tree_of = jnp.arange(self.LW) // self.W        # lane -> tree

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
        """The D1Record of B searches, empty."""
        return D1Record.zeros((self.B, self.N_cap), self.domain.state_size)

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
        return jax.vmap(lambda t, s, p: start_lane(self.domain, keys[t], count[t], s, p,
                                                   lambda i: belief[t, i]))(tree_of, sim, paths)

    def tree_done(self, lanes):
        """bool[B]: every lane of the tree is parked (its search is complete)."""
        return jnp.all((lanes.sim >= self.N).reshape(self.B, self.W), axis=1)

    def run(self, ts, lanes, d1, table, params, keys, belief, count, stop):
        """Step the lanes until ``stop(lanes)``; every backup and insertion applied on
        return.
        Returns (ts, lanes, d1, table).

        One loop and no ``cond``: a ``lax.cond`` that passes the tree through one branch
        makes XLA copy the whole tree every iteration. belief, count, keys (per tree) and
        params (per lane) are loop-invariant."""
        def body(s: LoopState):
            # The previous iteration's node insertions land first (hash-table scatters
            # in the step that probes the table would make XLA copy it); this step's
            # backups land at its end, after its path writes: a backup loop that read the
            # paths before those in-place writes made XLA copy two [lanes, D] path
            # arrays every iteration (D = 458 on the hotel: 1.11-1.20x there).
            # Either way the next step's reads see every backup (the sequential order).
            ts = lane_backup.insert_nodes(self, s.trees, s.pend)
            ts, lanes, d1, pend = tree_step(self, ts, s.lanes, s.d1, params, keys, belief,
                                            count)
            ts, table = lane_backup.add_backups(self, ts, s.table, pend, lanes)
            return LoopState(trees=ts, lanes=lanes, d1=d1, table=table, pend=pend)

        s = jax.lax.while_loop(lambda s: ~stop(s.lanes), body, LoopState(
            trees=ts, lanes=lanes, d1=d1, table=table,
            pend=lane_backup.no_pending(self, lanes)))
        return lane_backup.insert_nodes(self, s.trees, s.pend), s.lanes, s.d1, s.table


def search_lanes(domain, cfg, knobs, params, keys, belief, count, table, active):
    """B searches at once. All inputs carry a leading [B] axis (knobs are shared).

    belief: int32[B, C, S]; count: int32[B] (>= 1); table: (float32[B, E], float32[B, E]);
    active: bool[B] trees to search (inactive ones return an untouched empty tree).
    Returns a SearchOutput with a leading [B] axis.
    """
    keys = rng.wrap(cfg.rng, keys)
    eng = Engine(domain, cfg, knobs, keys.shape[0])
    lanes0 = eng.start(keys, belief, count, eng.first_sims(active))
    ts, _, d1, table = eng.run(eng.fresh(active), lanes0, eng.empty_outs(), table,
                               lane_params(params, eng.W), keys, belief, count,
                               lambda l: jnp.all(l.sim >= eng.N))
    return d1.output(ts.trees, table)
