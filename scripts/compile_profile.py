#!/usr/bin/env python3
"""Where a compile goes: trace/lower seconds, XLA seconds and the program's size, for the
bucket executable ``airec run`` would compile (one CPU device, empty cache or not: the
persistent cache is not used here).

  python3 scripts/compile_profile.py --domain maintenance --planner pomcp --sims 1024

Prints the lowering and compile seconds, StableHLO and optimised-HLO line counts, the
number of fusions and computations, and the most frequent StableHLO ops.
``--compare-emitters`` also compiles with XLA's default (MLIR) CPU fusion emitters, runs
both executables once and prints their compile and run seconds and whether every output
is bit-identical (:mod:`airec_jax.xla_options` explains the choice).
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
    from airec_jax.args import Parser, add_cell_args, add_option_arg, bucket_batch
    ap = Parser(description=__doc__.splitlines()[0])
    add_cell_args(ap)
    add_option_arg(ap, "lanes", default=8)
    ap.add_argument("--compare-emitters", action="store_true",
                    help="also compile with XLA's default CPU fusion emitters; run both "
                         "once and compare compile seconds, run seconds and results")
    args = ap.parse_args(argv)

    from airec_jax import stream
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
    if args.compare_emitters:
        _compare_emitters(low, comp, (keys, params, knobs), t2 - t1)
    return 0


def _compare_emitters(low, ours, args, ours_s):
    """Compile ``low`` again with XLA's default options; time one run of each; compare."""
    import jax
    import numpy as np

    from airec_jax import xla_options
    t0 = time.perf_counter()
    default = low.compile(compiler_options={"xla_cpu_use_fusion_emitters": True})
    default_s = time.perf_counter() - t0
    outs, run_s = [], []
    for exe in (ours, default):
        t0 = time.perf_counter()
        outs.append(jax.block_until_ready(exe(*args)))
        run_s.append(time.perf_counter() - t0)
    same = all(np.array_equal(np.asarray(a), np.asarray(b))
               for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1])))
    print(f"  ours {xla_options.compiler_options() or 'XLA defaults'}: XLA compile "
          f"{ours_s:.1f} s, run {run_s[0]:.2f} s")
    print(f"  XLA default emitters: XLA compile {default_s:.1f} s, run {run_s[1]:.2f} s")
    print(f"  compile ratio ours/default {ours_s / default_s:.2f}, run ratio "
          f"{run_s[0] / run_s[1]:.2f}; results bit-identical: {same}")


if __name__ == "__main__":
    raise SystemExit(main())
