"""Sweep configs: parsing and validation, from a TOML file or a preset to the cells.

A sweep config (TOML file or preset, see ``presets.py``) is validated completely before
anything runs: :func:`parse_config` checks every key against the schema and every value
against the option table of :mod:`airec_jax.options`, :func:`cap_config` applies the
command line's overrides, :func:`config_cells` expands the grid and
:func:`validate_cells` resolves each cell's planner as ``run_cell`` will.
:func:`prepare` does all four.
"""
from __future__ import annotations

import json
import os
from typing import Iterable, Optional

from airec_jax.options import (OPTION_NAMES, OPTIONS, PLANNERS, ROLLOUTS, ConfigError,
                               int_problem)
from airec_jax.experiments.sweep_cells import Cell, order_cells

TOP_KEYS = ("out", "seed", "episodes", "chunk_episodes", "problem")
MAX_CHUNK_EPISODES = 2 ** 31 - 1
PROBLEM_KEYS = ("domain", "settings", "planners", "sims", "options", "particles", "rollout")


def uses_rollout(planner: str, options: dict) -> bool:
    """Whether a cell's planner rolls out with the ``rollout`` option's policy: pomcp,
    or pgs / rage with ``pgs_rollout = false``; random has no rollouts, and pgs / rage
    roll out with PGS."""
    if planner == "pomcp":
        return True
    return planner in ("pgs", "rage") and options.get("pgs_rollout") is False


def load_config(path: str) -> dict:
    """Read and validate a TOML sweep config; returns the normalised config dict."""
    import tomllib
    try:
        with open(path, "rb") as f:
            raw = tomllib.loads(f.read().decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path!r} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path!r} is a folder; give a TOML file") from None
    except OSError as e:
        raise ConfigError(f"config file {path!r}: cannot read it ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start}); a config is a "
                          f"TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {' '.join(str(e).split())}") from None
    return parse_config(raw, source=path)


def _list_of(value, where, kind, check, err):
    """A non-empty list (a bare value counts as a list of one) of values passing check."""
    items = value if isinstance(value, list) else [value]
    if not items:
        err(f"empty grid: {where} must be a non-empty list of {kind}")
    for v in items:
        check(v)
    out = []
    for v in items:  # de-duplicate, keep order
        if v not in out:
            out.append(v)
    return out


def parse_config(raw: dict, source: str = "config") -> dict:
    """Strictly validate a raw config dict (TOML or preset); normalised copy or ConfigError.

    Every message is one line naming the offending key and the allowed values.
    """
    from airec_jax.model import registry

    def err(msg):
        raise ConfigError(f"{source}: {msg}")

    def check(name, value, where):
        """``value`` if valid for option ``name``, else a one-line error naming where."""
        problem = OPTIONS[name].problem(value, where)
        if problem:
            err(problem)
        return value

    if not isinstance(raw, dict):
        err("the config must be a table")
    for k in raw:
        if k not in TOP_KEYS:
            err(f"unknown key {k!r}; allowed: {', '.join(TOP_KEYS)}")
    out = raw.get("out")
    if out is not None and (not isinstance(out, str) or not out):
        err(f"out must be a non-empty string (a folder), got {out!r}")
    seed = check("seed", raw.get("seed", OPTIONS["seed"].default), "seed")
    episodes = check("episodes", raw.get("episodes", OPTIONS["episodes"].default),
                     "episodes")
    chunk = raw.get("chunk_episodes")
    if chunk is not None:
        problem = int_problem("chunk_episodes", chunk, 1, MAX_CHUNK_EPISODES)
        if problem:
            err(problem + " (episodes per cell per chunk; leave it out to size chunks "
                          "from the measured time per episode)")
    problems = raw.get("problem")
    if problems is None:
        err("empty grid: no [[problem]] tables; add at least one with domain, planners, sims")
    if isinstance(problems, dict):
        problems = [problems]
    if not isinstance(problems, list) or not problems:
        err("empty grid: 'problem' must be a non-empty array of tables ([[problem]])")

    domains = registry.domain_names()
    norm = []
    for i, p in enumerate(problems):
        where = f"problem[{i}]"
        if not isinstance(p, dict):
            err(f"{where} must be a table with keys {', '.join(PROBLEM_KEYS)}")
        for k in p:
            if k not in PROBLEM_KEYS:
                err(f"{where}: unknown key {k!r}; allowed: {', '.join(PROBLEM_KEYS)}")
        for k in ("domain", "planners", "sims"):
            if k not in p:
                err(f"{where}: missing key {k!r}")
        dom = p["domain"]
        if not (dom in domains or registry.is_user_ref(dom)):
            err(f"{where}.domain: unknown domain {dom!r}; allowed: {', '.join(domains)} "
                "or package.module:ClassName")
        try:        # a user domain: imported and checked (check_domain) here
            allowed_settings = registry.setting_names(dom)
        except ValueError as e:
            err(f"{where}.domain: {e}")

        def check_setting(s, where=where, dom=dom, allowed=allowed_settings):
            if s not in allowed:
                err(f"{where}.settings: unknown setting {s!r} for domain {dom!r}; "
                    f"allowed: {', '.join(allowed)}")

        settings = _list_of(p.get("settings", [registry.default_setting(dom)]),
                            f"{where}.settings",
                            f"settings ({', '.join(allowed_settings)})", check_setting, err)
        planners = _list_of(p["planners"], f"{where}.planners",
                            f"planners ({', '.join(PLANNERS)})",
                            lambda v: check("planner", v, f"{where}.planners: every planner"),
                            err)
        sims = _list_of(p["sims"], f"{where}.sims", "positive integer budgets",
                        lambda v: check("sims", v, f"{where}.sims: every budget"), err)
        particles = check("particles", p.get("particles"), f"{where}.particles")
        options = p.get("options", {})
        if not isinstance(options, dict):
            err(f"{where}.options must be a table, e.g. options = {{ alpha = 10.0 }}")
        if "rollout" in options:
            err(f"{where}.options: set the rollout policy with the problem's own key "
                f"(rollout = [\"uniform\", \"preferred\"]), not in options")
        rollouts = _list_of(p.get("rollout", ["uniform"]), f"{where}.rollout",
                            f"rollout policies ({', '.join(ROLLOUTS)})",
                            lambda v: check("rollout", v, f"{where}.rollout: every policy"),
                            err)
        opts = {}
        for k, v in options.items():
            if k not in OPTION_NAMES:
                err(f"{where}.options: unknown option {k!r}; allowed: {', '.join(OPTION_NAMES)}")
            check(k, v, f"{where}.options.{k}")
            # traced knobs are floats in the cell's identity (10 and 10.0 are one cell)
            opts[k] = float(v) if OPTIONS[k].role == "traced" else v
        entry = {"domain": dom, "settings": settings, "planners": planners,
                 "sims": sorted(sims), "options": dict(sorted(opts.items()))}
        if particles is not None:
            entry["particles"] = particles
        if rollouts != ["uniform"]:     # the default stays out: old configs hash the same
            entry["rollout"] = rollouts
        norm.append(entry)
    cfg = {"seed": seed, "episodes": episodes, "problem": norm}
    if chunk is not None:
        cfg["chunk_episodes"] = chunk
    if out is not None:
        cfg["out"] = out
    return cfg


def cap_config(config: dict, max_sims: Optional[int] = None,
               episodes: Optional[int] = None, seed: Optional[int] = None,
               source: str = "config", chunk_episodes: Optional[int] = None) -> dict:
    """Command-line overrides: drop budgets above ``max_sims``, replace episodes, seed
    and chunk_episodes."""
    cfg = json.loads(json.dumps(config))
    if chunk_episodes is not None:
        problem = int_problem("chunk_episodes", chunk_episodes, 1, MAX_CHUNK_EPISODES)
        if problem:
            raise ConfigError(problem)
        cfg["chunk_episodes"] = chunk_episodes
    # The overrides get the config's own checks (the option table's ranges), so that
    # prepare(config, episodes=2**40) is refused like `episodes = 2**40` in the file.
    if episodes is not None:
        cfg["episodes"] = OPTIONS["episodes"].check(episodes)
    if seed is not None:
        cfg["seed"] = OPTIONS["seed"].check(seed)
    if max_sims is not None:
        kept = []
        for p in cfg["problem"]:
            p["sims"] = [s for s in p["sims"] if s <= max_sims]
            if p["sims"]:
                kept.append(p)
        if not kept:
            raise ConfigError(f"{source}: empty grid: no budget is <= --max-sims {max_sims}")
        cfg["problem"] = kept
    return cfg


def config_cells(config: dict, source: str = "config") -> list:
    """The cells of a normalised config, cheapest first; ConfigError on clashing cells."""
    cells = {}
    for i, p in enumerate(config["problem"]):
        for setting in p["settings"]:
            for planner, rollout in _planner_rollouts(p):
                opts = dict(p.get("options", {}))
                if rollout != "uniform":        # named in the cell: -<rollout> suffix
                    opts["rollout"] = rollout
                for sims in p["sims"]:
                    c = Cell(p["domain"], setting, planner, sims, config["episodes"],
                             config["seed"], p.get("particles"), tuple(sorted(opts.items())))
                    old = cells.get(c.name)
                    if old is not None and old != c:
                        raise ConfigError(
                            f"{source}: problem[{i}]: cell {c.name} appears twice with "
                            f"different options/particles; split it into another sweep "
                            f"(out = ...)")
                    cells[c.name] = c
    if not cells:
        raise ConfigError(f"{source}: empty grid")
    return order_cells(cells.values())


def _planner_rollouts(p: dict) -> list:
    """(planner, rollout) pairs of a normalised problem: each planner with every listed
    rollout policy where it uses one (:func:`uses_rollout`), else once, uniform."""
    pairs = []
    for planner in p["planners"]:
        for rollout in (p.get("rollout", ["uniform"])
                        if uses_rollout(planner, p.get("options", {})) else ["uniform"]):
            if (planner, rollout) not in pairs:
                pairs.append((planner, rollout))
    return pairs


def validate_cells(cells: Iterable[Cell], source: str = "config") -> None:
    """Resolve every cell's planner config and knobs without running anything, and
    preflight it (:mod:`airec_jax.play.preflight`: index limits and peak memory)."""
    from airec_jax.play import preflight
    from airec_jax.play.runner import build
    seen = set()
    for c in cells:
        key = (c.domain, c.setting, c.planner, c.sims, c.particles, c.options, c.episodes)
        if key in seen:
            continue
        seen.add(key)
        try:
            spec, cfg, _ = build(c.domain, c.setting, c.planner, c.sims, c.particles,
                                 **dict(c.options))
            preflight.check_spec(spec, cfg, c.episodes, what="the cell")
        except ConfigError as e:
            raise ConfigError(f"{source}: cell {c.name}: {e}") from None
        except TypeError as e:  # defensive: a wrongly typed option
            raise ConfigError(f"{source}: cell {c.name}: bad option: {e}") from None


def prepare(config, max_sims: Optional[int] = None, episodes: Optional[int] = None,
            seed: Optional[int] = None, source: Optional[str] = None,
            chunk_episodes: Optional[int] = None):
    """(cells, normalised config) from a TOML path or a raw config dict, fully validated."""
    if isinstance(config, (str, os.PathLike)):
        source = source or str(config)
        cfg = load_config(str(config))
    else:
        source = source or "config"
        cfg = parse_config(config, source)
    cfg = cap_config(cfg, max_sims, episodes, seed, source, chunk_episodes)
    cells = config_cells(cfg, source)
    validate_cells(cells, source)
    return cells, cfg
