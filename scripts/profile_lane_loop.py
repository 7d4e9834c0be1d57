#!/usr/bin/env python3
"""Where the time of the streaming runner goes (issue #5): XLA thunks per loop iteration.

Run it with AIREC_XLA_SMALL_LOOPS=0: with the small-loop flag (airec_jax/xla/xla_flags.py)
XLA runs each loop as one compiled function, so there are no thunks inside to count.

On a CPU every iteration of the lane loop runs one XLA thunk per fusion, copy, scatter
or nested loop. This script compiles ``stream.run_stream`` for one domain on one device
and prints, for every ``while`` loop of the program, how many thunks its body runs per
iteration (the innermost big one is the lane step). With ``--trace`` it also times one
unprofiled run, then profiles one: the hottest thunks, and the traced time by operation
kind (the last name of each thunk's JAX op_name: select_n, gather, scatter, the RNG...).
The profiler adds about 1 us per thunk, so read it as ratios; time inside loops that XLA
compiles into one kernel (scatters, "small calls") is not traced thunk by thunk, which is
why the traced total can fall short of the wall time.

  python3 scripts/profile_lane_loop.py --domain rocksample --rollout-burst 1
  python3 scripts/profile_lane_loop.py --domain maintenance --trace
"""
import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from airec_jax.play import stream  # noqa: E402
from airec_jax.cli.args import Parser, add_cell_args, add_option_arg, bucket_batch  # noqa: E402

SKIP = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}


def computations(hlo: str) -> dict:
    comps, cur = {}, None
    for line in hlo.split("\n"):
        m = re.match(r"^(?:ENTRY )?%(\S+) .*\{$", line)
        if m:
            cur = comps.setdefault(m.group(1), [])
            continue
        if line.startswith("}"):
            cur = None
        elif cur is not None:
            cur.append(line)
    return comps


def loop_bodies(comps: dict):
    """(body name, thunks per iteration, op histogram) of every while loop."""
    for lines in comps.values():
        for line in lines:
            m = re.search(r"while\(.*body=%([^,\s]+)", line)
            if not m:
                continue
            ops = collections.Counter()
            for b in comps.get(m.group(1), []):
                op = re.search(r"= \S+ (\w[\w-]*)\(", b)
                if op:
                    ops[op.group(1)] += 1
            yield m.group(1), sum(v for k, v in ops.items() if k not in SKIP), ops


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_cell_args(ap, sims=256, episodes=8)
    add_option_arg(ap, "lanes", default=8)
    ap.add_argument("--trace", action="store_true",
                    help="also profile one run (keep --sims and --episodes small)")
    args = ap.parse_args()
    opts = {} if args.rollout_burst is None else {"rollout_burst": args.rollout_burst}
    # The bucket executable the runner uses.
    dom, cfg, knobs, keys, params, lanes, group = bucket_batch(args, lanes=args.lanes, **opts)
    compiled = stream.run_stream.lower(dom, cfg, keys, params, knobs, lanes, group).compile()
    print(f"{args.domain} {args.planner} sims={args.sims} lanes={lanes} "
          f"rollout_burst={cfg.burst(dom)}: thunks per iteration of each while loop")
    for name, n, ops in sorted(loop_bodies(computations(compiled.as_text())),
                               key=lambda x: -x[1]):
        top = ", ".join(f"{k} {v}" for k, v in ops.most_common() if k not in SKIP)
        print(f"  {n:4d}  {name[:48]:48s} {top}")
    if not args.trace:
        return
    jax.block_until_ready(compiled(keys, params, knobs))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(keys, params, knobs))
    wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            jax.block_until_ready(compiled(keys, params, knobs))
        path = glob.glob(os.path.join(d, "**", "*.trace.json.gz"), recursive=True)[0]
        events = json.load(gzip.open(path))["traceEvents"]
    tot, cnt = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(("end:", "$", "ThunkExecutor")):
            tot[e["name"]] += e["dur"]
            cnt[e["name"]] += 1
    print(f"one run: {wall:.3f} s unprofiled; traced thunks {sum(tot.values()) / 1e6:.3f} s")
    # The lane step is the most frequent loop body, so its thunks have the most calls.
    iters = max(cnt.values())
    print(f"lane loop: {iters} iterations, {1e6 * wall / iters:.0f} us each (unprofiled; "
          "compare scripts/model_step_cost.py)")
    print("hottest thunks (total ms, calls, us per call):")
    for name, t in tot.most_common(25):
        print(f"  {t / 1e3:9.1f} {cnt[name]:8d} {t / cnt[name]:7.2f}  {name[:70]}")
    kind_of = op_kinds(compiled.as_text())
    by_kind, thunks = collections.Counter(), collections.defaultdict(set)
    for name, t in tot.items():
        kind = kind_of.get(name, "(no op_name: copies, tuples)")
        by_kind[kind] += t
        thunks[kind].add(name)
    print("traced time by operation kind (total ms, share, distinct thunks):")
    total = sum(by_kind.values())
    for k, t in by_kind.most_common(15):
        print(f"  {t / 1e3:9.1f} {100 * t / total:5.1f}% {len(thunks[k]):5d}  {k}")


def op_kinds(hlo: str) -> dict:
    """HLO instruction name -> the kind of JAX operation it comes from: "rng" for the
    threefry key splits and draws, else the last component of its op_name."""
    kinds = {}
    for line in hlo.split("\n"):
        m = re.match(r"^\s*(?:ROOT )?%(\S+) = .*op_name=\"([^\"]+)\"", line)
        if m:
            op = m.group(2)
            rng = any(w in op for w in ("threefry", "random_bits", "randint", "_uniform"))
            kinds[m.group(1)] = "rng" if rng else re.sub(r"\d+", "", op.split("/")[-1])
    return kinds


if __name__ == "__main__":
    main()
