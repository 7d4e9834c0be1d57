"""Streaming episode runner: L search lanes play E episodes from a queue, asynchronously.
This module owns the streaming loop and its state (:class:`StreamState`); batching and
sharding over devices are :mod:`airec_jax.play.batch`'s, the real step :mod:`airec_jax.play.episode`'s
and the search :mod:`airec_jax.search.lane_search`'s.

The lock-step runner (:func:`airec_jax.play.lockstep.run_batch_lockstep`) searches all
episodes' current steps together and then takes all real steps together, so every real
step waits for the slowest search of the batch, and a lane whose episode ended idles until
the longest episode ends. Here the real step is one more phase of the lane state machine
of :mod:`airec_jax.search.lane_search`: the lanes search until some tree's search is complete;
then at most ``group`` such trees, gathered into a small batch, take their real step,
update their belief and features, reset their tree and start the next search, and a tree
whose episode ended writes its result and draws the next episode from the queue. The
other trees' searches simply go on, so no lane waits for another and lanes stay busy until
the queue is empty.

Each episode's randomness still derives from its own key alone (its tree is reset between
searches exactly as a fresh tree), so results are bit-identical to the reference runner
whatever the number of lanes, the group size or the episode's position in the queue.
"""
from __future__ import annotations

import functools
from typing import Any

import chex
import jax
import jax.numpy as jnp

from airec_jax.search import lane_search, phases
from airec_jax.xla import xla_options
from airec_jax.play.episode import (EpisodeCarry, EpisodeResult, init_carry, real_step,
                               real_step_keys, result, search_count)
from airec_jax.search.lane_state import Lane, TreeSet, where_lanes
from airec_jax.search.search_core import D1Record


@chex.dataclass(frozen=True)
class StreamState:
    """The streaming loop's carry. L = lanes (trees), W lanes of search per tree.

    trees: TreeSet [L]; lanes: Lane [L * W]; d1: D1Record [L, N]  the lane search.
    carry: EpisodeCarry [L]  the episode each tree plays; params: its params [L].
    step_keys: [L, 6] keys of its current real step; k_steps: [L] its step-key root.
    episode: int32[L]  its episode index (E: idle).
    next_episode: int32  the head of the queue.  results: EpisodeResult [E].
    reset: int32[K]  trees to empty before the search goes on (L: none), see _real_steps.
    """
    trees: TreeSet
    lanes: Lane
    d1: D1Record
    carry: EpisodeCarry
    step_keys: chex.Array
    k_steps: chex.Array
    episode: chex.Array
    params: Any
    next_episode: chex.Array
    results: EpisodeResult
    reset: chex.Array


def default_lanes(episodes: int, platform: str | None = None) -> int:
    """Lanes for ``episodes`` on one device. On a CPU a lane step is scalar work, so wide
    lanes buy little and idle lanes at the end of a batch cost as much as busy ones
    (measured, Maintenance 1024 sims, 50 episodes per core, fastest of 5: 4 lanes 95k,
    6 lanes 98k, 8 lanes 126k, 12 lanes 120k sims/s; `airec bench --domain maintenance
    --episodes 100 --repeats 5 --lanes L`); 8 also keeps several episodes per lane, which
    balances the lanes' work. An accelerator needs width: one lane per episode."""
    platform = platform or jax.default_backend()
    cap = 8 if platform == "cpu" else episodes
    return max(1, min(episodes, cap))


def default_group(lanes: int, platform: str | None = None) -> int:
    """Real steps per outer iteration (K). The real step is vmapped over K trees, masked,
    so each outer iteration pays for K real steps however many trees finished; a finished
    tree beyond the group costs nothing but one more outer iteration (the search loop
    then stops at once, its condition already true). On a CPU that makes K = 1 the
    fastest: Maintenance medium POMCP 1024 sims, 100 episodes on 8 lanes, K = 1 took
    0.84x the CPU time of K = 4 (0.74x the wall time), episodes identical
    (``scripts/real_step_group.py --pairs 8x4,8x1``, fastest of 3, a shared core). An
    accelerator runs the K real steps side by side, and many trees finish together
    there (one lane per episode), so it keeps a group of 4."""
    platform = platform or jax.default_backend()
    return 1 if platform == "cpu" else max(1, min(lanes, 4))


def _take(tree, idx):
    return jax.tree.map(lambda x: x[idx], tree)


def _root_view(trees, idx):
    """Trees ``idx`` of a batched Tree cut down to their root node (node 0): all that the
    real step reads (:func:`airec_jax.play.episode.real_step`)."""
    return trees.replace(node_visits=trees.node_visits[idx, :1],
                         child_visits=trees.child_visits[idx, :1],
                         child_value=trees.child_value[idx, :1],
                         hash_keys=trees.hash_keys[idx, :1], hash_vals=trees.hash_vals[idx, :1],
                         num_nodes=trees.num_nodes[idx])


def _put(tree, idx, new):
    """Write rows ``new`` at ``idx`` (indices out of range are dropped)."""
    return jax.tree.map(lambda x, n: x.at[idx].set(n, mode="drop"), tree, new)


def _init_episodes(eng, keys, params, ep):
    """(carry, step-key root, params) of episodes ``ep`` before their first step."""
    p = _take(params, ep)
    c, k_steps = jax.vmap(lambda k, pi: init_carry(eng.domain, eng.cfg, k, pi, eng.knobs))(
        keys[ep], p)
    return c, k_steps, p


def _start_searches(eng, c, k_steps, active):
    """(real-step keys, lanes) of the searches of n trees' current real steps."""
    n, W = c.t.shape[0], eng.W
    sk = jax.vmap(real_step_keys)(k_steps, c.t)
    lanes = eng.start(sk[:, 0], c.belief, search_count(c), eng.first_sims(active, n),
                      tree_of=jnp.arange(n * W) // W)
    return sk, lanes


def _real_steps(eng, keys, params, K, s: StreamState) -> StreamState:
    """Real step of up to K trees whose search finished; next search or episode."""
    E, L, T = keys.shape[0], eng.B, eng.domain.max_steps
    idx = jnp.nonzero(eng.tree_done(s.lanes) & (s.episode < E), size=K, fill_value=L)[0]
    ok = idx < L
    gi = jnp.minimum(idx, L - 1)
    ck, pk = _take(s.carry, gi), _take(s.params, gi)
    # The real step reads the root's rows only (final action, root visits and Q): a view
    # of the tree with the root alone, not a gather of K whole trees.
    out = _take(s.d1, gi).output(_root_view(s.trees.trees, gi), ck.table)
    new = phases.run("real_step", jax.vmap(
        lambda p, ci, k, o, en: real_step(eng.domain, eng.cfg, eng.knobs, p, ci, k, o, en)),
        pk, ck, s.step_keys[gi], out, ok)

    # Finished episodes: record them, draw the next ones from the queue.
    fin = ok & (new.done | (new.t >= T))
    results = _put(s.results, jnp.where(fin, s.episode[gi], E), result(new))
    drawn = s.next_episode + jnp.cumsum(fin) - 1

    def draw(_):
        c_new, ks_new, p_new = _init_episodes(eng, keys, params, jnp.minimum(drawn, E - 1))
        return (where_lanes(fin, c_new, new), where_lanes(fin, ks_new, s.k_steps[gi]),
                where_lanes(fin, p_new, pk))

    # An initial belief is P draws of the initial state: drawn only in the real steps
    # that end an episode (one in tens), not for K trees in every one. The branches carry
    # K episodes' carries, never a tree (a cond that passes the tree copies it).
    c_next, k_next, p_next = jax.lax.cond(jnp.any(fin), draw,
                                          lambda _: (new, s.k_steps[gi], pk), None)
    ep_next = jnp.where(fin, jnp.where(drawn < E, drawn, E), s.episode[gi]).astype(jnp.int32)

    # The next search starts on a fresh tree (none in the fallback, once idle, or for the
    # random baseline, whose real steps act on the empty tree at once).
    searching = (ep_next < E) & ~c_next.fallback & eng.cfg.searches
    sk_next, l_next = _start_searches(eng, c_next, k_next, searching)
    W, N = eng.W, eng.N
    lidx = (idx[:, None] * W + jnp.arange(W)[None, :]).reshape(-1)   # >= L*W: dropped
    # The trees that took their step are emptied at the start of the next iteration
    # (``reset``), not here: an in-place write after the root reads above made XLA copy
    # every tree array (twice) in every iteration.
    ts = s.trees.replace(next_sim=s.trees.next_sim.at[idx].set(
                             jnp.where(searching, W, N).astype(jnp.int32), mode="drop"))
    return s.replace(
        trees=ts, lanes=_put(s.lanes, lidx, l_next), carry=_put(s.carry, idx, c_next),
        step_keys=s.step_keys.at[idx].set(sk_next, mode="drop"),
        k_steps=s.k_steps.at[idx].set(k_next, mode="drop"),
        episode=s.episode.at[idx].set(ep_next, mode="drop"),
        params=_put(s.params, idx, p_next),
        next_episode=s.next_episode + jnp.sum(fin).astype(jnp.int32), results=results,
        reset=idx)


@functools.partial(xla_options.jit, static_argnums=(0, 1, 5, 6))
def run_stream(domain, cfg, keys, params, knobs, lanes: int, group: int) -> EpisodeResult:
    """Play len(keys) episodes on ``lanes`` lanes. params: pytree with a leading [E] axis.

    Returns the EpisodeResult of every episode in episode order (leading [E] axis)."""
    E, L = keys.shape[0], lanes
    eng = lane_search.Engine(domain, cfg, knobs, L)

    ep0 = jnp.where(jnp.arange(L) < E, jnp.arange(L), E).astype(jnp.int32)
    c0, k_steps0, lp0 = _init_episodes(eng, keys, params, jnp.minimum(jnp.arange(L), E - 1))
    search0 = (ep0 < E) & cfg.searches
    sk0, lanes0 = _start_searches(eng, c0, k_steps0, search0)
    res0 = jax.tree.map(lambda x: jnp.zeros((E,) + x.shape[1:], x.dtype), result(c0))

    def body(s: StreamState):
        # Empty the trees of the last real steps, search until some tree's search is
        # complete (beliefs, keys and params stay fixed meanwhile), then let up to K such
        # trees take their real step.
        ready = lambda l: jnp.any(eng.tree_done(l) & (s.episode < E))
        trees = s.trees.replace(trees=_put(s.trees.trees, s.reset, eng.empty_trees(group)))
        ts, lns, d1, table = eng.run(
            trees, s.lanes, s.d1, s.carry.table, lane_search.lane_params(s.params, eng.W),
            s.step_keys[:, 0], s.carry.belief, search_count(s.carry), ready)
        s = s.replace(trees=ts, lanes=lns, d1=d1, carry=s.carry.replace(table=table))
        return _real_steps(eng, keys, params, group, s)

    init = StreamState(trees=eng.fresh(search0), lanes=lanes0, d1=eng.empty_outs(),
                       carry=c0, step_keys=sk0, k_steps=k_steps0, episode=ep0, params=lp0,
                       next_episode=jnp.int32(min(L, E)), results=res0,
                       reset=jnp.full((group,), L, jnp.int32))
    s = jax.lax.while_loop(lambda s: jnp.any(s.episode < E), body, init)
    return s.results
