#!/usr/bin/env python3
"""How much run time a results folder's cells took, from their own records.

  python3 scripts/core_hours.py results/paper [--markdown]

Per cell: the episodes it holds, the run seconds its parts took (a batch's seconds shared
over the batch's episodes, as ``sweep_cells.seconds_per_episode`` counts them; compile
time left out) and the seconds per episode; then the totals per (domain, planner) and
in all, in core-hours when each part ran on one core (``device`` says cpu x1). A cell
still being replayed from a schema-1 file (``NAME.json.replay``) is listed too.
Numbers only, from the files; nothing is run.
"""
import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.experiments.sweep_cells import (read_cell_file,  # noqa: E402
                                               seconds_per_episode)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="a sweep's results folder")
    ap.add_argument("--markdown", action="store_true", help="a Markdown table")
    args = ap.parse_args(argv)
    paths = sorted(glob.glob(os.path.join(args.results, "cells", "*.json")) +
                   glob.glob(os.path.join(args.results, "cells", "*.json.replay")))
    if not paths:
        sys.exit(f"no cell files in {args.results}/cells")
    rows, totals = [], {}
    for path in paths:
        rec, problem = read_cell_file(path)
        if rec is None:
            print(f"skipped {os.path.basename(path)}: {problem}", file=sys.stderr)
            continue
        s = seconds_per_episode(rec) or 0.0
        run = s * rec["episodes"]
        name = os.path.basename(path).replace(".json", "")
        rows.append((name, rec["episodes"], run, s))
        key = (rec["domain"], rec["planner"])
        t = totals.setdefault(key, [0.0, 0])
        t[0] += run
        t[1] += rec["episodes"]
    if args.markdown:
        print("| cell | episodes | run hours | s / episode |\n|---|---|---|---|")
        for name, n, run, s in rows:
            print(f"| {name} | {n} | {run / 3600:.2f} | {s:.1f} |")
        print("\n| domain, planner | episodes | run hours |\n|---|---|---|")
        for (d, p), (run, n) in sorted(totals.items()):
            print(f"| {d}, {p} | {n} | {run / 3600:.2f} |")
    else:
        for name, n, run, s in rows:
            print(f"{name:48s} {n:4d} episodes {run / 3600:7.2f} h  {s:8.1f} s/episode")
        for (d, p), (run, n) in sorted(totals.items()):
            print(f"{d + ', ' + p:48s} {n:4d} episodes {run / 3600:7.2f} h")
    total = sum(t[0] for t in totals.values())
    print(f"{'total':48s} {sum(t[1] for t in totals.values()):4d} episodes "
          f"{total / 3600:7.2f} h of run time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
