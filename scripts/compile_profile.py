#!/usr/bin/env python3
"""Where a compile goes: trace/lower seconds, XLA seconds and the program's size, for the
bucket executable ``airec run`` would compile (one CPU device, empty cache or not: the
persistent cache is not used here).

  python3 scripts/compile_profile.py --domain maintenance --planner pomcp --sims 1024

Prints the lowering and compile seconds, StableHLO and optimised-HLO line counts, the
number of fusions and computations, and the most frequent StableHLO ops.
``--compare KEY=VALUE`` (repeatable) also compiles the program with those compiler options
in place of ours, runs both executables ``--repeats`` times and prints their compile
seconds, fastest runs and whether every output is bit-identical
(:mod:`airec_jax.xla.xla_options` explains our choice). Ours compiles first and pays the
process's one-time compiler set-up, and compile seconds on a shared machine vary by 20-30 %
between runs: trust the bit-identity and the run ratio, and compare compile seconds
across several processes.

  python3 scripts/compile_profile.py --domain maintenance --compare xla_backend_optimization_level=3
  python3 scripts/compile_profile.py --compare-emitters     # = --compare xla_cpu_use_fusion_emitters=true
"""
import collections
import os
import re
import sys
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None):
    from airec_jax.cli.args import (Parser, add_cell_args, add_option_arg, bucket_batch,
                                positive_int)
    ap = Parser(description=__doc__.splitlines()[0])
    add_cell_args(ap)
    add_option_arg(ap, "lanes", default=8)
    ap.add_argument("--compare", action="append", default=[], metavar="KEY=VALUE",
                    type=_option, help="also compile with this XLA compiler option in place "
                    "of ours (repeatable); run both and compare compile seconds, run "
                    "seconds and results")
    ap.add_argument("--compare-emitters", action="store_true",
                    help="the same as --compare xla_cpu_use_fusion_emitters=true")
    ap.add_argument("--repeats", type=positive_int("repeats"), default=1,
                    help="timed runs of each side (the fastest counts)")
    args = ap.parse_args(argv)
    if args.compare_emitters:
        args.compare.append(("xla_cpu_use_fusion_emitters", True))

    from airec_jax.play import stream
    dom, cfg, knobs, keys, params, lanes, group = bucket_batch(args, lanes=args.lanes)
    t0 = time.perf_counter()
    low = stream.run_stream.lower(dom, cfg, keys, params, knobs, lanes, group)
    t1 = time.perf_counter()
    text = low.as_text()
    comp = low.compile()
    t2 = time.perf_counter()
    hlo = comp.as_text()
    print(f"{args.domain} {args.planner} sims={args.sims} (capacity {cfg.num_simulations}) "
          f"episodes={args.episodes} lanes={lanes}")
    print(f"  trace+lower {t1 - t0:.1f} s, XLA compile {t2 - t1:.1f} s")
    fusions = len(re.findall(r"= \S+ fusion\(", hlo))
    comps = len(re.findall(r"^\S.*\{$", hlo, re.M))
    print(f"  StableHLO lines {text.count(chr(10))}; optimised HLO lines {hlo.count(chr(10))}, "
          f"fusions {fusions}, computations {comps}")
    ops = collections.Counter(re.findall(r"stablehlo\.(\w+)", text))
    print("  most frequent ops: " + ", ".join(f"{k} {v}" for k, v in ops.most_common(12)))
    if args.compare:
        _compare(low, comp, (keys, params, knobs), t2 - t1, dict(args.compare), args.repeats)
    return 0


def _option(text):
    """``KEY=VALUE`` -> (key, value); true/false and integers become bool and int."""
    import argparse
    key, sep, value = text.partition("=")
    if not sep or not key.startswith("xla_"):
        raise argparse.ArgumentTypeError(f"expected xla_OPTION=VALUE, got {text!r}")
    low = value.lower()
    if low in ("true", "false"):
        return key, low == "true"
    try:
        return key, int(value)
    except ValueError:
        return key, value


def _compare(low, ours, args, ours_s, overrides, repeats):
    """Compile ``low`` again with ``overrides`` on top of our options; time both; compare."""
    import jax
    import numpy as np

    from airec_jax.xla import xla_options
    t0 = time.perf_counter()
    other = low.compile(compiler_options=overrides)
    other_s = time.perf_counter() - t0
    outs, run_s = [], []
    for exe in (ours, other):
        times = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            out = jax.block_until_ready(exe(*args))
            times.append(time.perf_counter() - t0)
        outs.append(out)
        run_s.append(min(times))
    same = all(np.array_equal(np.asarray(a), np.asarray(b))
               for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1])))
    other_desc = ", ".join(f"{k}={v}" for k, v in overrides.items())
    print(f"  ours ({xla_options.compiler_options() or 'XLA defaults'}): XLA compile "
          f"{ours_s:.1f} s, run {run_s[0]:.2f} s")
    print(f"  with {other_desc}: XLA compile {other_s:.1f} s, run {run_s[1]:.2f} s")
    print(f"  compile ratio ours/other {ours_s / other_s:.2f}, run ratio "
          f"{run_s[0] / run_s[1]:.2f}; results bit-identical: {same}")


if __name__ == "__main__":
    raise SystemExit(main())
