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
def run_batch(domain, cfg, keys, params, knobs) -> EpisodeResult:
    """Run len(keys) episodes at once. params: pytree with a leading batch axis [B].

    Explicitly batched: one loop over real steps while any episode is running, with the
    lane-parallel search inside; finished episodes are frozen and cost no simulations.
    Bit-identical to :func:`run_batch_reference`."""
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


def batch_keys(seed: int, indices):
    """Episode keys for the given episode indices: key_i = fold_in(PRNGKey(seed), i)."""
    return jax.vmap(lambda i: episode_key(seed, i))(jnp.asarray(indices, jnp.uint32))


def run_batch_sharded(domain, cfg, keys, params, knobs, devices=None) -> EpisodeResult:
    """:func:`run_batch` with the episode batch split over ``devices`` (default: all local
    devices) by ``shard_map``: each device plays its own slice of episodes independently
    (no cross-device traffic inside the loop). Results equal the single-device run, since
    each episode depends only on its own key. The batch must divide evenly."""
    devices = tuple(jax.local_devices() if devices is None else devices)
    B = keys.shape[0]
    if B % len(devices):
        raise ValueError(f"episodes ({B}) must be a multiple of the device count "
                         f"({len(devices)}) to shard the batch")
    if len(devices) == 1:
        return run_batch(domain, cfg, keys, params, knobs)
    return _sharded_fn(domain, cfg, devices)(keys, params, knobs)


def compile_batch(domain, cfg, keys, params, knobs):
    """Ahead-of-time compiled batch runner ``f(keys, params, knobs)``: sharded over all
    local devices when there are several and the batch divides evenly, else one device."""
    devices = tuple(jax.local_devices())
    if len(devices) > 1 and keys.shape[0] % len(devices) == 0:
        return _sharded_fn(domain, cfg, devices).lower(keys, params, knobs).compile()
    return run_batch.lower(domain, cfg, keys, params, knobs).compile()


@functools.lru_cache(maxsize=None)
def _sharded_fn(domain, cfg, devices):
    import numpy as np
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.asarray(devices), ("batch",))

    def local(keys, params, knobs):
        return run_batch.__wrapped__(domain, cfg, keys, params, knobs)

    return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(P("batch"), P("batch"), P()),
                                 out_specs=P("batch"), check_vma=False))
