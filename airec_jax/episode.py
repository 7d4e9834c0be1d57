"""Episode runner: B seeded episodes in one jitted call (DOMAINS.md C2, C5, C7).

One episode: for t < max_steps: search from the particle belief, take the final action
in the real (unshaped) environment, stop if terminal, else update the belief; with IRE,
revise the features. If the belief ever empties, the rest of the episode is played by the
rollout policy on the true state (the model's fallback), and the episode is counted in
``belief_empty``. Episode i's randomness derives from (seed, i) alone, so its result does
not depend on the batch it runs in.
"""
from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp

from airec_jax import belief as belief_lib, lane_search, relevance, search as search_lib
from airec_jax.config import PlannerConfig


@chex.dataclass(frozen=True)
class EpisodeResult:
    """Per-episode outputs ([B] prefix when batched). T = domain.max_steps.

    discounted_return, undiscounted_return: float32  real, unshaped rewards
    steps: int32                real robot steps taken
    terminal: bool              the episode reached a terminal state
    belief_empty: int32         1 if the belief emptied and the fallback played on
    actions, observations: int32[T]  per step (-1 after the end)
    rewards: float32[T]         per step (0 after the end)
    activity: int32[T]          the true worker activity after each step (-1 after the end)
    """
    discounted_return: chex.Array
    undiscounted_return: chex.Array
    steps: chex.Array
    terminal: chex.Array
    belief_empty: chex.Array
    actions: chex.Array
    observations: chex.Array
    rewards: chex.Array
    activity: chex.Array


def episode_key(seed: int, index):
    return jax.random.fold_in(jax.random.PRNGKey(seed), index)


def _init_carry(domain, cfg, key, params):
    T = domain.max_steps
    k_true, k_bel, k_steps = jax.random.split(key, 3)
    bel, count = belief_lib.initial_belief(domain, cfg, k_bel, params)
    F = max(domain.num_features, 1)
    return dict(
        t=jnp.int32(0), done=jnp.bool_(False), state=domain.init_state(k_true, params),
        belief=bel, count=count, fallback=jnp.bool_(False),
        table=relevance.empty_table(domain), feature_on=jnp.ones((F,), bool),
        disc_ret=jnp.float32(0.0), undisc_ret=jnp.float32(0.0), disc=jnp.float32(1.0),
        actions=jnp.full((T,), -1, jnp.int32), observations=jnp.full((T,), -1, jnp.int32),
        rewards=jnp.zeros((T,), jnp.float32), activity=jnp.full((T,), -1, jnp.int32),
    ), k_steps


def _step_keys(k_steps, t):
    """(search, final-action, env, belief, fallback, IRE) keys of real step t."""
    return jax.random.split(jax.random.fold_in(k_steps, t), 6)


def _real_step(domain, cfg, knobs, params, c, keys, out, enabled=True):
    """Everything after the search: act, observe, update the belief and the features."""
    _, k_final, k_env, k_bel_up, k_fb, k_ire = keys
    t = c["t"]
    legal = domain.legal_actions(c["belief"][0], params)
    if cfg.use_ire:
        legal = legal & relevance.final_action_mask(domain, c["feature_on"])
    a_plan = search_lib.final_action(domain, k_final, out.tree, legal)
    a_fb = relevance.rollout_action(domain, cfg, k_fb, c["state"], params)
    a = jnp.where(c["fallback"], a_fb, a_plan)
    s2, z, r, done = domain.step(k_env, c["state"], a, params)

    new_bel, new_count = belief_lib.update(
        domain, cfg, k_bel_up, c["belief"], jnp.maximum(c["count"], 1), out, a, z, params,
        enabled=enabled & ~c["fallback"] & ~done)
    empty = ~c["fallback"] & ~done & (new_count == 0)
    table, feature_on = out.table, c["feature_on"]
    if cfg.use_ire:
        feature_on, table = relevance.revise_features(domain, knobs, k_ire, table)
        new_bel = jax.vmap(domain.apply_features, in_axes=(0, None))(new_bel, feature_on)
    keep_old = c["fallback"]          # the belief no longer matters in the fallback
    return dict(
        t=t + 1, done=done, state=s2,
        belief=jnp.where(keep_old, c["belief"], new_bel),
        count=jnp.where(keep_old, c["count"], new_count),
        fallback=c["fallback"] | empty,
        table=table, feature_on=feature_on,
        disc_ret=c["disc_ret"] + c["disc"] * r, undisc_ret=c["undisc_ret"] + r,
        disc=c["disc"] * domain.discount,
        actions=c["actions"].at[t].set(a), observations=c["observations"].at[t].set(z),
        rewards=c["rewards"].at[t].set(r),
        activity=c["activity"].at[t].set(domain.worker_activity(s2)),
    )


def _result(c) -> EpisodeResult:
    return EpisodeResult(
        discounted_return=c["disc_ret"], undiscounted_return=c["undisc_ret"], steps=c["t"],
        terminal=c["done"], belief_empty=c["fallback"].astype(jnp.int32),
        actions=c["actions"], observations=c["observations"], rewards=c["rewards"],
        activity=c["activity"])


def run_episode(domain, cfg: PlannerConfig, key, params, knobs) -> EpisodeResult:
    """One episode with the sequential reference search (vmap it for a batch)."""
    c0, k_steps = _init_carry(domain, cfg, key, params)

    def body(c):
        keys = _step_keys(k_steps, c["t"])
        out = search_lib.search(domain, cfg, knobs, params, keys[0], c["belief"],
                                jnp.maximum(c["count"], 1), c["table"])
        return _real_step(domain, cfg, knobs, params, c, keys, out)

    T = domain.max_steps
    return _result(jax.lax.while_loop(lambda c: (c["t"] < T) & ~c["done"], body, c0))


@functools.partial(jax.jit, static_argnums=(0, 1))
def run_batch_reference(domain, cfg, keys, params, knobs) -> EpisodeResult:
    """vmap of :func:`run_episode`: the readable reference the fast runner must equal."""
    return jax.vmap(lambda k, p: run_episode(domain, cfg, k, p, knobs))(keys, params)


@functools.partial(jax.jit, static_argnums=(0, 1))
def run_batch_lockstep(domain, cfg, keys, params, knobs) -> EpisodeResult:
    """Run len(keys) episodes in lock step. params: pytree with a leading batch axis [B].

    One loop over real steps while any episode is running, with the lane-parallel search
    inside: every real step waits for the slowest search of the batch and a finished
    episode idles until the last one ends. Kept as the baseline of the streaming runner
    (:func:`run_batch`), which it equals bit for bit, as both equal
    :func:`run_batch_reference`."""
    T = domain.max_steps
    c0, k_steps = jax.vmap(lambda k, p: _init_carry(domain, cfg, k, p))(keys, params)

    def body(c):
        active = (c["t"] < T) & ~c["done"]
        ks = jax.vmap(_step_keys)(k_steps, c["t"])
        out = lane_search.search_lanes(domain, cfg, knobs, params, ks[:, 0], c["belief"],
                                       jnp.maximum(c["count"], 1), c["table"],
                                       active & ~c["fallback"])
        new = jax.vmap(lambda p, ci, k, o, en: _real_step(domain, cfg, knobs, p, ci, k, o, en))(
            params, c, ks, out, active)
        return jax.tree.map(
            lambda n, o: jnp.where(active.reshape((-1,) + (1,) * (n.ndim - 1)), n, o), new, c)

    c = jax.lax.while_loop(lambda c: jnp.any((c["t"] < T) & ~c["done"]), body, c0)
    return _result(c)


def run_batch(domain, cfg, keys, params, knobs, lanes=None, group=None) -> EpisodeResult:
    """Run len(keys) episodes on ``lanes`` streaming search lanes (default: a few
    episodes per lane, see :mod:`airec_jax.stream`). params: pytree with a leading [E] axis.
    Bit-identical to :func:`run_batch_reference` for any lanes and group."""
    from airec_jax import stream
    E = keys.shape[0]
    lanes = stream.default_lanes(E) if lanes is None else lanes
    group = stream.default_group(lanes) if group is None else group
    return stream.run_stream(domain, cfg, keys, params, knobs, lanes, group)


def batch_keys(seed: int, indices):
    """Episode keys for the given episode indices: key_i = fold_in(PRNGKey(seed), i)."""
    return jax.vmap(lambda i: episode_key(seed, i))(jnp.asarray(indices, jnp.uint32))


def run_batch_sharded(domain, cfg, keys, params, knobs, devices=None, lanes=None):
    """:func:`run_batch` with the episodes split over ``devices`` (default: all local
    devices): each device streams its own share of the episodes on ``lanes`` lanes
    (default: chosen from its share), with no cross-device traffic inside the loop.
    Results equal the single-device run, since each episode depends only on its own key."""
    return compile_batch(domain, cfg, keys, params, knobs, lanes=lanes, devices=devices)(
        keys, params, knobs)


class CompiledBatch:
    """An ahead-of-time compiled runner ``f(keys, params, knobs) -> EpisodeResult`` for
    one episode count. With several devices the episodes are padded to a multiple of the
    device count (the padding episodes are played and dropped), then sharded."""

    def __init__(self, compiled, episodes, padded, devices, lanes):
        self._compiled, self.episodes, self.padded = compiled, episodes, padded
        self.devices, self.lanes = devices, lanes

    def __call__(self, keys, params, knobs):
        if keys.shape[0] != self.episodes:
            raise ValueError(f"compiled for {self.episodes} episodes, got {keys.shape[0]}")
        keys, params = _pad(keys, params, self.padded)
        res = self._compiled(keys, params, knobs)
        if self.padded == self.episodes:
            return res
        return jax.tree.map(lambda x: x[:self.episodes], res)


def _pad(keys, params, padded):
    extra = padded - keys.shape[0]
    if extra == 0:
        return keys, params
    rep = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])
    return rep(keys), jax.tree.map(rep, params)


def compile_batch(domain, cfg, keys, params, knobs, lanes=None, devices=None):
    """Compile the streaming runner for len(keys) episodes, sharded over ``devices``
    (default: all local devices; one device when there is one or the batch is a single
    episode). ``lanes`` is per device. Returns a :class:`CompiledBatch`."""
    from airec_jax import stream
    devices = tuple(jax.local_devices() if devices is None else devices)
    E = keys.shape[0]
    n = max(1, min(len(devices), E))
    devices = devices[:n]
    padded = -(-E // n) * n
    per_dev = padded // n
    lanes = (stream.default_lanes(per_dev, devices[0].platform) if lanes is None
             else min(lanes, per_dev))
    group = stream.default_group(lanes)
    pk, pp = _pad(keys, params, padded)
    if n == 1:
        fn = jax.jit(lambda k, p, kn: stream.run_stream.__wrapped__(
            domain, cfg, k, p, kn, lanes, group))
    else:
        fn = _sharded_fn(domain, cfg, devices, lanes, group)
    return CompiledBatch(fn.lower(pk, pp, knobs).compile(), E, padded, devices, lanes)


@functools.lru_cache(maxsize=None)
def _sharded_fn(domain, cfg, devices, lanes, group):
    import numpy as np
    from jax.sharding import Mesh, PartitionSpec as P

    from airec_jax import stream

    mesh = Mesh(np.asarray(devices), ("batch",))

    def local(keys, params, knobs):
        return stream.run_stream.__wrapped__(domain, cfg, keys, params, knobs, lanes, group)

    return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(P("batch"), P("batch"), P()),
                                 out_specs=P("batch"), check_vma=False))
