#!/usr/bin/env python3
"""Markdown table of sweep cells next to the paper's values (issue #3's table).

  python scripts/compare_table.py results/checks_m results/checks_a [--paper PATH]

One row per (domain, setting, sims): each planner's discounted return +- SE, the paper's
POMCP and RAGE values at that budget, and RAGE - POMCP in units of the combined SE.
"""
import argparse
import glob
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def load_cells(dirs):
    cells = {}
    for d in dirs:
        for f in sorted(glob.glob(os.path.join(d, "cells", "*.json"))):
            try:
                c = json.load(open(f))
            except (OSError, ValueError):
                continue
            cells[(c["domain"], c["setting"], c["planner"], c["sims"])] = c
    return cells


def paper_value(paper, domain, setting, planner, sims):
    fig = paper.get("figures", {}).get(domain, {}).get(planner)
    if fig is None:
        return None
    series = fig.get(setting) if isinstance(fig, dict) else fig
    if series is None and isinstance(fig, dict) and len(fig) == 1:
        series = next(iter(fig.values()))
    for p in series or []:
        if p["sims"] == sims:
            return p["mean"], p["se"]
    return None


def fmt(v):
    return "" if v is None else f"{v[0]:.2f} ± {v[1]:.2f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--paper", default=None)
    args = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = args.paper or os.path.join(here, "..", "shared", "paper", "paper_results.json")
    paper = json.load(open(path)) if os.path.exists(path) else {}
    cells = load_cells(args.dirs)
    rows = sorted({(d, s, n) for d, s, _, n in cells})
    print("| problem | sims | POMCP | PGS | RAGE | paper POMCP | paper RAGE | RAGE-POMCP / SE |")
    print("|---|---|---|---|---|---|---|---|")
    for d, s, n in rows:
        got = {p: cells.get((d, s, p, n)) for p in ("pomcp", "pgs", "rage")}
        v = {p: (c["discounted_return_mean"], c["discounted_return_se"]) if c else None
             for p, c in got.items()}
        z = ""
        if v["pomcp"] and v["rage"]:
            se = math.hypot(v["pomcp"][1], v["rage"][1])
            z = f"{(v['rage'][0] - v['pomcp'][0]) / se:+.1f}"
        setting = "" if d == "assembly" else s
        print(f"| {d} {setting} | {n} | {fmt(v['pomcp'])} | {fmt(v['pgs'])} | {fmt(v['rage'])} | "
              f"{fmt(paper_value(paper, d, s, 'pomcp', n))} | "
              f"{fmt(paper_value(paper, d, s, 'rage', n))} | {z} |")


if __name__ == "__main__":
    main()
