"""Sweeps: a grid of cells (domain, setting, planner, sims), each E seeded episodes.

A sweep config (TOML file or preset, see ``presets.py``) is validated completely before
anything runs (:func:`parse_config`, :func:`validate_cells`). Every finished cell is
written atomically to ``OUT/cells/<domain>-<setting>-<planner>-<sims>.json``; a
restarted sweep reuses a cell file only if it parses and its ``cell_hash`` (a hash of the
cell's identity: domain, setting, planner, sims, episodes, seed, particles, options)
matches, so killed, truncated, corrupt or stale (different config) cells are redone.
After each cell ``OUT/summary.csv`` is rebuilt from all cell files.

The executor is pluggable: ``run_sweep(cells, out, executor=f)`` where ``f(cell)``
returns run_cell's summary dict; an executor object with an ``imap(cells)`` method that
yields ``(cell, summary)`` pairs in any order (e.g. a process pool, or
:class:`airec_jax.ray_executor.RayExecutor` for ``--executor ray``) is used as is.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import glob
import hashlib
import io as _io
import json
import math
import os
import shlex
import sys
import time
from typing import Callable, Iterable, Optional

from airec_jax.config import KNOB_NAMES, PLANNERS, ConfigError, PlannerConfig
from airec_jax.io import write_json_atomic, write_text_atomic

CSV_COLUMNS = (
    "domain", "setting", "planner", "sims", "episodes", "seed",
    "discounted_return_mean", "discounted_return_se",
    "undiscounted_return_mean", "undiscounted_return_se",
    "terminal_fraction", "mean_steps", "belief_empty_episodes",
    "wall_seconds", "compile_seconds", "sims_per_second",
    "git_commit", "jax_version", "device",
)

TOP_KEYS = ("out", "seed", "episodes", "problem")
PROBLEM_KEYS = ("domain", "settings", "planners", "sims", "options", "particles")
# PlannerConfig fields a config may set through ``options`` (planner and the budget come
# from the grid; the belief size from ``particles``).
_GRID_FIELDS = ("planner", "num_simulations", "num_particles")
CONFIG_OPTION_NAMES = tuple(f.name for f in dataclasses.fields(PlannerConfig)
                            if f.name not in _GRID_FIELDS)
OPTION_NAMES = tuple(KNOB_NAMES) + CONFIG_OPTION_NAMES
SCHEMA_VERSION = 1


# ---- cells ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Cell:
    """One point of the grid: ``episodes`` episodes (indices 0..) from ``seed``."""
    domain: str
    setting: str
    planner: str
    sims: int
    episodes: int
    seed: int = 0
    particles: Optional[int] = None
    options: tuple = ()           # sorted (name, value) pairs passed to run_cell

    @property
    def name(self) -> str:
        return f"{self.domain}-{self.setting}-{self.planner}-{self.sims}"

    def identity(self) -> dict:
        return {"domain": self.domain, "setting": self.setting, "planner": self.planner,
                "sims": self.sims, "episodes": self.episodes, "seed": self.seed,
                "first_episode": 0, "particles": self.particles,
                "options": dict(self.options)}

    @property
    def hash(self) -> str:
        return _hash(self.identity())

    @property
    def work(self) -> int:
        """Cost proxy for ordering and the ETA: simulations per step times episodes."""
        return self.sims * self.episodes

    def run_kwargs(self) -> dict:
        return dict(domain=self.domain, setting=self.setting, planner=self.planner,
                    sims=self.sims, episodes=self.episodes, seed=self.seed,
                    particles=self.particles, **dict(self.options))


def _hash(obj) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def config_hash(config: dict) -> str:
    """Hash of a normalised config (``out`` excluded: moving a results dir changes nothing)."""
    return _hash({k: v for k, v in config.items() if k != "out"})


# Rough relative cost of a step per domain, to break ties between equal budgets.
DOMAIN_COST = {"tiger": 0, "maintenance": 1, "rocksample": 2, "assembly": 3}
PLANNER_COST = {"pomcp": 0, "pgs": 1, "rage": 2}


def order_cells(cells: Iterable[Cell]) -> list:
    """Cheap cells first (by sims, then episodes, domain, planner), so a killed sweep has
    the most cells done."""
    return sorted(cells, key=lambda c: (c.sims, c.episodes, DOMAIN_COST.get(c.domain, 9),
                                        c.domain, PLANNER_COST.get(c.planner, 9),
                                        c.planner, c.setting))


# ---- config -----------------------------------------------------------------------------
def load_config(path: str) -> dict:
    """Read and validate a TOML sweep config; returns the normalised config dict."""
    import tomllib
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"config file {path!r} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: invalid TOML: {e}") from None
    return parse_config(raw, source=path)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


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
    from airec_jax import registry

    def err(msg):
        raise ConfigError(f"{source}: {msg}")

    if not isinstance(raw, dict):
        err("the config must be a table")
    for k in raw:
        if k not in TOP_KEYS:
            err(f"unknown key {k!r}; allowed: {', '.join(TOP_KEYS)}")
    out = raw.get("out")
    if out is not None and (not isinstance(out, str) or not out):
        err(f"out must be a non-empty string (a folder), got {out!r}")
    seed = raw.get("seed", 0)
    if not _is_int(seed) or seed < 0:
        err(f"seed must be a non-negative integer, got {seed!r}")
    episodes = raw.get("episodes", 100)
    if not _is_int(episodes) or episodes <= 0:
        err(f"episodes must be a positive integer, got {episodes!r}")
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
        if dom not in domains:
            err(f"{where}.domain: unknown domain {dom!r}; allowed: {', '.join(domains)}")
        allowed_settings = registry.setting_names(dom)

        def check_setting(s, where=where, dom=dom, allowed=allowed_settings):
            if s not in allowed:
                err(f"{where}.settings: unknown setting {s!r} for domain {dom!r}; "
                    f"allowed: {', '.join(allowed)}")

        def check_planner(s, where=where):
            if s not in PLANNERS:
                err(f"{where}.planners: unknown planner {s!r}; allowed: {', '.join(PLANNERS)}")

        def check_sims(s, where=where):
            if not _is_int(s) or s <= 0:
                err(f"{where}.sims: budgets must be positive integers, got {s!r}")
            if s + 1 > 2 ** 26:
                err(f"{where}.sims: budgets must be at most {2 ** 26 - 1}, got {s}")

        settings = _list_of(p.get("settings", [registry.DEFAULT_SETTING[dom]]),
                            f"{where}.settings",
                            f"settings ({', '.join(allowed_settings)})", check_setting, err)
        planners = _list_of(p["planners"], f"{where}.planners",
                            f"planners ({', '.join(PLANNERS)})", check_planner, err)
        sims = _list_of(p["sims"], f"{where}.sims", "positive integer budgets", check_sims,
                        err)
        particles = p.get("particles")
        if particles is not None and (not _is_int(particles) or particles <= 0):
            err(f"{where}.particles must be a positive integer, got {particles!r}")
        options = p.get("options", {})
        if not isinstance(options, dict):
            err(f"{where}.options must be a table, e.g. options = {{ alpha = 10.0 }}")
        opts = {}
        for k, v in options.items():
            if k not in OPTION_NAMES:
                err(f"{where}.options: unknown option {k!r}; allowed: {', '.join(OPTION_NAMES)}")
            if k in KNOB_NAMES:
                if not isinstance(v, (int, float)) or isinstance(v, bool) \
                        or not math.isfinite(float(v)):
                    err(f"{where}.options.{k} must be a finite number, got {v!r}")
                v = float(v)
            elif k in ("shaping", "pgs_rollout", "ire") and not isinstance(v, bool):
                err(f"{where}.options.{k} must be true or false, got {v!r}")
            opts[k] = v
        entry = {"domain": dom, "settings": settings, "planners": planners,
                 "sims": sorted(sims), "options": dict(sorted(opts.items()))}
        if particles is not None:
            entry["particles"] = particles
        norm.append(entry)
    cfg = {"seed": seed, "episodes": episodes, "problem": norm}
    if out is not None:
        cfg["out"] = out
    return cfg


def cap_config(config: dict, max_sims: Optional[int] = None,
               episodes: Optional[int] = None, seed: Optional[int] = None,
               source: str = "config") -> dict:
    """Command-line overrides: drop budgets above ``max_sims``, replace episodes/seed."""
    cfg = json.loads(json.dumps(config))
    if episodes is not None:
        cfg["episodes"] = episodes
    if seed is not None:
        cfg["seed"] = seed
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
            for planner in p["planners"]:
                for sims in p["sims"]:
                    c = Cell(p["domain"], setting, planner, sims, config["episodes"],
                             config["seed"], p.get("particles"),
                             tuple(sorted(p.get("options", {}).items())))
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


def validate_cells(cells: Iterable[Cell], source: str = "config") -> None:
    """Resolve every cell's planner config and knobs without running anything."""
    from airec_jax.runner import build
    seen = set()
    for c in cells:
        key = (c.domain, c.setting, c.planner, c.sims, c.particles, c.options)
        if key in seen:
            continue
        seen.add(key)
        try:
            build(c.domain, c.setting, c.planner, c.sims, c.particles, **dict(c.options))
        except ConfigError as e:
            raise ConfigError(f"{source}: cell {c.name}: {e}") from None
        except TypeError as e:  # defensive: a wrongly typed option
            raise ConfigError(f"{source}: cell {c.name}: bad option: {e}") from None


# ---- cell files -------------------------------------------------------------------------
def cell_path(out: str, cell: Cell) -> str:
    return os.path.join(out, "cells", cell.name + ".json")


def read_cell_file(path: str):
    """(record, problem): the parsed record, or None and why it cannot be used."""
    try:
        with open(path, "r") as f:
            text = f.read()
    except FileNotFoundError:
        return None, "missing"
    except OSError as e:
        return None, f"unreadable ({e.strerror})"
    if not text.strip():
        return None, "empty"
    try:
        rec = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None, "truncated or corrupt JSON"
    if not isinstance(rec, dict):
        return None, "not a JSON object"
    missing = [k for k in CSV_COLUMNS + ("cell", "cell_hash") if k not in rec]
    if missing:
        return None, f"incomplete (missing {', '.join(missing[:3])})"
    return rec, None


def check_cell_file(out: str, cell: Cell):
    """(record or None, status): 'done', 'missing', or why the file must be redone."""
    rec, problem = read_cell_file(cell_path(out, cell))
    if rec is None:
        return None, problem
    if rec.get("cell_hash") != cell.hash or rec.get("cell") != cell.identity():
        return None, "made with a different config"
    return rec, "done"


def collect(out: str) -> list:
    """All usable cell records under OUT/cells, sorted by domain, setting, planner, sims."""
    recs = []
    for path in glob.glob(os.path.join(out, "cells", "*.json")):
        if os.path.basename(path).startswith("."):
            continue
        rec, problem = read_cell_file(path)
        if rec is not None:
            recs.append(rec)
    recs.sort(key=lambda r: (r["domain"], r["setting"], r["planner"], r["sims"]))
    return recs


def write_summary_csv(out: str, records: Optional[list] = None) -> str:
    records = collect(out) if records is None else records
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in records:
        w.writerow([_csv_value(r.get(k)) for k in CSV_COLUMNS])
    path = os.path.join(out, "summary.csv")
    write_text_atomic(path, buf.getvalue())
    return path


def _csv_value(v):
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else v


def read_summary_csv(path: str) -> list:
    """Rows of summary.csv with numbers converted back."""
    ints = {"sims", "episodes", "seed", "belief_empty_episodes"}
    strs = {"domain", "setting", "planner", "git_commit", "jax_version", "device"}
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rows.append({k: (v if k in strs else int(v) if k in ints else float(v))
                         for k, v in row.items()})
    return rows


# ---- running ----------------------------------------------------------------------------
def local_executor(cell: Cell) -> dict:
    """Run one cell in this process (the default executor)."""
    from airec_jax.runner import run_cell
    return run_cell(**cell.run_kwargs())


@contextlib.contextmanager
def _sweep_lock(out: str):
    """One sweep per results folder at a time (released by the OS even on SIGKILL)."""
    import fcntl
    os.makedirs(out, exist_ok=True)
    fd = os.open(os.path.join(out, ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError(f"another sweep is writing {out!r}; wait for it or use "
                              f"--out elsewhere") from None
        yield
    finally:
        os.close(fd)


def _remove_stale_temps(out: str) -> None:
    """Temporary files left by a write that was killed (safe: we hold the lock)."""
    for path in glob.glob(os.path.join(out, "cells", ".tmp-*")) + \
            glob.glob(os.path.join(out, ".tmp-*")):
        with contextlib.suppress(OSError):
            os.unlink(path)


def _provenance(out, command, config, cells):
    from airec_jax.runner import device_name, git_commit
    import jax
    path = os.path.join(out, "provenance.json")
    previous = []
    with contextlib.suppress(Exception):
        with open(path) as f:
            old = json.load(f)
        previous = old.pop("previous_runs", [])
        previous.append(old)
    return path, {
        "command": command,
        "config": config,
        "config_hash": config_hash(config) if config is not None else None,
        "cells": [c.name for c in cells],
        "git_commit": git_commit(),
        "jax_version": jax.__version__,
        "device": device_name(),
        "python": sys.version.split()[0],
        "start_time": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "previous_runs": previous[-20:],
    }


class _Eta:
    """ETA from the measured compile time and run time per unit of work (sims x episodes)."""

    def __init__(self):
        self.compile = []
        self.rate = {}          # domain -> [wall seconds, work]

    def add(self, cell, summary):
        self.compile.append(float(summary.get("compile_seconds", 0.0)))
        w = self.rate.setdefault(cell.domain, [0.0, 0])
        w[0] += float(summary.get("wall_seconds", 0.0))
        w[1] += cell.work

    def remaining(self, cells) -> Optional[float]:
        if not self.compile:
            return None
        total_w = sum(w for w, _ in self.rate.values())
        total_n = sum(n for _, n in self.rate.values())
        default = total_w / max(total_n, 1)
        comp = sum(self.compile) / len(self.compile)
        t = 0.0
        for c in cells:
            w, n = self.rate.get(c.domain, (None, 0))
            t += comp + (w / n if n else default) * c.work
        return t


def _fmt_seconds(s):
    if s is None:
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


def plan_sweep(cells: list, out: str, log: Callable = print):
    """Split cells into finished (reused) and pending ones, saying what happens to each."""
    done, pending = [], []
    for c in cells:
        rec, status = check_cell_file(out, c)
        if rec is not None:
            done.append((c, rec))
        else:
            pending.append(c)
            if status != "missing":
                log(f"redo {c.name}: cell file {status}; will recompute it")
    if done:
        log(f"skip {len(done)} finished cell(s): " + ", ".join(c.name for c, _ in done))
    return done, pending


def run_sweep(cells: list, out: str, executor=None, command: Optional[str] = None,
              config: Optional[dict] = None, progress: bool = True,
              log: Callable = print) -> dict:
    """Run every cell not already finished in ``out``; returns {cell name: summary}.

    executor: ``f(cell) -> summary`` (default :func:`local_executor`), or an object with
    ``imap(cells)`` yielding ``(cell, summary)`` pairs as they finish. Cells that raise
    are reported and skipped; a :class:`SweepFailed` listing them is raised at the end.
    """
    from tqdm import tqdm

    cells = order_cells(cells)
    executor = local_executor if executor is None else executor
    command = shlex.join(sys.argv) if command is None else command
    chash = config_hash(config) if config is not None else None
    results, failed = {}, []
    with _sweep_lock(out):
        os.makedirs(os.path.join(out, "cells"), exist_ok=True)
        _remove_stale_temps(out)
        done, pending = plan_sweep(cells, out, log)
        for c, rec in done:
            results[c.name] = rec
        path, prov = _provenance(out, command, config, cells)
        write_json_atomic(path, prov)
        write_summary_csv(out)
        if not pending:
            log(f"all {len(cells)} cell(s) already finished in {out}")
            return results
        log(f"running {len(pending)} of {len(cells)} cell(s) into {out}")

        eta = _Eta()
        t_start = time.perf_counter()
        episodes_done = 0
        remaining = list(pending)
        bar = tqdm(total=len(cells), initial=len(done), unit="cell", disable=not progress,
                   dynamic_ncols=True, file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} cells "
                              "[{elapsed}{postfix}]")
        bar.set_postfix_str(f"next {pending[0].name}")
        if hasattr(executor, "imap"):
            stream = executor.imap(pending)
        else:
            stream = _sequential(executor, pending)
        try:
            for cell, summary in stream:
                remaining = [c for c in remaining if c.name != cell.name]
                if isinstance(summary, BaseException):
                    failed.append(cell.name)
                    bar.write(f"FAILED {cell.name}: {type(summary).__name__}: {summary}")
                    bar.update(1)
                    continue
                rec = dict(summary)
                rec["cell"] = cell.identity()
                rec["cell_name"] = cell.name
                rec["cell_hash"] = cell.hash
                rec["config_hash"] = chash
                rec["command"] = command
                rec["schema_version"] = SCHEMA_VERSION
                rec["finished_at"] = datetime.datetime.now().astimezone().isoformat(
                    timespec="seconds")
                write_json_atomic(cell_path(out, cell), rec)
                write_summary_csv(out)
                results[cell.name] = rec
                eta.add(cell, rec)
                episodes_done += cell.episodes
                elapsed = time.perf_counter() - t_start
                bar.write(f"done {cell.name}: discounted return "
                          f"{rec['discounted_return_mean']:.3f} +- "
                          f"{rec['discounted_return_se']:.3f} "
                          f"({rec['wall_seconds']:.1f} s run, "
                          f"{rec['compile_seconds']:.1f} s compile)")
                nxt = f", next {remaining[0].name}" if remaining else ""
                bar.set_postfix_str(f"{episodes_done / elapsed:.2f} episodes/s, "
                                    f"ETA {_fmt_seconds(eta.remaining(remaining))}{nxt}",
                                    refresh=False)
                bar.update(1)
        finally:
            bar.close()
    if failed:
        raise SweepFailed(failed)
    log(f"finished {len(cells)} cell(s); summary in {os.path.join(out, 'summary.csv')}")
    return results


def prepare(config, max_sims: Optional[int] = None, episodes: Optional[int] = None,
            seed: Optional[int] = None, source: Optional[str] = None):
    """(cells, normalised config) from a TOML path or a raw config dict, fully validated."""
    if isinstance(config, (str, os.PathLike)):
        source = source or str(config)
        cfg = load_config(str(config))
    else:
        source = source or "config"
        cfg = parse_config(config, source)
    cfg = cap_config(cfg, max_sims, episodes, seed, source)
    cells = config_cells(cfg, source)
    validate_cells(cells, source)
    return cells, cfg


def run_config(config, out: Optional[str] = None, executor=None, progress: bool = True,
               **overrides) -> dict:
    """Programmatic ``airec sweep``: validate ``config`` (path or dict, e.g.
    ``presets.get("quick")``), then :func:`run_sweep` into ``out`` (default: its ``out``)."""
    from airec_jax.runner import enable_compilation_cache
    enable_compilation_cache()
    cells, cfg = prepare(config, **overrides)
    out = out or cfg.get("out")
    if not out:
        raise ConfigError("no results folder: pass out=... or set 'out' in the config")
    cfg = dict(cfg, out=out)
    return run_sweep(cells, out, executor=executor, config=cfg, progress=progress)


def _sequential(executor, cells):
    for c in cells:
        try:
            summary = executor(c)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as e:  # noqa: BLE001 - reported, the sweep goes on
            summary = e
        yield c, summary


class SweepFailed(RuntimeError):
    def __init__(self, names):
        self.names = list(names)
        super().__init__(f"{len(self.names)} cell(s) failed: {', '.join(self.names)}; "
                         f"rerun the same command to retry them")
