#!/usr/bin/env python3
"""Throughput table (issue #2 / #5): simulations per second, compile excluded.

  python scripts/benchmark.py                 # batch curve + flat time-per-simulation
  python scripts/benchmark.py --quick         # smaller budgets (a few minutes)
  python scripts/benchmark.py --json results/bench/cpu.json
  python scripts/benchmark.py --domains maintenance --batches 100,200,400 --repeats 5 --skip 2,3,4

Part 1: Maintenance, Assembly and RockSample(7,8), POMCP, 1024 sims, with 1, 16 and 100
        episodes batched (the streaming runner, sharded over all CPU cores), and for
        Maintenance the lock-step runner on one device at 100 episodes as the baseline of
        the same run (on Assembly and RockSample it takes many minutes).
Part 2: one search from the initial belief at 1024 ... 131072 sims: seconds per simulation
        (must stay flat; the 131072/1024 ratio is printed).
Part 3: PGS and RAGE vs POMCP at 1024 sims, 100 episodes (Maintenance).
Part 4: rollout bursts: each domain whose default rollout_burst is > 1, 100 episodes at
        1024 sims, with --rollout-burst 1 and with its default, in the same run (the
        episodes are bit-identical; only the schedule differs).
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.play.runner import use_all_cpu_cores  # noqa: E402

use_all_cpu_cores()       # before JAX starts its backends

from airec_jax.bench.bench import bench_episodes, bench_search  # noqa: E402
from airec_jax.cli.args import positive_int  # noqa: E402
from airec_jax.io import write_json_atomic  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: 1,2,3,4")
    ap.add_argument("--domains", default="maintenance,assembly,rocksample",
                    help="domains for parts 1 and 2 (comma list)")
    ap.add_argument("--batches", default="1,16,100",
                    help="episode batch sizes of part 1 (comma list)")
    ap.add_argument("--repeats", type=positive_int("repeats"), default=1,
                    help="time each episode batch this many times and keep the fastest "
                         "(a 100-episode Maintenance batch runs in ~3 s, where one timing "
                         "varies by +-15%% on a shared machine)")
    args = ap.parse_args()
    try:
        batches = [int(b) for b in args.batches.split(",") if b]
    except ValueError:
        batches = []
    if not batches or min(batches) < 1:
        ap.error(f"--batches must be a comma list of positive integers, got {args.batches!r}")
    rep = {"repeats": args.repeats}
    skip = set(args.skip.split(",")) - {""}
    domains = [d for d in args.domains.split(",") if d]
    rows = []
    sims = 256 if args.quick else 1024
    if "1" not in skip:
        print(f"== Part 1: POMCP, {sims} sims, episodes batched ==")
        for domain in domains:
            runs = [(b, False) for b in batches]
            if domain == "maintenance":
                runs.append((100, True))
            for b, lockstep in runs:
                r = bench_episodes(domain, None, "pomcp", sims, b, lockstep=lockstep, **rep)
                rows.append(r)
                print(f"{domain:12s} B={b:4d} {r['runner']:8s} {r['devices']} dev x "
                      f"{r['lanes_per_device']:3d} lanes  {r['sims_per_second']:10.0f} sims/s  "
                      f"{r['episodes_per_second']:7.2f} episodes/s  compile "
                      f"{r['compile_seconds']:.1f} s", flush=True)
    if "2" not in skip:
        budgets = (1024, 16384) if args.quick else (1024, 8192, 131072)
        print("== Part 2: one search (1 lane), seconds per simulation ==")
        for domain in domains:
            base = None
            for n in budgets:
                r = bench_search(domain, None, "pomcp", n, 1)
                rows.append(r)
                base = base or r["seconds_per_simulation"]
                print(f"{domain:12s} N={n:7d}  {r['seconds_per_simulation'] * 1e6:8.2f} us/sim "
                      f"(x{r['seconds_per_simulation'] / base:.2f} of N={budgets[0]})  "
                      f"nodes {r['max_nodes']}, tree steps/sim "
                      f"{r['tree_steps_per_simulation']:.1f}", flush=True)
    if "3" not in skip:
        print(f"== Part 3: planners at {sims} sims, 100 episodes (Maintenance medium) ==")
        base = None
        for planner in ("pomcp", "pgs", "rage"):
            r = bench_episodes("maintenance", None, planner, sims, 100, **rep)
            rows.append(r)
            base = base or r["sims_per_second"]
            print(f"{planner:6s} {r['sims_per_second']:10.0f} sims/s "
                  f"(x{r['sims_per_second'] / base:.2f} of POMCP)", flush=True)
    if "4" not in skip:
        from airec_jax.model import registry
        print(f"== Part 4: rollout bursts, POMCP, {sims} sims, 100 episodes ==")
        for domain in domains:
            default = registry.get(domain).domain.rollout_burst
            if default == 1:
                print(f"{domain:12s} default rollout_burst 1: nothing to compare")
                continue
            base = None
            for burst in (1, default):
                r = bench_episodes(domain, None, "pomcp", sims, 100, rollout_burst=burst,
                                   **rep)
                rows.append(r)
                base = base or r["sims_per_second"]
                print(f"{domain:12s} burst {burst}  {r['sims_per_second']:10.0f} sims/s "
                      f"(x{r['sims_per_second'] / base:.2f} of burst 1)", flush=True)
    if args.json:
        write_json_atomic(args.json, {"command": " ".join(sys.argv), "rows": rows})
        print("wrote", args.json)


if __name__ == "__main__":
    main()
