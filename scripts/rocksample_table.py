#!/usr/bin/env python3
"""The table of results/rocksample/README.md: RockSample(7,8) per planner, rollout policy
and budget, ours beside the authors' C++ planner and Silver & Veness's published figure.

  python3 scripts/rocksample_table.py [--root results] [--write-readme]

Ours: the sweep cells of results/rocksample/pomcp (configs/rocksample_rollouts.toml),
results/rocksample/relevance (configs/rocksample_relevance.toml) and the uniform POMCP
cells of results/checks_a; the C++: every results/rocksample/cpp/*.json written by
scripts/peer_cpp.py --cpp-only. A cell with fewer than 100 episodes is shown with its
count (a sweep still under way). Discounted return, mean +- SE over episodes. Reads JSON
only (no JAX).
"""
import argparse
import glob
import json
import os
import sys

SILVER_VENESS = "20.71 ± 0.21"
ROWS = (("pomcp", "uniform", "POMCP, uniform rollouts", "1"),
        ("pomcp", "preferred", "POMCP, preferred rollouts", "2"),
        ("pgs", "uniform", "PGS (PGS shaping + PGS rollouts)", "3, fTable 0"),
        ("rage", "uniform", "RAGE (PGS + IRE; no IRE features here)", "3, fTable 1"))


def fmt(mean, se, episodes):
    text = f"{mean:.2f} ± {se:.2f}"
    if episodes != 100:
        text += f" ({episodes} ep.)"
    return text


def ours(root):
    out = {}
    paths = (glob.glob(os.path.join(root, "rocksample", "pomcp", "cells", "*.json"))
             + glob.glob(os.path.join(root, "rocksample", "relevance", "cells", "*.json"))
             + glob.glob(os.path.join(root, "checks_a", "cells", "rocksample-7x8-*.json")))
    for p in paths:
        with open(p) as fh:
            rec = json.load(fh)
        rollout = rec.get("config", {}).get("rollout", "uniform")
        key = (rec["planner"], rollout, rec["sims"])
        out[key] = (fmt(rec["discounted_return_mean"], rec["discounted_return_se"],
                        rec["episodes"]), rec["wall_seconds"], p)
    return out


def cpp(root):
    out = {}
    for p in glob.glob(os.path.join(root, "rocksample", "cpp", "*.json")):
        with open(p) as fh:
            doc = json.load(fh)
        for c in doc["cells"]:
            r = c["cpp"]
            key = (c["planner"], c.get("rollout", "uniform"), c["sims"])
            out[key] = (fmt(r["discounted_return_mean"], r["discounted_return_se"],
                            len(r["episode_returns"])), c["cpp_wall_seconds"], p)
    return out


def table(root) -> list:
    """The table's lines (header, rule, one row per planner, rollout and budget run)."""
    o, c = ours(root), cpp(root)
    budgets = sorted({k[2] for k in list(o) + list(c)})
    lines = ["| planner | sims | ours | C++ (rolloutKnowledge) | ours s | C++ s |",
             "|---|---|---|---|---|---|"]
    for planner, rollout, label, know in ROWS:
        for sims in budgets:
            a, b = o.get((planner, rollout, sims)), c.get((planner, rollout, sims))
            if a is None and b is None:
                continue
            cells = [a[0] if a else "", f"{b[0]} ({know})" if b else "",
                     f"{a[1]:.0f}" if a else "", f"{b[1]:.0f}" if b else ""]
            lines.append(f"| {label} | {sims} | " + " | ".join(cells) + " |")
    return lines


def replace_table(text: str, lines: list) -> str:
    """``text`` (a README) with its table that starts with the same header line replaced
    by ``lines``; ValueError if it has none."""
    rows = text.split("\n")
    try:
        i = rows.index(lines[0])
    except ValueError:
        raise ValueError(f"no table starting with {lines[0]!r}") from None
    j = i
    while j < len(rows) and rows[j].startswith("|"):
        j += 1
    return "\n".join(rows[:i] + lines + rows[j:])


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=os.path.join(os.path.dirname(
        os.path.dirname(os.path.abspath(__file__))), "results"))
    ap.add_argument("--write-readme", action="store_true",
                    help="replace the table of ROOT/rocksample/README.md in place "
                         "instead of printing it")
    args = ap.parse_args()
    lines = table(args.root)
    if args.write_readme:
        path = os.path.join(args.root, "rocksample", "README.md")
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        try:
            text = replace_table(text, lines)
        except ValueError as e:
            print(f"rocksample_table: error: {path}: {e}", file=sys.stderr)
            return 2
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        print(f"wrote {path}")
        return 0
    print("\n".join(lines))
    print(f"\nSilver & Veness (2010), POMCP with preferred actions: {SILVER_VENESS}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
