"""Sweep cells and their storage: what a cell is and how its result is kept on disk.

A :class:`Cell` is one point of a sweep's grid (domain, setting, planner, sims) with the
episodes, seed, particles and options it is played with; its ``hash`` (of
:meth:`Cell.identity`) is what a restarted sweep compares with a cell file before reusing
it. Every finished cell is one JSON file, ``OUT/cells/<domain>-<setting>-<planner>-
<sims>.json`` (:func:`cell_path`, :func:`read_cell_file`, :func:`check_cell_file`), and
``OUT/summary.csv`` is rebuilt from all of them (:func:`write_summary_csv`).
"""
from __future__ import annotations

import csv
import dataclasses
import glob
import hashlib
import io as _io
import json
import os
from typing import Iterable, Optional

from airec_jax.io import write_text_atomic

CSV_COLUMNS = (
    "domain", "setting", "planner", "sims", "episodes", "seed",
    "discounted_return_mean", "discounted_return_se",
    "undiscounted_return_mean", "undiscounted_return_se",
    "terminal_fraction", "mean_steps", "belief_empty_episodes",
    "wall_seconds", "compile_seconds", "sims_per_second",
    "git_commit", "jax_version", "device",
)
SCHEMA_VERSION = 1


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
