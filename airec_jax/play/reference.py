"""The sequential reference runner: one episode at a time with the readable reference
search (:func:`airec_jax.search.search.search`), vmapped for a batch. The fast runners
(:mod:`airec_jax.play.batch`, :mod:`airec_jax.play.stream`) must equal it bit for bit.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from airec_jax.search import search as search_lib, tree as tree_lib
from airec_jax.xla import xla_options
from airec_jax.config import PlannerConfig
from airec_jax.search.search_core import D1Record
from airec_jax.play.episode import (EpisodeResult, init_carry, real_step, real_step_keys,
                               result, search_count)


def run_episode(domain, cfg: PlannerConfig, key, params, knobs) -> EpisodeResult:
    """One episode with the sequential reference search (vmap it for a batch)."""
    return run_episode_counted(domain, cfg, key, params, knobs)[0]


def run_episode_counted(domain, cfg: PlannerConfig, key, params, knobs):
    """:func:`run_episode` and its simulated steps: (EpisodeResult, int32[T, 2] tree and
    rollout steps of each real step's search; 0 where the fast runners do not search)."""
    c0, k_steps = init_carry(domain, cfg, key, params, knobs)
    T = domain.max_steps

    def body(x):
        c, steps = x
        keys = real_step_keys(k_steps, c.t)
        empty = tree_lib.empty_tree(cfg.num_simulations + 1, domain.num_actions)
        if not cfg.searches:
            # The random baseline: no search, the real step acts on an empty tree
            # (uniform over the legal actions) and updates the belief by rejection.
            out = D1Record.zeros((cfg.num_simulations,), domain.state_size).output(
                empty, c.table)
            return (real_step(domain, cfg, knobs, params, c, keys, out), steps)
        out, n = search_lib.search_counted(domain, cfg, knobs, params, keys[0], c.belief,
                                           search_count(c), c.table)
        # Once the belief has emptied the fast runners search no more (the fallback acts
        # without a tree): the step sees an empty tree and the IRE table as it was, so
        # its records (root visits, Q) are those of no search, as theirs are.
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(c.fallback, b, a),
                                             new, old)
        out = out.replace(tree=keep(out.tree, empty), table=keep(out.table, c.table))
        return (real_step(domain, cfg, knobs, params, c, keys, out),
                steps.at[c.t].set(jnp.where(c.fallback, 0, n)))

    c, steps = jax.lax.while_loop(lambda x: (x[0].t < T) & ~x[0].done, body,
                                  (c0, jnp.zeros((T, 2), jnp.int32)))
    return result(c), steps


@functools.partial(xla_options.jit, static_argnums=(0, 1))
def run_batch_reference(domain, cfg, keys, params, knobs) -> EpisodeResult:
    """vmap of :func:`run_episode`: the readable reference the fast runner must equal."""
    return jax.vmap(lambda k, p: run_episode(domain, cfg, k, p, knobs))(keys, params)
