#!/usr/bin/env python3
"""The table of results/rocksample/README.md: RockSample(7,8) per planner, rollout policy
and budget, ours beside the authors' C++ planner and Silver & Veness's published figure.

  python3 scripts/rocksample_table.py [--root results]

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


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=os.path.join(os.path.dirname(
        os.path.dirname(os.path.abspath(__file__))), "results"))
    args = ap.parse_args()
    o, c = ours(args.root), cpp(args.root)
    budgets = sorted({k[2] for k in list(o) + list(c)})
    print("| planner | sims | ours | C++ (rolloutKnowledge) | ours s | C++ s |")
    print("|---|---|---|---|---|---|")
    for planner, rollout, label, know in ROWS:
        for sims in budgets:
            a, b = o.get((planner, rollout, sims)), c.get((planner, rollout, sims))
            if a is None and b is None:
                continue
            cells = [a[0] if a else "", f"{b[0]} ({know})" if b else "",
                     f"{a[1]:.0f}" if a else "", f"{b[1]:.0f}" if b else ""]
            print(f"| {label} | {sims} | " + " | ".join(cells) + " |")
    print(f"\nSilver & Veness (2010), POMCP with preferred actions: {SILVER_VENESS}.")


if __name__ == "__main__":
    main()
