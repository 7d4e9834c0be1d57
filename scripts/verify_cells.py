#!/usr/bin/env python3
"""Rerun committed sweep cells on the current code and compare them episode by episode.

  python3 scripts/verify_cells.py results/checks_m/cells/maintenance-medium-pomcp-1024.json
  python3 scripts/verify_cells.py results/checks_m/cells/*-256.json

A change meant to be behaviour-preserving (a faster domain step, a new schedule of the
lanes) must reproduce every committed cell bit for bit: same per-episode discounted
returns, undiscounted returns and step counts (and, in schema-2 files, terminal and
belief-empty flags and intention metrics). Prints one line per cell (IDENTICAL, or
DIFFERENT with the number of differing episodes and the largest return difference) and
exits with 1 if any cell differs, 2 if a file cannot be used.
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
    args = ap.parse_args()
    records = []
    for path in args.cells:
        rec, problem = sweep.read_cell_file(path)
        if problem:
            print(f"{path}: cannot use this file: {problem}", file=sys.stderr)
            sys.exit(2)
        records.append((path, rec))
    differing = 0
    for path, rec in records:
        cell = rec["cell"]
        t0 = time.perf_counter()
        new = run_cell(cell["domain"], cell["setting"], cell["planner"], cell["sims"],
                       cell["episodes"], cell["seed"], particles=cell["particles"],
                       first_episode=cell["first_episode"], **cell["options"])
        wall = time.perf_counter() - t0
        keys = [k for k in COMPARED if k in rec]
        bad = [i for i in range(len(rec["episode_returns"]))
               if any(_episode(new, k, i) != _episode(rec, k, i) for k in keys)]
        if bad:
            differing += 1
            worst = max(abs(new["episode_returns"][i] - rec["episode_returns"][i]) for i in bad)
            verdict = (f"DIFFERENT in {len(bad)} of {len(rec['episode_returns'])} episodes "
                       f"(largest return difference {worst:.6g})")
        else:
            verdict = "IDENTICAL"
        print(f"{os.path.basename(path)}: {verdict}; mean {new['discounted_return_mean']:.6f} "
              f"(committed {rec['discounted_return_mean']:.6f}, commit "
              f"{rec.get('git_commit', '?')[:7]}); {wall:.0f} s", flush=True)
    sys.exit(1 if differing else 0)


if __name__ == "__main__":
    main()
