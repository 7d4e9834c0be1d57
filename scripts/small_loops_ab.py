#!/usr/bin/env python3
"""The XLA small-loop flag (airec_jax/xla/xla_flags.py) on and off, on the same cell, same core.

XLA reads its flags once per process, so each side runs in its own subprocess: it
compiles ``stream.run_stream`` for the cell's batch on one CPU device (no compilation
cache, so both compile from scratch), times ``--repeats`` runs and keeps the fastest,
and hashes every output array. The sides alternate ``--rounds`` times. Prints, per side,
the compile seconds and the fastest run, then the ratio (off / on) and whether the
outputs are identical.

  python3 scripts/small_loops_ab.py --domain maintenance --planner pomcp --sims 1024 --episodes 32
  taskset -c 0 python3 scripts/small_loops_ab.py --domain assembly --sims 8192 --episodes 8 --lanes 8
  python3 scripts/small_loops_ab.py --domain maintenance --planner rage --threshold 100000
"""
import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
# This process only starts the two sides: keep the flag out of the XLA_FLAGS they inherit.
USER_FLAGS = os.environ.get("XLA_FLAGS", "")
if "--child" not in sys.argv:
    os.environ["AIREC_XLA_SMALL_LOOPS"] = "0"

from airec_jax.cli.args import (Parser, add_cell_args, add_option_arg, fail,  # noqa: E402
                            positive_int)
from xla_flags_ab import child, run_sides  # noqa: E402  (scripts/, beside this one)

SIDES = (("off", "0"), ("on", "1"))


def main():
    ap = Parser(description=__doc__)
    add_cell_args(ap, sims=1024, episodes=32)
    add_option_arg(ap, "lanes", default=None)
    ap.add_argument("--repeats", type=positive_int("repeats"), default=5, help="timed runs per side")
    ap.add_argument("--rounds", type=positive_int("rounds"), default=1, help="off/on alternations")
    ap.add_argument("--threshold", type=positive_int("threshold"), default=None,
                    help="bytes for the 'on' side (default: airec_jax.xla.xla_flags.THRESHOLD)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args, rest = ap.parse_known_args()
    if rest:
        fail(f"unknown arguments {' '.join(rest)}")
    if args.child:
        return child(args)
    from airec_jax.xla import xla_flags
    if xla_flags.KEY in USER_FLAGS:
        fail(f"XLA_FLAGS already sets {xla_flags.KEY}: unset it to compare both sides")
    from airec_jax.cli.args import build_cell
    build_cell(args)                    # bad input fails here, in one line
    sides = []
    for side, value in SIDES:
        flags = (USER_FLAGS + " --xla_force_host_platform_device_count=1").strip()
        if side == "on" and args.threshold is not None:
            flags = xla_flags.with_threshold(flags, args.threshold)
        sides.append((side, dict(os.environ, AIREC_XLA_SMALL_LOOPS=value, XLA_FLAGS=flags)))
    best = run_sides(os.path.abspath(__file__), sides, args.rounds, args.repeats)
    off, on = best["off"], best["on"]
    print(f"{args.domain} {args.planner} {args.sims} sims, {args.episodes} episodes: "
          f"off {off['run_s']:.3f} s, on {on['run_s']:.3f} s, off/on {off['run_s'] / on['run_s']:.2f}; "
          f"outputs {'IDENTICAL' if off['hash'] == on['hash'] else 'DIFFERENT'}")
    if off["hash"] != on["hash"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
