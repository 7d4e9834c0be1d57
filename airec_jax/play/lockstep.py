"""The lock-step batch runner, kept as the baseline the streaming runner is measured
against (``airec bench --lockstep``, :mod:`airec_jax.bench.bench`).

One loop over real steps while any episode is running, with the lane-parallel search
inside: every real step waits for the slowest search of the batch and a finished episode
idles until the last one ends. It equals the streaming runner (:func:`airec_jax.play.batch.
run_batch`) bit for bit, as both equal :func:`airec_jax.play.reference.run_batch_reference`.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from airec_jax.search import lane_search
from airec_jax.xla import xla_options
from airec_jax.play.episode import (EpisodeResult, init_carry, real_step, real_step_keys,
                               result, search_count)


@functools.partial(xla_options.jit, static_argnums=(0, 1))
def run_batch_lockstep(domain, cfg, keys, params, knobs, env_params=None) -> EpisodeResult:
    """Run len(keys) episodes in lock step. params: pytree with a leading batch axis [B].

    ``env_params`` (same shape; default ``params``): the parameters the real world runs
    on, where they differ from the planner's model (a mismatched or fitted model,
    ``scripts/fit_recovery.py``); the initial states are drawn with the planner's."""
    T = domain.max_steps
    env_params = params if env_params is None else env_params
    c0, k_steps = jax.vmap(lambda k, p: init_carry(domain, cfg, k, p, knobs))(keys, params)

    def body(c):
        active = (c.t < T) & ~c.done
        ks = jax.vmap(real_step_keys)(k_steps, c.t)
        out = lane_search.search_lanes(domain, cfg, knobs, params, ks[:, 0], c.belief,
                                       search_count(c), c.table,
                                       active & ~c.fallback & cfg.searches)
        new = jax.vmap(lambda p, pe, ci, k, o, en: real_step(
            domain, cfg, knobs, p, ci, k, o, en, env_params=pe))(
            params, env_params, c, ks, out, active)
        return lane_search.where_lanes(active, new, c)

    return result(jax.lax.while_loop(lambda c: jnp.any((c.t < T) & ~c.done), body, c0))
