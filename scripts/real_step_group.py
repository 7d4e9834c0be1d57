#!/usr/bin/env python3
"""The streaming runner's lanes and real-step group (K) side by side, in one process.

``stream.run_stream`` plays a cell on L lanes and, whenever some tree's search is
complete, takes up to K real steps at once (vmapped and masked, so each of those outer
iterations costs K real steps). This compiles the runner once per ``LxK`` pair, runs
them in turn ``--rounds`` times (the machine drifts: alternating keeps the pairs
comparable) and keeps each pair's fastest run, by wall time and by the process's CPU
time (on a machine shared with other work the CPU time is the steadier figure); every
pair's episodes must be identical (results do not depend on lanes or group), else it
exits 1.

  taskset -c 0 python3 scripts/real_step_group.py --domain maintenance --sims 1024 \\
      --episodes 100 --pairs 8x4,8x1
  python3 scripts/real_step_group.py --domain assembly --sims 8192 --episodes 10 --pairs 8x4,8x1,4x1

Prints one line per pair (fastest wall and CPU seconds, each as a ratio to the first
pair) and whether the outputs were identical.
"""
import os
import sys
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from airec_jax.cli.args import Parser, add_cell_args, fail, positive_int  # noqa: E402


def pairs_arg(text):
    out = []
    for part in text.split(","):
        lanes, _, group = part.partition("x")
        if not (lanes.isdigit() and group.isdigit() and int(lanes) > 0 and int(group) > 0):
            fail(f"--pairs: {part!r} is not LANESxGROUP with two positive integers "
                 f"(e.g. 8x4,8x1)")
        if int(group) > int(lanes):
            fail(f"--pairs: {part!r} has a group above its lanes (the group is at most L)")
        out.append((int(lanes), int(group)))
    return out


def main(argv=None):
    ap = Parser(prog="real_step_group", description=__doc__)
    add_cell_args(ap, sims=1024, episodes=100)
    ap.add_argument("--pairs", default="8x4,8x1", help="LANESxGROUP pairs, comma-separated")
    ap.add_argument("--rounds", type=positive_int("rounds"), default=3,
                    help="runs of every pair, in turn")
    args = ap.parse_args(argv)
    pairs = pairs_arg(args.pairs)
    if max(lanes for lanes, _ in pairs) > args.episodes:
        fail(f"--pairs: lanes above --episodes {args.episodes}")

    import jax
    import numpy as np
    from airec_jax.cli.args import bucket_batch
    from airec_jax.play import stream

    dom, cfg, knobs, keys, params, _, _ = bucket_batch(args)
    compiled = {}
    for pair in pairs:
        t0 = time.perf_counter()
        compiled[pair] = stream.run_stream.lower(dom, cfg, keys, params, knobs, *pair).compile()
        print(f"compiled {pair[0]}x{pair[1]} in {time.perf_counter() - t0:.1f} s", flush=True)
    best = dict.fromkeys(pairs, float("inf"))
    cpu = dict.fromkeys(pairs, float("inf"))
    ref, same = None, True
    for _ in range(args.rounds):
        for pair, exe in compiled.items():
            t0, c0 = time.perf_counter(), time.process_time()
            out = jax.block_until_ready(exe(keys, params, knobs))
            best[pair] = min(best[pair], time.perf_counter() - t0)
            cpu[pair] = min(cpu[pair], time.process_time() - c0)
            leaves = [np.asarray(x) for x in jax.tree.leaves(out)]
            if ref is None:
                ref = leaves
            same &= all(np.array_equal(a, b) for a, b in zip(ref, leaves))
    base, cbase = best[pairs[0]], cpu[pairs[0]]
    print(f"{args.domain} {args.setting or 'default'} {args.planner} {args.sims} sims, "
          f"{args.episodes} episodes, fastest of {args.rounds} ({jax.default_backend()}):")
    for pair, t in best.items():
        print(f"  lanes {pair[0]:3d} group {pair[1]:2d}: wall {t:8.3f} s x{t / base:.2f}"
              f"   CPU {cpu[pair]:8.3f} s x{cpu[pair] / cbase:.2f}")
    print("outputs identical" if same else "OUTPUTS DIFFER")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
