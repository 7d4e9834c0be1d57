#!/usr/bin/env python3
"""Any XLA flag on one cell: our executable as it compiles today against the same with
extra ``XLA_FLAGS``, each side in its own process, same core.

XLA reads ``XLA_FLAGS`` once per process, and a process's first compile pays one-time set-up,
so the sides run in fresh subprocesses (one CPU device, no compilation cache) and
alternate ``--rounds`` times. Each compiles ``stream.run_stream`` for the cell's batch,
times ``--repeats`` runs and keeps the fastest, counts the while loops XLA hoisted into
small calls (:mod:`airec_jax.xla.xla_flags`), and hashes every output array. Prints each
round, then the fastest of each side and whether every output is identical.

  taskset -c 0 python3 scripts/xla_flags_ab.py --flags=--xla_backend_optimization_level=1 --rounds 3
  taskset -c 0 python3 scripts/xla_flags_ab.py --flags=--xla_cpu_experimental_ynn_fusion_type= --domain maintenance --sims 1024 --episodes 32

Compile seconds vary by 20-30 % between processes on a shared machine: use several rounds.
Per-jit compiler options (not flags) are compared in one process by
``scripts/compile_profile.py --compare KEY=VALUE``.
"""
import argparse
import hashlib
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from airec_jax.cli.args import (Parser, add_cell_args, add_option_arg, fail,  # noqa: E402
                            positive_int)


def child(args):
    """One side: compile, time, count, hash; one JSON line on stdout."""
    import jax
    import numpy as np

    from airec_jax.play import stream
    from airec_jax.xla import xla_flags
    from airec_jax.cli.args import bucket_batch
    dom, cfg, knobs, keys, params, lanes, group = bucket_batch(args, lanes=args.lanes)
    t0 = time.perf_counter()
    compiled = stream.run_stream.lower(dom, cfg, keys, params, knobs, lanes, group).compile()
    compile_s = time.perf_counter() - t0
    hlo = compiled.as_text()
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(keys, params, knobs))
        runs.append(time.perf_counter() - t0)
    h = hashlib.sha1(b"".join(np.asarray(x).tobytes() for x in jax.tree.leaves(out)))
    print(json.dumps({"compile_s": compile_s, "run_s": min(runs), "hash": h.hexdigest(),
                      "loops": hlo.count(" while("), "hoisted": hlo.count("xla_cpu_small_call"),
                      "lanes": lanes, "flag": xla_flags.describe()}))


def run_sides(script, sides, rounds, repeats):
    """Run ``script --child ARGV`` once per side per round, the sides alternating; each
    side is (name, environment). Prints every run; returns {name: its fastest result}."""
    best = {}
    width = max(len(name) for name, _ in sides)
    for r in range(rounds):
        for side, env in sides:
            p = subprocess.run([sys.executable, script, "--child", *sys.argv[1:]], env=env,
                               capture_output=True, text=True)
            if p.returncode:
                sys.stderr.write(p.stderr[-4000:])
                fail(f"the {side} side failed (exit {p.returncode})")
            res = json.loads(p.stdout.strip().splitlines()[-1])
            print(f"round {r + 1} {side:{width}}: compile {res['compile_s']:6.1f} s, run "
                  f"{res['run_s']:7.3f} s (fastest of {repeats}), {res['lanes']} lanes, "
                  f"{res['hoisted']}/{res['loops']} loops hoisted; {res['flag']}", flush=True)
            prev = best.get(side)
            if prev is None or res["run_s"] < prev["run_s"]:
                best[side] = res
    return best


def main():
    ap = Parser(description=__doc__.splitlines()[0])
    add_cell_args(ap, sims=1024, episodes=32)
    add_option_arg(ap, "lanes", default=None)
    ap.add_argument("--flags", required=True,
                    help="the extra XLA_FLAGS of the second side, written --flags=--xla_NAME=VALUE "
                    "(several: quoted, space-separated)")
    ap.add_argument("--repeats", type=positive_int("repeats"), default=3, help="timed runs per side")
    ap.add_argument("--rounds", type=positive_int("rounds"), default=2, help="alternations")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    if not all(f.startswith("--xla_") for f in args.flags.split()):
        fail(f"--flags must be XLA flags (--xla_NAME=VALUE ...), got {args.flags!r}")
    from airec_jax.cli.args import build_cell
    build_cell(args)                    # bad input fails here, in one line
    base = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=1").strip()
    sides = (("base", base), ("flags", f"{base} {args.flags}"))
    best = run_sides(os.path.abspath(__file__),
                     [(side, dict(os.environ, XLA_FLAGS=flags)) for side, flags in sides],
                     args.rounds, args.repeats)
    a, b = best["base"], best["flags"]
    same = a["hash"] == b["hash"]
    print(f"{args.domain} {args.planner} {args.sims} sims, {args.episodes} episodes, with "
          f"{args.flags}: run {a['run_s']:.3f} -> {b['run_s']:.3f} s "
          f"(base/flags {a['run_s'] / b['run_s']:.2f}); outputs "
          f"{'IDENTICAL' if same else 'DIFFERENT'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
