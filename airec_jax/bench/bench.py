"""Throughput benchmarks: the functions behind ``airec bench`` (:mod:`airec_jax.cli.bench_cli`)
and scripts/benchmark.py.

Two measurements, compile time always excluded from the rates:
  * episodes: a batch of E full episodes (search + real steps + belief updates);
    simulations/s = (real steps taken x sims) / wall time.
  * search: one search per episode of the batch from the initial belief, at growing
    budgets, to show that the time per simulation stays flat (no per-simulation work that
    grows with the tree).
"""
from __future__ import annotations

import resource
import shlex
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.play import belief as belief_lib
from airec_jax.search import lane_search, relevance
from airec_jax.xla import xla_options
from airec_jax.play.batch import batch_keys, compile_batch
from airec_jax.play.lockstep import run_batch_lockstep
from airec_jax.play.runner import batched_params, build, enable_compilation_cache, environment


def peak_memory_mb() -> float:
    """Peak device memory where the backend reports it, else the process's peak RSS."""
    try:
        stats = jax.devices()[0].memory_stats() or {}
        if "peak_bytes_in_use" in stats:
            return stats["peak_bytes_in_use"] / 2 ** 20
    except Exception:  # noqa: BLE001
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_episodes(domain, setting=None, planner="pomcp", sims=1024, episodes=100, seed=0,
                   repeats=1, lanes=None, lockstep=False, **options) -> dict:
    """Full episodes; ``lockstep=True`` times the lock-step baseline runner instead."""
    enable_compilation_cache()
    spec, cfg, knobs = build(domain, setting, planner, sims, None, **options)
    dom = spec.domain
    params = batched_params(dom, spec.params, episodes)
    keys = batch_keys(seed, np.arange(episodes))
    t0 = time.perf_counter()
    if lockstep:
        compiled = run_batch_lockstep.lower(dom, cfg, keys, params, knobs).compile()
        lanes_used, devices = episodes, 1
    else:
        compiled = compile_batch(dom, cfg, keys, params, knobs, lanes=lanes)
        lanes_used, devices = compiled.lanes, len(compiled.devices)
    compile_s = time.perf_counter() - t0
    best = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = jax.block_until_ready(compiled(keys, params, knobs))
        wall = time.perf_counter() - t0
        best = wall if best is None else min(best, wall)
    steps = int(np.asarray(res.steps).sum())
    return {
        "mode": "episodes", "domain": domain, "setting": setting, "planner": planner,
        "sims": sims, "episodes": episodes, "seed": seed, "real_steps": steps,
        "runner": "lockstep" if lockstep else "stream", "lanes_per_device": lanes_used,
        "rollout_burst": cfg.burst(dom),
        "devices": devices,
        "repeats": repeats, "wall_seconds": best, "compile_seconds": compile_s,
        "sims_per_second": steps * sims / best if cfg.searches else 0.0,  # random: none
        "episodes_per_second": episodes / best,
        "peak_memory_mb": peak_memory_mb(), **environment(),
        "command": shlex.join(sys.argv),    # the process that made the record
    }


def bench_search(domain, setting=None, planner="pomcp", sims=1024, episodes=1, seed=0,
                 min_seconds=2.0, **options) -> dict:
    """One search per lane from the initial belief: seconds per simulation (the fastest
    of as many runs as fit in ``min_seconds``)."""
    enable_compilation_cache()
    spec, cfg, knobs = build(domain, setting, planner, sims, None, **options)
    if not cfg.searches:
        from airec_jax.options import ConfigError
        raise ConfigError(f"planner {planner!r} has no search to time; use --mode "
                          "episodes")
    dom = spec.domain
    p1 = dom.make_params(**spec.params)
    params = batched_params(dom, spec.params, episodes)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    bel, cnt = jax.vmap(lambda k: belief_lib.initial_belief(dom, cfg, k, p1))(keys)
    table = jax.vmap(lambda _: relevance.empty_table(dom))(jnp.arange(episodes))
    active = jnp.ones((episodes,), bool)

    def run(k, b, c, t):
        out = lane_search.search_lanes(dom, cfg, knobs, params, k, b, c, t, active)
        # Every tree step of a simulation visits one node, so the visit total over all
        # nodes / N is the mean number of tree steps per simulation.
        return out.tree.node_visits[:, 0], out.tree.num_nodes, out.tree.node_visits.sum()

    t0 = time.perf_counter()
    compiled = xla_options.jit(run).lower(keys, bel, cnt, table).compile()
    compile_s = time.perf_counter() - t0
    # A 1024-sim search takes tens of ms, where one timing is mostly noise: repeat it
    # for at least ``min_seconds`` and keep the fastest run.
    wall, spent, runs = None, 0.0, 0
    while runs < 1 or spent < min_seconds:
        t0 = time.perf_counter()
        visits, nodes, tree_steps = jax.block_until_ready(compiled(keys, bel, cnt, table))
        dt = time.perf_counter() - t0
        wall, spent, runs = dt if wall is None else min(wall, dt), spent + dt, runs + 1
    assert int(visits.min()) == sims
    return {
        "mode": "search", "domain": domain, "setting": setting, "planner": planner,
        "sims": sims, "episodes": episodes, "wall_seconds": wall,
        "compile_seconds": compile_s, "timed_runs": runs,
        "seconds_per_simulation": wall / (sims * episodes),
        "sims_per_second": sims * episodes / wall, "max_nodes": int(nodes.max()),
        "tree_steps_per_simulation": float(tree_steps) / (sims * episodes),
        "peak_memory_mb": peak_memory_mb(), **environment(),
        "command": shlex.join(sys.argv),    # the process that made the record
    }

