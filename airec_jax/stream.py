"""Streaming episode runner: L search lanes play E episodes from a queue, asynchronously.

The lock-step runner (:func:`airec_jax.episode.run_batch_lockstep`) searches all episodes'
current steps together and then takes all real steps together, so every real step waits
for the slowest search of the batch, and a lane whose episode ended idles until the
longest episode ends. Here the real step is one more phase of the lane state machine of
:mod:`airec_jax.lane_search`: the lanes search until some tree's search is complete; then
at most ``group`` such trees, gathered into a small batch, take their real step, update
their belief and features, reset their tree and start the next search, and a tree whose
episode ended writes its result and draws the next episode from the queue. The other
trees' searches simply go on, so no lane waits for another and lanes stay busy until the
queue is empty.

Each episode's randomness still derives from its own key alone (its tree is reset between
searches exactly as a fresh tree), so results are bit-identical to the reference runner
whatever the number of lanes, the group size or the episode's position in the queue.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from airec_jax import lane_search
from airec_jax.episode import EpisodeResult, _init_carry, _real_step, _result, _step_keys
from airec_jax.search import SearchOutput

# Episode-carry fields written to the results when an episode ends.
_RESULT_FIELDS = ("t", "done", "fallback", "disc_ret", "undisc_ret", "actions",
                  "observations", "rewards", "activity")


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


def default_group(lanes: int) -> int:
    """Real steps per loop iteration: lanes rarely finish a search in the same iteration,
    so a small group suffices; a finished lane beyond the group waits one iteration."""
    return max(1, min(lanes, 4))


def _take(tree, idx):
    return jax.tree.map(lambda x: x[idx], tree)


def _put(tree, idx, new):
    """Write rows ``new`` at ``idx`` (indices out of range are dropped)."""
    return jax.tree.map(lambda x, n: x.at[idx].set(n, mode="drop"), tree, new)


@functools.partial(jax.jit, static_argnums=(0, 1, 5, 6))
def run_stream(domain, cfg, keys, params, knobs, lanes: int, group: int) -> EpisodeResult:
    """Play len(keys) episodes on ``lanes`` lanes. params: pytree with a leading [E] axis.

    Returns the EpisodeResult of every episode in episode order (leading [E] axis)."""
    E, L, K = keys.shape[0], lanes, group
    T, N = domain.max_steps, cfg.num_simulations
    eng = lane_search.Engine(domain, cfg, knobs, L)

    first = jnp.minimum(jnp.arange(L), E - 1)
    ep0 = jnp.where(jnp.arange(L) < E, jnp.arange(L), E).astype(jnp.int32)
    lp0 = _take(params, first)
    c0, k_steps0 = jax.vmap(lambda k, p: _init_carry(domain, cfg, k, p))(keys[first], lp0)
    sk0 = jax.vmap(_step_keys)(k_steps0, c0["t"])
    lanes0 = eng.start(sk0[:, 0], c0["belief"], jnp.maximum(c0["count"], 1),
                       eng.first_sims(ep0 < E))
    res0 = {f: jnp.zeros((E,) + c0[f].shape[1:], c0[f].dtype) for f in _RESULT_FIELDS}
    W = eng.W

    def real_steps(ts, lns, outs, c, sk, k_steps, ep, lp, next_ep, res):
        """Real step of up to K trees whose search finished; next search or episode."""
        ready = eng.tree_done(lns) & (ep < E)
        idx = jnp.nonzero(ready, size=K, fill_value=L)[0]
        ok = idx < L
        gi = jnp.minimum(idx, L - 1)
        ck, pk = _take(c, gi), _take(lp, gi)
        out = SearchOutput(tree=_take(ts.trees, gi), d1_action=outs[0][gi], d1_obs=outs[1][gi],
                           d1_state=outs[2][gi], d1_valid=outs[3][gi], table=ck["table"])
        new = jax.vmap(lambda p, ci, k, o, en: _real_step(domain, cfg, knobs, p, ci, k, o, en))(
            pk, ck, sk[gi], out, ok)

        # Finished episodes: record them, draw the next ones from the queue.
        fin = ok & (new["done"] | (new["t"] >= T))
        e_fin = jnp.where(fin, ep[gi], E)
        res = {f: res[f].at[e_fin].set(new[f], mode="drop") for f in _RESULT_FIELDS}
        drawn = next_ep + jnp.cumsum(fin) - 1
        ne = jnp.minimum(drawn, E - 1)
        p_new = _take(params, ne)
        c_new, ks_new = jax.vmap(lambda k, p: _init_carry(domain, cfg, k, p))(keys[ne], p_new)
        c_next = lane_search.where_lanes(fin, c_new, new)
        k_next = jnp.where(fin[:, None], ks_new, k_steps[gi])
        p_next = lane_search.where_lanes(fin, p_new, pk)
        ep_next = jnp.where(fin, jnp.where(drawn < E, drawn, E), ep[gi]).astype(jnp.int32)
        next_ep = next_ep + jnp.sum(fin).astype(jnp.int32)

        # The next search starts on a fresh tree (none in the fallback or once idle).
        sk_next = jax.vmap(_step_keys)(k_next, c_next["t"])
        searching = (ep_next < E) & ~c_next["fallback"]
        l_next = eng.start(sk_next[:, 0], c_next["belief"], jnp.maximum(c_next["count"], 1),
                           eng.first_sims(searching, K), tree_of=jnp.arange(K * W) // W)
        lidx = (idx[:, None] * W + jnp.arange(W)[None, :]).reshape(-1)   # >= L*W: dropped
        ts = ts.replace(trees=_put(ts.trees, idx, eng.empty_trees(K)),
                        next_sim=ts.next_sim.at[idx].set(
                            jnp.where(searching, W, N).astype(jnp.int32), mode="drop"))
        return (ts, _put(lns, lidx, l_next), _put(c, idx, c_next),
                sk.at[idx].set(sk_next, mode="drop"), k_steps.at[idx].set(k_next, mode="drop"),
                ep.at[idx].set(ep_next, mode="drop"), _put(lp, idx, p_next), next_ep, res)

    def body(s):
        ts, lns, outs, c, sk, k_steps, ep, lp, next_ep, res = s
        # Search until some tree's search is complete (beliefs, keys and params stay
        # fixed meanwhile), then let up to K such trees take their real step.
        ready = lambda l: jnp.any(eng.tree_done(l) & (ep < E))
        ts, lns, outs, table = eng.run(ts, lns, outs, c["table"], lane_search.lane_params(lp, W),
                                       sk[:, 0], c["belief"], jnp.maximum(c["count"], 1),
                                       ready)
        c = dict(c, table=table)
        ts, lns, c, sk, k_steps, ep, lp, next_ep, res = real_steps(
            ts, lns, outs, c, sk, k_steps, ep, lp, next_ep, res)
        return ts, lns, outs, c, sk, k_steps, ep, lp, next_ep, res

    init = (eng.fresh(ep0 < E), lanes0, eng.empty_outs(), c0, sk0, k_steps0, ep0, lp0,
            jnp.int32(min(L, E)), res0)
    s = jax.lax.while_loop(lambda s: jnp.any(s[6] < E), body, init)
    return _result(s[9])
