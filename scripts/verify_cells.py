#!/usr/bin/env python3
"""Rerun committed sweep cells on the current code and compare them episode by episode.

  python3 scripts/verify_cells.py results/checks_m/cells/maintenance-medium-pomcp-1024.json
  python3 scripts/verify_cells.py results/checks_m/cells/*-256.json

A change meant to be behaviour-preserving (a faster domain step, a new schedule of the
lanes) must reproduce every committed cell bit for bit: same per-episode discounted
returns, undiscounted returns and step counts (and, in schema-2 files, terminal and
belief-empty flags and intention metrics). Prints one line per cell (IDENTICAL, or
DIFFERENT with the number of differing episodes and the largest return difference) and
exits with 1 if any cell differs, 2 if a file cannot be used or replayed.

With ``parallel_sims`` > 1 a cell's episodes depend on the rollout burst, which a cell
may leave to its domain's default: such a cell replays with the burst its record says it
was played with (``rollout_burst``), and a record that predates that field cannot be
replayed (exit 2) rather than being called DIFFERENT.

An audit of a whole results tree, at a price one can pay:

  python3 scripts/verify_cells.py results/*/cells/*.json results/*/*/cells/*.json \
      --one-per-commit --episodes 4

``--episodes N`` replays only the first N episodes of each cell (episode i depends only
on the seed and i, so they check alone); ``--one-per-commit`` keeps, for every code
commit a folder's cells were made at (a merged cell's parts each name theirs), the
cheapest range of episodes played there (by the cell's recorded seconds per episode): a
commit whose results no longer reproduce shows in its cheapest range.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.play.runner import use_all_cpu_cores  # noqa: E402

use_all_cpu_cores()

from airec_jax.experiments import sweep  # noqa: E402
from airec_jax.play.runner import run_cell  # noqa: E402
from airec_jax.experiments.sweep_cells import (  # noqa: E402
    burst_shapes_episodes, parts_of, seconds_per_episode)

# Per-episode results compared (those the file keeps: schema-1 files have the first
# three; schema 2 adds the terminal and belief-empty flags and the intention metrics).
COMPARED = sweep.EPISODE_ARRAYS + (sweep.EPISODE_COLUMNS,)


def _episode(rec, key, i):
    """Episode i of a per-episode list, or of every intention column."""
    if key == sweep.EPISODE_COLUMNS:
        return {v: {m: col[i] for m, col in cols.items()} for v, cols in rec[key].items()}
    return rec[key][i]


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cells", nargs="+", help="cell JSON files written by airec sweep")
    ap.add_argument("--episodes", type=int, default=None, metavar="N",
                    help="replay only the first N episodes of each cell (default: all)")
    ap.add_argument("--one-per-commit", action="store_true",
                    help="keep the cheapest range of episodes of each folder and code commit")
    ap.add_argument("--list", action="store_true",
                    help="print the episode ranges that would be replayed, replay nothing")
    args = ap.parse_args()
    if args.episodes is not None and args.episodes < 1:
        print(f"verify_cells: --episodes must be a positive integer, got {args.episodes}",
              file=sys.stderr)
        sys.exit(2)
    records = []
    for path in args.cells:
        rec, problem = sweep.read_cell_file(path)
        if problem:
            print(f"{path}: cannot use this file: {problem}", file=sys.stderr)
            sys.exit(2)
        records.append((path, rec))
    work = one_per_commit(records, args.episodes) if args.one_per_commit else [
        (path, rec, 0, _count(rec, args.episodes)) for path, rec in records]
    if args.one_per_commit:
        print(f"{len(work)} range(s) of episodes: the cheapest of each folder and commit",
              flush=True)
    if args.list:
        for path, rec, lo, n in work:
            first = rec["cell"]["first_episode"] + lo
            print(f"{path}: episodes {first}..{first + n - 1} ({rec['cell']['sims']} sims, "
                  f"played at {_commit_at(rec, lo)[:7]})")
        return
    differing = unusable = 0
    for path, rec, lo, n in work:
        cell = rec["cell"]
        first = cell["first_episode"] + lo
        options = replay_options(rec)
        if options is None:
            unusable += 1
            print(f"{path}: cannot replay: parallel_sims {cell['options']['parallel_sims']}"
                  " makes the episodes depend on the rollout burst, and this record "
                  "predates recording it (rollout_burst); rerun the cell", flush=True)
            continue
        t0 = time.perf_counter()
        new = run_cell(cell["domain"], cell["setting"], cell["planner"], cell["sims"],
                       n, cell["seed"], particles=cell["particles"],       # n episodes
                       first_episode=first, **options)
        wall = time.perf_counter() - t0
        keys = [k for k in COMPARED if k in rec]
        bad = [i for i in range(n)
               if any(_episode(new, k, i) != _episode(rec, k, lo + i) for k in keys)]
        if bad:
            differing += 1
            worst = max(abs(new["episode_returns"][i] - rec["episode_returns"][lo + i])
                        for i in bad)
            verdict = (f"DIFFERENT in {len(bad)} of {n} episodes "
                       f"(largest return difference {worst:.6g})")
        else:
            verdict = "IDENTICAL"
        total = len(rec["episode_returns"])
        if n == total:
            means = (f"mean {new['discounted_return_mean']:.6f} (committed "
                     f"{rec['discounted_return_mean']:.6f}, commit "
                     f"{rec.get('git_commit', '?')[:7]})")
        else:
            means = (f"episodes {first}..{first + n - 1} of {total} (played at "
                     f"{_commit_at(rec, lo)[:7]})")
        name = path if args.one_per_commit else os.path.basename(path)
        print(f"{name}: {verdict}; {means}; {wall:.0f} s", flush=True)
    sys.exit(1 if differing else 2 if unusable else 0)


def replay_options(rec):
    """The options to replay ``rec`` with: its cell's, plus the rollout burst it was
    played with where its episodes depend on the burst (``parallel_sims`` > 1; the
    domain's default may have changed since). None: such a record without its burst."""
    options = dict(rec["cell"]["options"])
    if burst_shapes_episodes(options) and options.get("rollout_burst") is None:
        if rec.get("rollout_burst") is None:
            return None
        options["rollout_burst"] = rec["rollout_burst"]
    return options


def _count(rec, limit):
    n = len(rec["episode_returns"])
    return n if limit is None else min(n, limit)


def ranges(rec) -> list:
    """(offset of its first episode in the cell, episodes, commit) of each part the cell
    was merged from (one range, the cell's own commit, for a cell played at once)."""
    # Part offsets count from the record's first episode (merged records start at 0).
    return [(int(p["first_episode"]), int(p["episodes"]),
             p.get("git_commit") or rec.get("git_commit", "?")) for p in parts_of(rec)]


def _commit_at(rec, lo) -> str:
    return next((c for o, n, c in ranges(rec) if o <= lo < o + n), "?")


def one_per_commit(records, limit=None) -> list:
    """For each (folder, code commit) the cheapest range of episodes played there (by the
    cell's recorded seconds per episode times the episodes, else simulations times
    episodes; then the file name): (path, rec, offset, count) each."""
    best = {}
    for path, rec in records:
        folder = os.path.dirname(os.path.abspath(path))
        per = seconds_per_episode(rec) or 1e-6 * int(rec["cell"]["sims"])
        for lo, n, commit in ranges(rec):
            n = n if limit is None else min(n, limit)
            item = (per * n, path, rec, lo, n)
            k = (folder, commit)
            if k not in best or item[:2] < best[k][:2]:
                best[k] = item
    return [item[1:] for item in sorted(best.values(), key=lambda it: (it[1], it[3]))]


if __name__ == "__main__":
    main()
