"""Capacity buckets: one executable serves many simulation budgets (issue #12).

The simulation budget N and the particle count P only bound loops and counts: the tree,
the depth-1 record and the belief buffer are arrays of a static *capacity*. So an
executable compiled for capacity C plays every budget N <= C, bit-identically to one
compiled for exactly N, when N and P arrive as traced values:

* the tree's node ids come from a counter and its hash lookups find the same child for
  any table size; rows past N of the depth-1 record stay invalid;
* every random draw over a particle or attempt axis is a prefix of the same draw over a
  longer axis (threefry draws ``randint``/``split``/``uniform`` element by element), and
  the rows past the budget are masked out.

Budgets are bucketed by powers of a factor F from :data:`BASE` = 32: with the default
F = 2 a budget runs in the next power of two (exactly its own size for the usual doubling
budgets, at most 2x otherwise); ``AIREC_CAPACITY_FACTOR=8`` gives buckets 32, 256, 2048,
16384, 131072, so the paper's 13 budgets compile 5 executables per domain and planner
instead of 13 (and PGS shares RAGE's). The price is the O(capacity) part of a real step (resetting trees, the
depth-1 record, the belief buffer and its intention readout), measured with
``scripts/capacity_overhead.py`` (Maintenance POMCP, 100 episodes, one core: 1024 sims in
capacity 2048 run 1.22x the exact time, 300 sims in 2048 1.57x). So F = 2 is the default
for runs, and F = 8 pays where compiling dominates (the test suite, short explorations).

:func:`shared` turns a (config, knobs) pair into the executable's: the config with its
budget replaced by the capacities (and PGS mapped onto RAGE's program,
:mod:`airec_jax.search.switches`), and the knobs with the true budget added under
:data:`SIMS` and :data:`PARTICLES` (and the IRE switch). Code below the batch layer reads the budget through
:func:`sims`, :func:`particles` and :func:`transforms`, which return the traced value
when it is there and the static one otherwise (the sequential reference, the lock-step
runner, the API's single searches).
"""
from __future__ import annotations

import dataclasses
import os

from airec_jax.search import switches

BASE, DEFAULT_FACTOR = 32, 2
FACTOR_ENV = "AIREC_CAPACITY_FACTOR"
KEY_SPACE = 2 ** 31           # child keys (node * A + a) * O + z are int32


def max_simulations(domain) -> int:
    """The largest budget whose child keys fit in int32: (N + 1) * A * O < 2^31."""
    return (KEY_SPACE - 1) // (domain.num_actions * domain.num_obs) - 1
SIMS, PARTICLES = "budget_sims", "budget_particles"


def factor() -> int:
    """The bucket factor F: ``AIREC_CAPACITY_FACTOR`` (an integer >= 2), default 2."""
    text = os.environ.get(FACTOR_ENV, str(DEFAULT_FACTOR))
    if not text.isdigit() or int(text) < 2:
        from airec_jax.options import ConfigError
        raise ConfigError(f"{FACTOR_ENV} must be an integer >= 2, got {text!r}")
    return int(text)


def bucket(n: int, f: int | None = None) -> int:
    """The capacity that budget ``n`` runs in: the smallest BASE * F^k >= n."""
    f = factor() if f is None else f
    cap = BASE
    while cap < n:
        cap *= f
    return cap


def exec_config(domain, cfg):
    """The config of the executable that plays ``cfg``: its budget replaced by the
    capacities of its bucket (the exact capacity, no sharing, where the bucket's tree
    would not fit the hash key space, :func:`max_simulations`), and PGS mapped onto
    RAGE's program (:func:`airec_jax.search.switches.shared_config`)."""
    return dataclasses.replace(switches.shared_config(cfg),
                               num_simulations=sims_capacity(domain, cfg.num_simulations),
                               num_particles=bucket(cfg.particles))


def sims_capacity(domain, n: int) -> int:
    """The tree capacity that budget ``n`` of ``domain`` runs in: its bucket, or ``n``
    itself where the bucket's tree would not fit the hash key space."""
    cap = bucket(n)
    return n if cap > max_simulations(domain) else cap


def shared(domain, cfg, knobs):
    """(config, knobs) of the bucket executable that plays ``cfg``'s budget: the
    :func:`exec_config` and ``knobs`` with the budget (N, P) and the planner's traced
    switches (:mod:`airec_jax.search.switches`: PGS and RAGE share one program) added."""
    import jax.numpy as jnp
    return exec_config(domain, cfg), dict(knobs, **{SIMS: jnp.int32(cfg.num_simulations),
                                                    PARTICLES: jnp.int32(cfg.particles)},
                                          **switches.knobs(cfg))


def sims(cfg, knobs):
    """The simulation budget: traced (bucket executable) or cfg's."""
    return knobs[SIMS] if SIMS in knobs else cfg.num_simulations


def particles(cfg, knobs):
    """The particle count: traced (bucket executable) or cfg's."""
    return knobs[PARTICLES] if PARTICLES in knobs else cfg.particles


def transforms(cfg, knobs):
    """The local-move top-up K = max(1, P // 16) (:func:`airec_jax.config.transforms_for`,
    of the traced P when it is there)."""
    if PARTICLES in knobs:
        from airec_jax.config import transforms_for
        return transforms_for(knobs[PARTICLES])
    return cfg.num_transforms

