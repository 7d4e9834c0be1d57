"""Run one cell (domain, setting, planner, budget) of E seeded episodes and summarise it.

:func:`evaluate` plays the episodes and returns an :class:`Evaluation` (numpy arrays per
episode); ``run_cell``, what ``airec run`` and the sweeps call, is ``evaluate(...)
.summary()``, so the public API (:mod:`airec_jax.api`) and the command line share one
code path. The summary carries the statistics of docs/models.md#search-and-statistics (standard error with the
population variance) and the provenance (jax version, device, git commit).
"""
from __future__ import annotations

import dataclasses
import os
import shlex
import subprocess
import sys
import time
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.model import registry
from airec_jax.play import preflight, traces
from airec_jax.xla import xla_flags
from airec_jax.play.batch import batch_keys, compile_batch
from airec_jax.config import PlannerConfig, make_knobs
from airec_jax.options import (KNOB_NAMES, MAX_EPISODE_INDEX, OPTION_NAMES, OPTIONS,
                               ConfigError, check_int)
from airec_jax.stats import mean_se

_CACHE_READY = False


def enable_compilation_cache(path: str | None = None) -> None:
    """Turn on JAX's persistent compilation cache (compile once per capacity bucket, ever)."""
    global _CACHE_READY
    if _CACHE_READY:
        return
    from airec_jax.xla import cpu_rng
    cpu_rng.apply()                     # before the first planner compiles
    path = path or os.environ.get("AIREC_JAX_CACHE",
                                  os.path.join(os.path.expanduser("~"), ".cache", "airec_jax"))
    try:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    except Exception:  # noqa: BLE001 - the cache is an optimisation only
        pass
    _CACHE_READY = True


def usable_cpu_cores() -> int:
    """The CPU cores this process may run on: its affinity set (``taskset``, a batch
    scheduler's cgroup), not the machine's count, where the platform says."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def use_all_cpu_cores() -> None:
    """Expose each usable CPU core (:func:`usable_cpu_cores`) as a JAX host device (unless
    XLA_FLAGS already sets a count), so the episode batch is sharded over the cores: one
    XLA CPU computation runs its loop on one core. A job given 4 cores of a 64-core node
    gets 4 devices, not 64 that share 4 cores (and compile a larger program). Must run
    before JAX initialises its backends; a no-op on GPU runs (only the CPU platform reads
    the flag). ``AIREC_CPU_DEVICES=N`` overrides the count."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    n = os.environ.get("AIREC_CPU_DEVICES") or str(usable_cpu_cores())
    if not n.isdigit() or int(n) < 1:
        raise ConfigError(f"AIREC_CPU_DEVICES must be a positive integer, got {n!r}")
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def git_commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
        commit = out.stdout.strip() or "unknown"
        # Changes under results/ are outputs, not the code that made them: a sweep that
        # writes its cells into a tracked results folder must not mark its own later
        # cells "-dirty".
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                "--", ":/", ":(top,exclude)results"],
                               cwd=here, capture_output=True, text=True, timeout=5).stdout
        return commit + ("-dirty" if dirty.strip() else "")
    except Exception:  # noqa: BLE001
        return "unknown"


def device_name() -> str:
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', d.platform)} x{jax.device_count()}"


def environment() -> dict:
    """Where a record was made (the keys every cell record, benchmark record and sweep
    provenance carries): JAX version, the small-loop flag, device and code commit."""
    return {"jax_version": jax.__version__, "xla_loops": xla_flags.describe(),
            "device": device_name(), "git_commit": git_commit()}


def batched_params(dom, overrides, episodes):
    """The domain's parameters with ``overrides``, broadcast to a leading [episodes] axis."""
    params = dom.make_params(**overrides)
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (episodes,)), params)


def build(domain, setting: str | None, planner: str, sims: int, particles=None,
          **options):
    """Resolve names to (spec, PlannerConfig, knobs); ConfigError on bad input.

    ``domain``: a registered name, ``"package.module:ClassName"`` or a Domain instance
    (see :func:`airec_jax.model.registry.resolve`)."""
    try:
        spec = registry.get(domain, setting)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    for name, value in (("planner", planner), ("sims", sims), ("particles", particles)):
        OPTIONS[name].check(value)          # named as the caller wrote them
    for k in options:
        if k not in OPTION_NAMES:
            raise ConfigError(f"unknown planner option {k!r}; allowed: "
                              f"{', '.join(OPTION_NAMES)}")
    knob_args = {k: options.pop(k) for k in list(options) if k in KNOB_NAMES}
    if planner == "random" and options.get("belief_update") is None:
        # No search, so no depth-1 particles: the random baseline's belief update is the
        # rejection update (the tree update's rule without a tree: old particles stepped
        # with the real action, kept where they reproduce the real observation), plus the
        # same local moves. The record's config says so.
        options["belief_update"] = "rejection"
    cfg = PlannerConfig(planner=planner, num_simulations=sims, num_particles=particles,
                        **options)
    if cfg.needs_relevance and not spec.domain.supports_relevance:
        raise ConfigError(f"planner {planner!r} needs PGS/IRE support, which domain "
                          f"{registry.display_name(domain)!r} does not have (its "
                          "supports_relevance is False); use --planner pomcp")
    return spec, cfg, make_knobs(spec.domain, **knob_args)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The result of :func:`evaluate`: E seeded episodes of one configuration.

    Per episode (numpy arrays, [E]): episode_returns (discounted, float64 from the
    float32 run), episode_undiscounted_returns, episode_steps (int), terminal (bool),
    belief_empty (bool: the belief emptied and the rollout policy played on). Traces
    ([E, T], -1 / 0 after the end): actions, observations, rewards, activity.
    ``summary()`` is the dict ``airec run --json`` writes."""
    domain: str
    setting: str
    planner: str
    sims: int
    episodes: int
    seed: int
    first_episode: int
    episode_returns: np.ndarray
    episode_undiscounted_returns: np.ndarray
    episode_steps: np.ndarray
    terminal: np.ndarray
    belief_empty: np.ndarray
    wall_seconds: float
    compile_seconds: float
    lanes_per_device: int
    devices: int
    config: Any
    rollout_burst: int
    knobs: dict
    params: dict
    records: dict = dataclasses.field(repr=False)   # every EpisodeResult field, numpy
    model: Any = dataclasses.field(repr=False, default=None)   # the Domain instance
    # Cells played in one batch (evaluate_cells): how many, and all their episodes.
    # wall_seconds and compile_seconds are then the batch's; sims_per_second its rate.
    batch_cells: int = 1
    batch_sims: Optional[int] = None        # simulations of the whole batch (None: this)
    batch_episodes: Optional[int] = None    # episodes of the whole batch (None: this)
    # Process CPU seconds of the play (the batch's, like wall_seconds); None: not measured.
    cpu_seconds: Optional[float] = None

    # The padded per-step traces ([E, T], -1 / 0 after the end), read from the records.
    actions = property(lambda self: self.records["actions"])
    observations = property(lambda self: self.records["observations"])
    rewards = property(lambda self: self.records["rewards"])
    activity = property(lambda self: self.records["activity"])

    @property
    def intentions(self) -> dict:
        """The cell's intention metrics per variable (accuracy, log-loss, Brier, lead
        time: :mod:`airec_jax.model.intentions`); {} for a domain without intention hooks."""
        return traces.summary_from_columns(self.intention_columns)

    @property
    def intention_columns(self) -> dict:
        """Each episode's intention metrics, {variable: {metric: [per episode]}} (None
        for NaN): the cell file's ``episode_intentions``, from which merged parts
        recompute ``intentions`` exactly."""
        return traces.intention_columns(self.model, self.records)

    def traces(self) -> list:
        """Per-episode traces, each its own length (:mod:`airec_jax.play.traces`)."""
        return traces.episode_traces(self.model, self.records)

    def summary(self, traces: bool = False) -> dict:
        """The ``airec run --json`` record (returns with standard errors, per-episode
        lists, timings and provenance); ``traces=True`` adds the per-step traces."""
        from airec_jax.play.traces import cell_statistics
        columns = self.intention_columns
        arrays = {
            "episode_returns": [float(x) for x in self.episode_returns],
            "episode_undiscounted_returns": [float(x) for x in
                                             self.episode_undiscounted_returns],
            "episode_steps": [int(x) for x in self.episode_steps],
            "episode_terminal": [bool(x) for x in self.terminal],
            "episode_belief_empty": [bool(x) for x in self.belief_empty],
            "episode_intentions": columns,
        }
        total_sims = int(self.episode_steps.sum()) * self.sims if self.batch_sims is None \
            else self.batch_sims
        if not self.config.searches:
            total_sims = 0                  # the random baseline simulates nothing
        wall = self.wall_seconds
        summary = {
            "domain": self.domain, "setting": self.setting,
            "planner": self.planner, "sims": self.sims, "episodes": self.episodes,
            "seed": self.seed, "first_episode": self.first_episode,
            **cell_statistics(arrays),
            **arrays,
            "wall_seconds": wall, "cpu_seconds": self.cpu_seconds,
            "compile_seconds": self.compile_seconds,
            "sims_per_second": total_sims / wall if wall > 0 else float("nan"),
            "lanes_per_device": self.lanes_per_device, "devices": self.devices,
            "batch_cells": self.batch_cells,
            "batch_episodes": self.episodes if self.batch_episodes is None
            else self.batch_episodes,
            "config": dataclasses.asdict(self.config), "rollout_burst": self.rollout_burst,
            "knobs": dict(self.knobs), "params": dict(self.params),
            **environment(),
            "command": shlex.join(sys.argv),   # the process that made the record
        }
        if traces:
            summary["traces"] = self.traces()
        return summary


def evaluate(domain, setting: str | None = None,
             planner: str = OPTIONS["planner"].default, sims: int = OPTIONS["sims"].default,
             episodes: int = OPTIONS["episodes"].default, seed: int = OPTIONS["seed"].default,
             particles=None, first_episode: int = 0, lanes=None,
             log: Optional[Callable[[str], None]] = None, **options) -> Evaluation:
    """Play ``episodes`` seeded episodes (indices first_episode ..) in one batch.

    ``domain``: a registered name, ``"package.module:ClassName"`` or a Domain instance;
    ``setting`` as in ``airec run``; ``options``: the planner options of the table in
    :mod:`airec_jax.options` (``alpha=``, ``belief_update=``, ...). ``lanes``: search
    lanes per device (the results do not depend on it). ``log``: called with one line
    before compiling. ConfigError (a ValueError) naming the argument on bad input."""
    _check_log(log)
    setting_name = _setting_name(domain, setting)
    spec, cfg, knobs, keys, params = _prepare(domain, setting, planner, sims, episodes, seed,
                                              particles, first_episode, lanes, options)
    if log is not None:
        log("compiling (first run of this configuration only)")
    res, (wall, cpu), compile_s, compiled = _play(spec.domain, cfg, keys, params, knobs,
                                                  lanes)
    return _evaluation(domain, setting_name, planner, sims, episodes, seed, first_episode,
                       spec, cfg, knobs, res, wall, compile_s, compiled, cpu_seconds=cpu)


def _play(dom, cfg, keys, params, knobs, lanes):
    """Compile (or reuse) the batch's executable and play it: (result, (run wall
    seconds, run CPU seconds), compile seconds, the CompiledBatch). The CPU seconds are
    the process's (every thread's) during the play: unlike wall time they do not grow
    when other processes share the core, which is what benchmarks on a busy machine
    compare (scripts/peer_cpp.py --clock cpu)."""
    t0 = time.perf_counter()
    compiled = compile_batch(dom, cfg, keys, params, knobs, lanes=lanes)
    compile_s = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    res = jax.block_until_ready(compiled(keys, params, knobs))
    return (res, (time.perf_counter() - t0, time.process_time() - c0), compile_s,
            compiled)


def _evaluation(domain, setting_name, planner, sims, episodes, seed, first_episode, spec,
                cfg, knobs, res, wall, compile_s, compiled, batch_cells=1, batch_sims=None,
                batch_episodes=None, cpu_seconds=None):
    dom = spec.domain
    return Evaluation(
        domain=registry.display_name(domain), setting=setting_name, planner=planner,
        sims=sims, episodes=episodes, seed=seed, first_episode=first_episode,
        episode_returns=np.asarray(res.discounted_return, np.float64),
        episode_undiscounted_returns=np.asarray(res.undiscounted_return, np.float64),
        episode_steps=np.asarray(res.steps),
        terminal=np.asarray(res.terminal),
        belief_empty=np.asarray(res.belief_empty).astype(bool),
        wall_seconds=wall, compile_seconds=compile_s,
        lanes_per_device=compiled.lanes, devices=len(compiled.devices),
        config=cfg, rollout_burst=cfg.burst(dom),
        knobs={k: float(v) for k, v in knobs.items()},
        params={k: float(v) for k, v in dom.make_params(**spec.params).items()},
        records={k: np.asarray(v) for k, v in res.items()}, model=dom,
        batch_cells=batch_cells, batch_sims=batch_sims, batch_episodes=batch_episodes,
        cpu_seconds=cpu_seconds)


def batch_signature(domain, setting: str | None = None,
                    planner: str = OPTIONS["planner"].default,
                    sims: int = OPTIONS["sims"].default, particles=None, **options):
    """What cells must share to play in one batch (:func:`evaluate_cells`): the domain
    instance, the planner config (budget included) and the knob values. Settings (which
    are domain parameters), seeds and episode ranges may differ: every episode depends
    only on its own key and parameters. Episodes, seed and first_episode are ignored
    here. ConfigError on bad input, like ``evaluate``."""
    for k in ("episodes", "seed", "first_episode", "lanes"):
        options.pop(k, None)
    return _signature(*build(domain, setting, planner, sims, particles, **options))


def _signature(spec, cfg, knobs):
    return (spec.domain, cfg, tuple(sorted((k, float(v)) for k, v in knobs.items())))


def evaluate_cells(requests: list, lanes=None,
                   log: Optional[Callable[[str], None]] = None) -> list:
    """Play several cells as one batch of episodes; one :class:`Evaluation` per request,
    in order, each bit-identical to ``evaluate(**request)`` alone.

    ``requests``: dicts of :func:`evaluate` keyword arguments (domain, setting, planner,
    sims, episodes, seed, particles, first_episode, planner options) whose
    :func:`batch_signature` is equal: e.g. the settings of one domain, or several
    seeds, at one planner and budget. The batch is their episodes side by side, each
    with its own key (``fold_in(PRNGKey(seed), i)``) and its cell's parameters, so it
    compiles once for the total episode count and its lanes stay busy across cells."""
    # A string or a dict is iterable too: without this check evaluate_cells('tiger')
    # fails deep inside with a message about dict() that names nothing of ours.
    if isinstance(requests, (str, bytes, dict)) or not hasattr(requests, "__iter__"):
        raise TypeError(f"requests must be a list of dicts of evaluate's keyword "
                        f"arguments, got {type(requests).__name__}")
    requests = list(requests)
    if not requests:
        raise ConfigError("evaluate_cells needs at least one request")
    for i, r in enumerate(requests):
        if not isinstance(r, dict):
            raise TypeError(f"requests[{i}] must be a dict of evaluate's keyword "
                            f"arguments, got {type(r).__name__}")
    _check_log(log)
    parts = []
    for r in requests:
        r = dict(r)
        args = [r.pop(k, OPTIONS[k].default if k in OPTIONS else None)
                for k in ("domain", "setting", "planner", "sims", "episodes", "seed",
                          "particles")]
        first = r.pop("first_episode", 0)
        parts.append((args, first, _prepare(*args, first, lanes, r)))
    sigs = [_signature(*p[:3]) for _, _, p in parts]
    if any(sig != sigs[0] for sig in sigs[1:]):
        raise ConfigError("evaluate_cells: the requests differ in more than setting, seed "
                          "and episodes (domain, planner, budget and options must be "
                          "equal); run them separately")
    spec0, cfg, knobs = parts[0][2][:3]
    total = sum(args[4] for args, _, _ in parts)
    preflight.check_spec(spec0, cfg, total, lanes, what="this batch of cells")
    keys = jnp.concatenate([p[3] for _, _, p in parts])
    params = jax.tree.map(lambda *x: jnp.concatenate(x), *[p[4] for _, _, p in parts])
    if log is not None:
        log(f"compiling (first run of this configuration only) for {len(parts)} cells, "
            f"{total} episodes")
    res, (wall, cpu), compile_s, compiled = _play(spec0.domain, cfg, keys, params, knobs,
                                                  lanes)
    batch_sims = int(np.asarray(res.steps).sum()) * int(parts[0][0][3])
    out, start = [], 0
    for args, first, (spec, _, _, _, _) in parts:
        n = args[4]
        piece = jax.tree.map(lambda x: x[start:start + n], res)
        start += n
        domain, setting, planner, sims, episodes, seed, _ = args
        out.append(_evaluation(domain, _setting_name(domain, setting), planner, sims,
                               episodes, seed, first, spec,
                               cfg, knobs, piece, wall, compile_s, compiled,
                               batch_cells=len(parts), batch_sims=batch_sims,
                               batch_episodes=total, cpu_seconds=cpu))
    return out


def _check_log(log):
    if log is not None and not callable(log):
        raise TypeError(f"log must be a callable taking one line of text (e.g. print), "
                        f"got {type(log).__name__}")


def check_episode_range(first_episode, episodes) -> None:
    """ConfigError unless episodes first_episode .. first_episode + episodes - 1 all have
    their own key: indices are folded into the key as uint32, so i and i + 2^32 would be
    the same episode (``episodes`` is checked by the option table first)."""
    check_int("first_episode", first_episode, minimum=0, maximum=MAX_EPISODE_INDEX)
    if first_episode + episodes - 1 > MAX_EPISODE_INDEX:
        raise ConfigError(f"first_episode + episodes must be at most 2^32 (episode "
                          f"indices are uint32: i and i + 2^32 would be one episode), got "
                          f"{first_episode} + {episodes}")


def _prepare(domain, setting, planner, sims, episodes, seed, particles, first_episode,
             lanes, options):
    """Validate and preflight a run; (spec, cfg, knobs, keys, params) of its batch."""
    for name, value in (("episodes", episodes), ("seed", seed), ("lanes", lanes)):
        OPTIONS[name].check(value)
    check_episode_range(first_episode, episodes)
    spec, cfg, knobs = build(domain, setting, planner, sims, particles, **options)
    preflight.check_spec(spec, cfg, episodes, lanes)   # limits and memory, before work
    enable_compilation_cache()
    params = batched_params(spec.domain, spec.params, episodes)
    keys = batch_keys(seed, np.arange(first_episode, first_episode + episodes))
    return spec, cfg, knobs, keys, params


def compile_cell(domain, setting: str | None = None,
                 planner: str = OPTIONS["planner"].default,
                 sims: int = OPTIONS["sims"].default,
                 episodes: int = OPTIONS["episodes"].default,
                 seed: int = OPTIONS["seed"].default, particles=None, first_episode: int = 0,
                 lanes=None, **options) -> dict:
    """Compile the executable ``evaluate`` would run, without playing: {"seconds",
    "reused"} (reused: this process had compiled it already, for another cell of the
    same capacity bucket; what ``airec sweep --compile-only`` reports)."""
    spec, cfg, knobs, keys, params = _prepare(domain, setting, planner, sims, episodes, seed,
                                              particles, first_episode, lanes, options)
    t0 = time.perf_counter()
    compiled = compile_batch(spec.domain, cfg, keys, params, knobs, lanes=lanes)
    return {"seconds": time.perf_counter() - t0, "reused": compiled.reused}


def executable_key(domain, setting: str | None = None,
                   planner: str = OPTIONS["planner"].default,
                   sims: int = OPTIONS["sims"].default,
                   episodes: int = OPTIONS["episodes"].default, seed=None, particles=None,
                   first_episode: int = 0, lanes=None, **options):
    """What decides a cell's executable (cells with equal keys share one): the domain
    instance, the bucket config, the episode count and the lanes. No compile."""
    from airec_jax.search import capacity
    spec, cfg, _ = build(domain, setting, planner, sims, particles, **options)
    return (spec.domain, capacity.exec_config(spec.domain, cfg), episodes, lanes)


def _setting_name(domain, setting):
    try:
        return registry.resolve(domain, setting)[0]
    except ValueError as e:
        raise ConfigError(str(e)) from None


def run_cell(domain, setting: str | None = None,
             planner: str = OPTIONS["planner"].default, sims: int = OPTIONS["sims"].default,
             episodes: int = OPTIONS["episodes"].default, seed: int = OPTIONS["seed"].default,
             particles=None,
             first_episode: int = 0, return_traces: bool = False, lanes=None,
             log: Optional[Callable[[str], None]] = None, **options) -> dict:
    """Play ``episodes`` episodes (indices first_episode ..) in one batch; summary dict:
    ``evaluate(...).summary()``.

    ``lanes``: search lanes per device (default: chosen from the episode count); the
    results do not depend on it."""
    return evaluate(domain, setting, planner, sims, episodes, seed, particles=particles,
                    first_episode=first_episode, lanes=lanes, log=log,
                    **options).summary(traces=return_traces)


def check_run(domain: str, setting, planner: str, sims: int, episodes: int,
              particles=None, lanes=None, traces: bool = False, what: str = "this cell",
              **options) -> dict:
    """Resolve a run as ``run_cell`` will (ConfigError on bad input), then
    preflight.check_spec it: what ``airec run`` and ``airec bench`` call before any work."""
    spec, cfg, _ = build(domain, setting, planner, sims, particles, **options)
    return preflight.check_spec(spec, cfg, episodes, lanes, traces, what)
