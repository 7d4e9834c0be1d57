#!/usr/bin/env python3
"""Cross-cell batching, measured: every setting of a domain at one planner and budget,
run cell by cell and then as one batch (``runner.evaluate_cells``, what ``airec sweep``
does by default), alternating, on one CPU device. Both executables are compiled before
timing; each timing is the fastest of ``--repeats``. Prints the seconds, the ratio and
whether every cell's episodes are bit-identical.

  python3 scripts/batch_cells_bench.py --domain maintenance --planner pomcp --sims 256 \\
      --episodes 100
"""
import os
import sys
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None):
    from airec_jax.cli.args import Parser, add_cell_args, fail, positive_int
    ap = Parser(description=__doc__.splitlines()[0])
    add_cell_args(ap, sims=256, episodes=100)
    ap.add_argument("--repeats", type=positive_int("repeats"), default=2)
    args = ap.parse_args(argv)
    if args.setting is not None:
        fail("--setting: this benchmark runs every setting of the domain; leave it out")

    import numpy as np

    from airec_jax.model import registry
    from airec_jax.options import ConfigError
    from airec_jax.play.runner import device_name, evaluate, evaluate_cells
    try:
        settings = registry.setting_names(args.domain)
        reqs = [dict(domain=args.domain, setting=s, planner=args.planner, sims=args.sims,
                     episodes=args.episodes, seed=0) for s in settings]
        evaluate_cells(reqs)                                     # compile, both shapes
        evaluate(**reqs[0])
    except (ConfigError, ValueError) as e:
        fail(str(e))
    single, batched, same = [], [], True
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        alone = [evaluate(**r) for r in reqs]
        single.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        together = evaluate_cells(reqs)
        batched.append(time.perf_counter() - t0)
        same &= all(np.array_equal(a.records[k], b.records[k])
                    for a, b in zip(alone, together) for k in a.records)
    s, b = min(single), min(batched)
    print(f"{args.domain} {args.planner} sims={args.sims}, settings {', '.join(settings)}, "
          f"{args.episodes} episodes each, {device_name()}, fastest of {args.repeats}")
    print(f"  cell by cell {s:.2f} s ({len(reqs)} batches of {args.episodes}, lanes "
          f"{alone[0].lanes_per_device}); one batch {b:.2f} s ({len(reqs) * args.episodes} "
          f"episodes, lanes {together[0].lanes_per_device})")
    print(f"  batched / cell by cell {b / s:.3f}; every episode bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
