"""Run one cell (domain, setting, planner, budget) of E seeded episodes and summarise it.

``run_cell`` is what ``airec run`` and the sweeps call. Its summary carries the statistics
of DOMAINS.md C7 (standard error with the population variance) and the provenance
(jax version, device, git commit).
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import time

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax import registry, traces
from airec_jax.batch import batch_keys, compile_batch
from airec_jax.config import PlannerConfig, make_knobs
from airec_jax.options import KNOB_NAMES, OPTION_NAMES, OPTIONS, ConfigError
from airec_jax.stats import mean_se

_CACHE_READY = False


def enable_compilation_cache(path: str | None = None) -> None:
    """Turn on JAX's persistent compilation cache (compile once per budget, ever)."""
    global _CACHE_READY
    if _CACHE_READY:
        return
    path = path or os.environ.get("AIREC_JAX_CACHE",
                                  os.path.join(os.path.expanduser("~"), ".cache", "airec_jax"))
    try:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    except Exception:  # noqa: BLE001 - the cache is an optimisation only
        pass
    _CACHE_READY = True


def use_all_cpu_cores() -> None:
    """Expose each CPU core as a JAX host device (unless XLA_FLAGS already sets a count),
    so the episode batch is sharded over the cores: one XLA CPU computation runs its
    loop on one core. Must run before JAX initialises its backends; a no-op on GPU runs
    (only the CPU platform reads the flag). ``AIREC_CPU_DEVICES=N`` overrides the count."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    n = os.environ.get("AIREC_CPU_DEVICES") or str(os.cpu_count() or 1)
    if not n.isdigit() or int(n) < 1:
        raise ConfigError(f"AIREC_CPU_DEVICES must be a positive integer, got {n!r}")
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def git_commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
        commit = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout
        return commit + ("-dirty" if dirty.strip() else "")
    except Exception:  # noqa: BLE001
        return "unknown"


def device_name() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', d.platform)} x{jax.device_count()}"


def batched_params(dom, overrides, episodes):
    """The domain's parameters with ``overrides``, broadcast to a leading [episodes] axis."""
    params = dom.make_params(**overrides)
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (episodes,)), params)


def build(domain: str, setting: str | None, planner: str, sims: int, particles=None,
          **options):
    """Resolve names to (spec, PlannerConfig, knobs); ConfigError on bad input."""
    try:
        spec = registry.get(domain, setting)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    for k in options:
        if k not in OPTION_NAMES:
            raise ConfigError(f"unknown planner option {k!r}; allowed: "
                              f"{', '.join(OPTION_NAMES)}")
    knob_args = {k: options.pop(k) for k in list(options) if k in KNOB_NAMES}
    cfg = PlannerConfig(planner=planner, num_simulations=sims, num_particles=particles,
                        **options)
    if cfg.needs_relevance and not spec.domain.supports_relevance:
        raise ConfigError(f"planner {planner!r} needs PGS/IRE support, which domain "
                          f"{domain!r} does not have; use --planner pomcp")
    return spec, cfg, make_knobs(spec.domain, **knob_args)


def run_cell(domain: str, setting: str | None = None,
             planner: str = OPTIONS["planner"].default, sims: int = OPTIONS["sims"].default,
             episodes: int = OPTIONS["episodes"].default, seed: int = OPTIONS["seed"].default,
             particles=None,
             first_episode: int = 0, return_traces: bool = False, lanes=None,
             **options) -> dict:
    """Play ``episodes`` episodes (indices first_episode ..) in one batch; summary dict.

    ``lanes``: search lanes per device (default: chosen from the episode count); the
    results do not depend on it."""
    for name, value in (("episodes", episodes), ("seed", seed), ("lanes", lanes)):
        OPTIONS[name].check(value)
    spec, cfg, knobs = build(domain, setting, planner, sims, particles, **options)
    enable_compilation_cache()
    dom = spec.domain
    params = batched_params(dom, spec.params, episodes)
    keys = batch_keys(seed, np.arange(first_episode, first_episode + episodes))

    t0 = time.perf_counter()
    compiled = compile_batch(dom, cfg, keys, params, knobs, lanes=lanes)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = jax.block_until_ready(compiled(keys, params, knobs))
    wall = time.perf_counter() - t0

    disc = np.asarray(res.discounted_return, np.float64)
    undisc = np.asarray(res.undiscounted_return, np.float64)
    steps = np.asarray(res.steps)
    d_mean, d_se = mean_se(disc)
    u_mean, u_se = mean_se(undisc)
    total_sims = int(steps.sum()) * sims
    summary = {
        "domain": domain, "setting": setting or registry.DEFAULT_SETTING[domain],
        "planner": planner, "sims": sims, "episodes": episodes, "seed": seed,
        "first_episode": first_episode,
        "discounted_return_mean": d_mean, "discounted_return_se": d_se,
        "undiscounted_return_mean": u_mean, "undiscounted_return_se": u_se,
        "terminal_fraction": float(np.mean(np.asarray(res.terminal))),
        "mean_steps": float(steps.mean()),
        "belief_empty_episodes": int(np.sum(np.asarray(res.belief_empty))),
        "episode_returns": [float(x) for x in disc],
        "episode_undiscounted_returns": [float(x) for x in undisc],
        "episode_steps": [int(x) for x in steps],
        "wall_seconds": wall, "compile_seconds": compile_s,
        "sims_per_second": total_sims / wall if wall > 0 else float("nan"),
        "lanes_per_device": compiled.lanes, "devices": len(compiled.devices),
        "config": dataclasses.asdict(cfg), "rollout_burst": cfg.burst(dom),
        "knobs": {k: float(v) for k, v in knobs.items()},
        "params": {k: float(v) for k, v in dom.make_params(**spec.params).items()},
        "jax_version": jax.__version__, "device": device_name(), "git_commit": git_commit(),
    }
    summary["intentions"] = traces.intention_summary(dom, res)
    if return_traces:
        summary["traces"] = traces.episode_traces(dom, res)
    return summary
