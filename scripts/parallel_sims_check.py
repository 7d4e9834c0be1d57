#!/usr/bin/env python3
"""Wave-parallel search quality (issue #5): the return at equal total budget must stay
within error bars of the sequential search (W = 1).

  python3 scripts/parallel_sims_check.py [--sims 1024] [--episodes 100] [--ws 1,16,64]
      [--domains maintenance,assembly] [--planner pomcp] [--out results/parallel_sims]

One cell per (domain, W) through the sweep machinery (atomic cell files, resume, provenance),
then a table: return +- SE per W and the difference to W = 1 in combined standard errors.
"""
import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.play.runner import use_all_cpu_cores  # noqa: E402

use_all_cpu_cores()

from airec_jax.experiments import sweep  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int, default=1024)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--ws", default="1,16,64")
    ap.add_argument("--domains", default="maintenance,assembly")
    ap.add_argument("--planner", default="pomcp")
    ap.add_argument("--out", default="results/parallel_sims")
    args = ap.parse_args()
    ws = [int(w) for w in args.ws.split(",")]
    rows = []
    for domain in args.domains.split(","):
        for w in ws:
            out = os.path.join(args.out, f"W{w}")
            cfg = {"seed": 0, "episodes": args.episodes, "problem": [{
                "domain": domain, "planners": [args.planner], "sims": [args.sims],
                "options": {"parallel_sims": w}}]}
            res = sweep.run_config(cfg, out=out, progress=False)
            (rec,) = res.values()
            rows.append((domain, w, rec))
    print(f"\n{args.planner}, {args.sims} sims, {args.episodes} episodes, seed 0")
    print(f"{'domain':12s} {'W':>4s} {'return':>9s} {'SE':>6s} {'vs W=1 (SE)':>12s} {'sims/s':>8s}")
    base = {d: r for d, w, r in rows if w == 1}
    for d, w, r in rows:
        m, se = r["discounted_return_mean"], r["discounted_return_se"]
        b = base.get(d)
        z = ((m - b["discounted_return_mean"])
             / math.hypot(se, b["discounted_return_se"])) if b and w != 1 else 0.0
        print(f"{d:12s} {w:4d} {m:9.3f} {se:6.3f} {z:+12.2f} {r['sims_per_second']:8.0f}")


if __name__ == "__main__":
    main()
