#!/usr/bin/env python3
"""What the random draws cost in a simulated step: ``scripts/step_cost.py`` run twice,
with the planner's threefry as it is (20 rounds) and cut to ``--rounds`` rounds.

An experiment, not a planner option: with fewer rounds the "random" numbers are another
(weaker) stream, so the episodes differ, but each run divides its own time by its own
counted steps (step_cost counts them with the same lowering in the same process), so the
two ns-per-step figures compare like with like. The difference bounds what a cheaper
random stream could buy (the cut keeps some of the cost: ``--rounds`` rounds and the key
handling). PGS and RAGE episodes change more than POMCP's under the cut (their look-ahead
reads the draws), so read their figure as a rough share.

  python3 scripts/rng_share.py --cells maintenance-pomcp,maintenance-rage --episodes 20 \\
      --clock cpu --rounds 4

Each setting runs in its own process (the round count is process-wide): the full rounds
first, then the cut, ``--repeats`` times alternating; the fastest of each is kept.
``--rng threefry13`` cuts that generator (13 rounds) instead. Arguments this script does
not know are step_cost's and go to every run (e.g. ``--cells rocksample-pomcp --rollout
preferred``); step_cost's ``--json`` and ``--cpp`` are refused (every run would overwrite
the one file, or rerun the C++ for nothing).
"""
import argparse
import os
import re
import runpy
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEP_COST = os.path.join(ROOT, "scripts", "step_cost.py")
_ROW = re.compile(r"^(\S+): .* ours ([\d.]+) s = ([\d.]+) ns per step", re.M)


def full_rounds(name: str) -> int:
    sys.path.insert(0, ROOT)
    from airec_jax import rng
    return rng.ROUNDS[name]


def cut_threefry(rounds: int, name: str = "threefry") -> None:
    """Make the planner's generator ``name`` (:mod:`airec_jax.rng`, which computes every
    planner random number) run its block at ``rounds`` rounds in this process."""
    sys.path.insert(0, ROOT)
    from airec_jax import rng
    if rng.impl.cache_info().currsize:
        raise RuntimeError("cut_threefry must run before the first planner program")
    rng.ROUNDS[name] = rounds


def child(rounds: int, argv, name: str = "threefry") -> None:
    if rounds < full_rounds(name):
        cut_threefry(rounds, name)
    sys.argv = [STEP_COST, *argv]
    runpy.run_path(STEP_COST, run_name="__main__")


def main():
    ap = argparse.ArgumentParser(prog="rng_share", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", default="maintenance-pomcp,maintenance-rage")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="cpu")
    ap.add_argument("--rounds", type=int, default=4,
                    help="rounds in the cut run (1..19 for threefry, JAX's 20; 1..12 for "
                         "threefry13)")
    ap.add_argument("--rng", choices=("threefry", "threefry13"), default="threefry",
                    help="the generator timed and cut (step_cost's --rng)")
    ap.add_argument("--repeats", type=int, default=2,
                    help="alternating runs of each setting (fastest kept)")
    ap.add_argument("--child-rounds", type=int, default=None, help=argparse.SUPPRESS)
    args, rest = ap.parse_known_args()
    if args.child_rounds is not None:
        # The options this parser took are step_cost's too: hand them on.
        return child(args.child_rounds, ["--cells", args.cells, "--episodes",
                                         str(args.episodes), "--clock", args.clock,
                                         "--repeats", str(args.repeats), "--rng", args.rng,
                                         *rest], args.rng)
    full = full_rounds(args.rng)
    if not 1 <= args.rounds < full:
        ap.error(f"--rounds must be in 1..{full - 1} for {args.rng}, got {args.rounds}")
    for flag in ("--json", "--cpp"):
        if any(a == flag or a.startswith(flag + "=") for a in rest):
            ap.error(f"{flag} is not taken here (every timed run would "
                     f"{'overwrite the one file' if flag == '--json' else 'rerun the C++'})")
    if args.episodes < 1 or args.repeats < 1:
        ap.error("--episodes and --repeats must be positive integers")
    best = {}
    for rep in range(args.repeats):
        for rounds in (full, args.rounds):
            cmd = [sys.executable, os.path.abspath(__file__), "--child-rounds", str(rounds),
                   "--cells", args.cells, "--episodes", str(args.episodes), "--clock",
                   args.clock, "--rng", args.rng, "--repeats", "2", "--phases", "",
                   "--no-plan-latency", *rest]
            # (--repeats 2 here: step_cost's own fastest of two, inside each child; the
            # arguments this parser does not know, e.g. --rollout preferred, are
            # step_cost's: a run that dropped them timed another cell)
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                sys.exit(f"rng_share: step_cost failed ({rounds} rounds): "
                         f"{(res.stderr.strip().splitlines() or ['?'])[-1]}")
            for cell, _, ns in _ROW.findall(res.stdout):
                key = (cell, rounds)
                best[key] = min(best.get(key, float("inf")), float(ns))
                print(f"repeat {rep + 1}: {rounds:2d} rounds  {cell}: {float(ns):.1f} ns "
                      "per step", flush=True)
    print(f"\nns per simulated step ({args.clock} clock, fastest of {args.repeats}); "
          f"{args.rng} at {full} rounds and cut to {args.rounds}")
    for cell in dict.fromkeys(c for c, _ in best):
        at_full, cut = best[(cell, full)], best[(cell, args.rounds)]
        print(f"  {cell:34s} {at_full:8.1f} {cut:8.1f}   "
              f"the cut saves {100 * (1 - cut / at_full):4.1f} %")


if __name__ == "__main__":
    main()
