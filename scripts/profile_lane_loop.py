#!/usr/bin/env python3
"""Where the time of the streaming runner goes (issue #5): XLA thunks per loop iteration.

On a CPU the lane loop is dispatch-bound: every iteration runs one XLA thunk per fusion,
copy, scatter or nested loop, and with a few lanes per device each thunk does little
work. This script compiles ``stream.run_stream`` for one domain on one device and prints,
for every ``while`` loop of the program, how many thunks its body runs per iteration
(the innermost big one is the lane step), and optionally the hottest thunks of a short
profiled run (``--trace``; the profiler adds about 1 us per thunk, so read it as ratios).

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

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

from airec_jax import stream  # noqa: E402
from airec_jax.args import Parser, add_cell_args, add_option_arg, bucket_batch  # noqa: E402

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
    add_option_arg(ap, "rollout_burst")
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
    print("hottest thunks (total ms, calls, us per call):")
    for name, t in tot.most_common(25):
        print(f"  {t / 1e3:9.1f} {cnt[name]:8d} {t / cnt[name]:7.2f}  {name[:70]}")


if __name__ == "__main__":
    main()
