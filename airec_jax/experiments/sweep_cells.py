"""Sweep cells and their storage: what a cell is and how its result is kept on disk.

A :class:`Cell` is one point of a sweep's grid (domain, setting, planner, sims) with the
episodes, seed, particles and options it is played with; its ``hash`` (of
:meth:`Cell.identity`) is what a restarted sweep compares with a cell file before reusing
it: a file whose identity differs from the request is never overwritten silently
(:func:`classify`: ``done``, ``extend`` when only more episodes are asked for, else
``differs`` with the differing fields). Episode i depends only on (seed, i), so a cell
is extended by playing episodes have..want-1 only and merging (:func:`merge_parts`: the
per-episode arrays concatenated, every statistic recomputed from them, so the merged cell
equals a fresh one; wall, CPU and compile seconds are summed and each part is listed in
``parts``). Every finished cell is one JSON file, ``OUT/cells/<domain>-<setting>-<planner>-
<sims>.json`` (``-preferred`` appended for preferred-action rollouts, ``-threefry13`` for
that generator; :func:`cell_path`,
:func:`read_cell_file`, :func:`check_cell_file`), and ``OUT/summary.csv`` is rebuilt from
all of them (:func:`write_summary_csv`).
"""
from __future__ import annotations

import csv
import dataclasses
import glob
import hashlib
import io as _io
import json
import os
import re
from typing import Iterable, Optional

from airec_jax.io import write_text_atomic
from airec_jax.options import variant_suffix
from airec_jax.play.traces import cell_statistics, return_statistics  # noqa: F401

CSV_COLUMNS = (
    "domain", "setting", "planner", "sims", "episodes", "seed",
    "discounted_return_mean", "discounted_return_se",
    "undiscounted_return_mean", "undiscounted_return_se",
    "terminal_fraction", "mean_steps", "belief_empty_episodes",
    "wall_seconds", "compile_seconds", "sims_per_second",
    "git_commit", "jax_version", "device",
)
# After CSV_COLUMNS (which every cell record must have), columns a record may lack: its
# variant options (records from before an option existed ran its default) and its CPU
# seconds (blank in records from before they were kept).
CSV_EXTRA_COLUMNS = ("rollout", "rng", "cpu_seconds")
SCHEMA_VERSION = 2      # 2: every per-episode list and the intention columns


@dataclasses.dataclass(frozen=True)
class Cell:
    """One point of the grid: ``episodes`` episodes (indices 0..) from ``seed``.

    ``first_episode`` > 0 marks a part: episodes first_episode .. episodes-1 are still to
    play (the others are finished); it is not part of the identity, which is always that
    of the whole cell."""
    domain: str
    setting: str
    planner: str
    sims: int
    episodes: int
    seed: int = 0
    particles: Optional[int] = None
    options: tuple = ()           # sorted (name, value) pairs passed to run_cell
    first_episode: int = 0

    @property
    def name(self) -> str:
        """<domain>-<setting>-<planner>-<sims>, then ``-<value>`` for a rollout policy or
        random generator other than the default (``-preferred``, ``-threefry13``:
        :func:`airec_jax.options.variant_suffix`)."""
        return (f"{self.domain}-{self.setting}-{self.planner}-{self.sims}"
                + variant_suffix(dict(self.options)))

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
        return self.sims * (self.episodes - self.first_episode)

    def part(self, first_episode: int) -> "Cell":
        """The rest of this cell once episodes 0 .. first_episode-1 are finished."""
        return dataclasses.replace(self, first_episode=first_episode)

    def run_kwargs(self) -> dict:
        kw = dict(domain=self.domain, setting=self.setting, planner=self.planner,
                  sims=self.sims, episodes=self.episodes - self.first_episode,
                  seed=self.seed, particles=self.particles, **dict(self.options))
        if self.first_episode:
            kw["first_episode"] = self.first_episode
        return kw


def _hash(obj) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def config_hash(config: dict) -> str:
    """Hash of a normalised config (``out`` and ``chunk_episodes`` excluded: where the
    results go and how a cell is cut into chunks change no number)."""
    return _hash({k: v for k, v in config.items() if k not in ("out", "chunk_episodes")})


# Rough relative cost of a step per domain, to break ties between equal budgets.
DOMAIN_COST = {"tiger": 0, "maintenance": 1, "rocksample": 2, "assembly": 3}
PLANNER_COST = {"random": -1, "pomcp": 0, "pgs": 1, "rage": 2}


def order_cells(cells: Iterable[Cell]) -> list:
    """Cheap cells first (by sims, then episodes, domain, planner), so a killed sweep has
    the most cells done."""
    return sorted(cells, key=lambda c: (c.sims, c.episodes, DOMAIN_COST.get(c.domain, 9),
                                        c.domain, PLANNER_COST.get(c.planner, 9),
                                        c.planner, c.setting))


def cell_file_name(name: str) -> str:
    """The file name of cell ``name``: every character a file name may not hold on some
    system (a user domain's ``package.module:Name`` has a ':') written as '_'."""
    return re.sub(r"[^A-Za-z0-9._+-]", "_", name) + ".json"


def cell_path(out: str, cell: Cell) -> str:
    """OUT/cells/<cell_file_name(cell.name)>."""
    return os.path.join(out, "cells", cell_file_name(cell.name))


def read_cell_file(path: str):
    """(record, problem): the parsed record, or None and why it cannot be used."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return None, "missing"
    except OSError as e:
        return None, f"unreadable ({e.strerror})"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None, "corrupt (not UTF-8)"
    if not text.strip():
        return None, "empty"
    try:
        rec = json.loads(text)
    except (json.JSONDecodeError, RecursionError):
        return None, "truncated or corrupt JSON"
    if not isinstance(rec, dict):
        return None, "not a JSON object"
    missing = [k for k in CSV_COLUMNS + ("cell", "cell_hash") if k not in rec]
    if missing:
        return None, f"incomplete (missing {', '.join(missing[:3])})"
    problem = validate_record(rec)
    if problem:
        return None, f"inconsistent ({problem})"
    return rec, None


# Per-episode lists every cell keeps (schema 2; schema 1 kept the first three only), and
# the intention metrics per episode as columns ({variable: {metric: [...]}}): a merged cell
# recomputes every statistic from them (:func:`cell_statistics`), so it equals a fresh one.
EPISODE_ARRAYS = ("episode_returns", "episode_undiscounted_returns", "episode_steps",
                  "episode_terminal", "episode_belief_empty")
SCHEMA1_ARRAYS = EPISODE_ARRAYS[:3]
EPISODE_COLUMNS = "episode_intentions"
# What cell_statistics derives from the per-episode data (checked when a file is read).
STATISTICS = ("discounted_return_mean", "discounted_return_se", "undiscounted_return_mean",
              "undiscounted_return_se", "terminal_fraction", "mean_steps",
              "belief_empty_episodes", "intentions")


def schema_of(rec: dict) -> int:
    """2 when the record keeps every per-episode list and the intention columns (it can
    be merged exactly), else 1 (returns and steps per episode only)."""
    return 2 if all(k in rec for k in EPISODE_ARRAYS + (EPISODE_COLUMNS,)) else 1


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate_record(rec: dict) -> Optional[str]:
    """Why a parsed cell record cannot be used (None: it is consistent): every
    per-episode list holds ``episodes`` values of the right kind and every statistic
    equals what those lists give (a hand-edited mean, a cut list or a count that
    disagrees with the arrays is caught here and the cell is redone)."""
    n = rec.get("episodes")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return f"episodes is {json.dumps(n)}, not a positive integer"
    schema = schema_of(rec)
    for k in (EPISODE_ARRAYS if schema == 2 else SCHEMA1_ARRAYS):
        v = rec.get(k)
        if not isinstance(v, list):
            return f"{k} is {'missing' if v is None else 'not a list'}"
        if len(v) != n:
            return f"{k} has {len(v)} values for {n} episodes"
        want_bool = k in ("episode_terminal", "episode_belief_empty")
        if not all(isinstance(x, bool) if want_bool else _is_number(x) for x in v):
            return f"{k} holds a value that is not a {'bool' if want_bool else 'number'}"
    if not all(isinstance(x, int) for x in rec["episode_steps"]):
        return "episode_steps holds a value that is not an integer"
    if schema == 2:
        cols = rec[EPISODE_COLUMNS]
        if not isinstance(cols, dict) or not all(
                isinstance(c, dict) and all(isinstance(v, list) and len(v) == n and all(
                    x is None or _is_number(x) for x in v) for v in c.values())
                for c in cols.values()):
            return f"{EPISODE_COLUMNS} is not {{variable: {{metric: [{n} numbers]}}}}"
        if any(("needs" in c) != ("recognised" in c) for c in cols.values()):
            return f"{EPISODE_COLUMNS} has needs without recognised, or the reverse"
        try:
            want = cell_statistics(rec)
        except (KeyError, TypeError, ValueError) as e:
            return f"its per-episode data cannot be summarised ({type(e).__name__}: {e})"
    else:
        want = return_statistics(rec)
    for k, v in want.items():
        # compared as JSON text: NaN (a non-finite return) equals NaN, as written
        if json.dumps(rec.get(k), sort_keys=True) != json.dumps(v, sort_keys=True):
            return f"{k} is {json.dumps(rec.get(k))[:40]}, its episodes give " \
                   f"{json.dumps(v)[:40]}"
    return None


def cell_differences(rec: dict, cell: Cell) -> dict:
    """{field: (finished value, requested value)} where a finished record's identity
    differs from ``cell``'s (empty: the same cell). With several simulations of a tree
    at once (``parallel_sims`` > 1) the rollout burst is part of the search, so the burst
    the record was played with must be the one this code would use (see
    :func:`schedule_burst`)."""
    have = rec.get("cell") if isinstance(rec.get("cell"), dict) else {}
    want = cell.identity()
    diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
    diff.update({k: (have[k], None) for k in have if k not in want})
    if not diff and rec.get("cell_hash") != cell.hash:
        diff["cell_hash"] = (rec.get("cell_hash"), cell.hash)
    burst = schedule_burst(cell)          # also when only the episodes differ: no extend
    if burst is not None and rec.get("rollout_burst") != burst:
        diff["rollout_burst"] = (rec.get("rollout_burst"), burst)
    return diff


def schedule_burst(cell: Cell) -> Optional[int]:
    """The rollout burst ``cell`` plays with where its episodes depend on it (None with
    one simulation per tree at a time, where any burst gives the same episodes): with
    ``parallel_sims`` > 1 the burst decides which simulations share a tree's statistics.
    A cell that does not set ``rollout_burst`` gets its domain's default, which a later
    version may change (Assembly's went from 1 to 4), so a record of such a cell is
    the same cell only if it was played with the same burst."""
    opts = dict(cell.options)
    if not burst_shapes_episodes(opts):
        return None
    from airec_jax.config import resolve_burst
    from airec_jax.model import registry
    burst = opts.get("rollout_burst")
    dom = None if burst is not None else registry.get(cell.domain, cell.setting).domain
    return resolve_burst(burst, dom)


def burst_shapes_episodes(options: dict) -> bool:
    """Do a cell's episodes depend on its rollout burst? Only with several simulations of
    a tree at once (``parallel_sims`` > 1); with one, any burst plays the same episodes."""
    return int(options.get("parallel_sims") or 1) > 1


def _extendable(rec: dict, diff: dict) -> bool:
    if set(diff) != {"episodes"}:
        return False
    have, want = diff["episodes"]
    return isinstance(have, int) and isinstance(want, int) and 0 < have < want


def classify(out: str, cell: Cell):
    """(status, record, detail) of ``cell``'s file in ``out``:

    * ``missing``; ``corrupt`` (detail: why; it is redone);
    * ``done``: the same identity, reused;
    * ``extend``: the same cell with fewer episodes (detail: how many are finished); only
      the missing episodes are played and merged;
    * ``differs``: anything else, including fewer episodes than are finished (detail:
      {field: (finished, requested)}); never overwritten without ``--force``.
    """
    rec, problem = read_cell_file(cell_path(out, cell))
    if rec is None:
        return ("missing" if problem == "missing" else "corrupt"), None, problem
    diff = cell_differences(rec, cell)
    if not diff:
        return "done", rec, None
    if _extendable(rec, diff):
        return "extend", rec, diff["episodes"][0]
    return "differs", rec, diff


def describe_differences(diff: dict) -> str:
    return ", ".join(f"{k} {json.dumps(a)} -> {json.dumps(b)}" for k, (a, b) in diff.items())


def check_cell_file(out: str, cell: Cell):
    """(record or None, status): 'done' (record given), 'missing', or a phrase saying why
    the file is not reused as it is (corrupt, extendable, or made for another request)."""
    status, rec, detail = classify(out, cell)
    if status == "done":
        return rec, "done"
    if status == "missing":
        return None, "missing"
    if status == "corrupt":
        return None, detail
    if status == "extend" and schema_of(rec) == 1:
        return None, (f"extend {detail} -> {cell.episodes} episodes (a schema-1 file: "
                      f"episodes 0..{detail - 1} are replayed, each checked against it)")
    if status == "extend":
        return None, f"extend {detail} -> {cell.episodes} episodes"
    return None, f"differs: {describe_differences(detail)}"


def merge_parts(rec: dict, summary: dict) -> dict:
    """A finished record of episodes 0..n-1 plus run_cell's summary of episodes n..m-1:
    the record of episodes 0..m-1, equal to a fresh one in every per-episode list and
    every statistic (:func:`cell_statistics` of the concatenated lists, the code a
    fresh run uses). Both must keep every per-episode list (schema 2: see
    :func:`schema_of`). wall_seconds, cpu_seconds and compile_seconds are the sums over
    the parts (cpu_seconds None if a part lacks it);
    ``parts`` lists each part's episodes, seconds, batch, commit and device."""
    from airec_jax.model.intentions import concat_columns
    n = rec["episodes"]
    if summary.get("first_episode") != n:
        raise ValueError(f"part starts at episode {summary.get('first_episode')}, "
                         f"expected {n}")
    for r, what in ((rec, "finished record"), (summary, "new part")):
        if schema_of(r) != 2:
            raise ValueError(f"the {what} keeps no per-episode terminal, belief-empty "
                             "and intention lists (schema 1): it cannot be merged exactly")
    merged = dict(summary)
    for k in EPISODE_ARRAYS:
        merged[k] = list(rec[k]) + list(summary[k])
    merged[EPISODE_COLUMNS] = concat_columns(rec[EPISODE_COLUMNS], summary[EPISODE_COLUMNS])
    merged.update(cell_statistics(merged))
    merged["episodes"], merged["first_episode"] = len(merged["episode_returns"]), 0
    merged["wall_seconds"] = float(rec["wall_seconds"]) + float(summary["wall_seconds"])
    merged["compile_seconds"] = float(rec["compile_seconds"]) + \
        float(summary["compile_seconds"])
    # CPU seconds: the sum when both sides measured them (records from before they were
    # kept have none), else unknown.
    cpu = (rec.get("cpu_seconds"), summary.get("cpu_seconds"))
    merged["cpu_seconds"] = float(cpu[0]) + float(cpu[1]) \
        if all(_is_number(c) for c in cpu) else None
    parts = parts_of(rec) + [_part_info(summary, n)]
    merged["parts"] = parts
    # The rate of what ran, as a fresh record gives it: a batched part's rate is its
    # batch's (runner's sims_per_second), so sum the parts' batch simulations.
    if all(_is_number(p.get("batch_sims")) for p in parts):
        total_sims = sum(float(p["batch_sims"]) for p in parts)
    else:                       # parts written before batch_sims was kept
        total_sims = int(sum(merged["episode_steps"])) * int(summary["sims"])
    merged["sims_per_second"] = total_sims / merged["wall_seconds"] \
        if merged["wall_seconds"] > 0 else float("nan")
    return merged


def parts_of(rec: dict) -> list:
    """The parts a cell record was merged from (first_episode, episodes, seconds, batch,
    commit, device each); a record played at once is its own one part."""
    return rec.get("parts") or [_part_info(rec, 0)]


def _part_info(r: dict, first: int) -> dict:
    return {"first_episode": first, "episodes": r["episodes"],
            "wall_seconds": r.get("wall_seconds"), "cpu_seconds": r.get("cpu_seconds"),
            "compile_seconds": r.get("compile_seconds"),
            "batch_cells": r.get("batch_cells", 1),
            "batch_episodes": r.get("batch_episodes"), "batch_sims": _batch_sims(r),
            "git_commit": r.get("git_commit"), "device": r.get("device"),
            "finished_at": r.get("finished_at")}


def _batch_sims(r: dict) -> Optional[float]:
    """Simulations the part's batch ran (its rate times its seconds), None if unknown."""
    sps, wall = r.get("sims_per_second"), r.get("wall_seconds")
    if _is_number(sps) and _is_number(wall) and sps == sps:        # not NaN
        return float(sps) * float(wall)
    return None


def seconds_per_episode(rec: dict) -> Optional[float]:
    """Measured run seconds per episode of a record (its parts: a batch's seconds
    shared over the batch's episodes); None when nothing was measured."""
    parts = parts_of(rec)
    wall = eps = 0.0
    for p in parts:
        w, e = p.get("wall_seconds"), p.get("episodes")
        if not _is_number(w) or not _is_number(e) or e <= 0:
            continue
        batch = p.get("batch_episodes")
        if not _is_number(batch) or batch <= 0:
            batch = e * max(int(p.get("batch_cells") or rec.get("batch_cells") or 1), 1)
        wall += float(w) * e / batch
        eps += e
    return wall / eps if eps and wall > 0 else None


def collect(out: str, skipped: Optional[list] = None) -> list:
    """All usable cell records under OUT/cells, sorted by domain, setting, planner, sims.
    ``skipped``: a list that receives (file name, why) for every file left out."""
    recs = []
    for path in glob.glob(os.path.join(out, "cells", "*.json")):
        if os.path.basename(path).startswith("."):
            continue
        rec, problem = read_cell_file(path)
        if rec is not None:
            recs.append(rec)
        elif skipped is not None:
            skipped.append((os.path.basename(path), problem))
    recs.sort(key=lambda r: (r["domain"], r["setting"], r["planner"], r["sims"]))
    return recs


def record_variant(rec: dict) -> dict:
    """The variant options of a cell record or summary.csv row ({"rollout", "rng"}; an
    option the record predates is its default)."""
    from airec_jax.options import OPTIONS, VARIANT_OPTIONS
    config = rec.get("config") or {}
    return {n: config.get(n, rec.get(n)) or OPTIONS[n].default for n in VARIANT_OPTIONS}


def write_summary_csv(out: str, records: Optional[list] = None) -> str:
    records = collect(out) if records is None else records
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS + CSV_EXTRA_COLUMNS)
    for r in records:
        extra = {**record_variant(r), "cpu_seconds": r.get("cpu_seconds")}
        w.writerow([_csv_value(r.get(k)) for k in CSV_COLUMNS]
                   + [_csv_value(extra[k]) for k in CSV_EXTRA_COLUMNS])
    path = os.path.join(out, "summary.csv")
    write_text_atomic(path, buf.getvalue())
    return path


def _csv_value(v):
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else v


def read_summary_csv(path: str) -> list:
    """Rows of summary.csv with numbers converted back (a blank number is None)."""
    ints = {"sims", "episodes", "seed", "belief_empty_episodes"}
    strs = {"domain", "setting", "planner", "git_commit", "jax_version", "device",
            "rollout", "rng"}
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rows.append({k: (v if k in strs else None if v == "" else
                             int(v) if k in ints else float(v))
                         for k, v in row.items()})
    return rows
