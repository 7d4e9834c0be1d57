#!/usr/bin/env python3
"""What a capacity bucket costs: the same cell on an executable of its exact budget and on
its bucket's executable (airec_jax/search/capacity.py), alternating runs, one device.

  python3 scripts/capacity_overhead.py --domain maintenance --planner pomcp --sims 1024
  python3 scripts/capacity_overhead.py --domain maintenance --sims 2049   # worst case: 8x

Prints each executable's compile seconds and best wall time, their ratio, and whether the
episodes are bit-identical (they must be).
"""
from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None):
    from airec_jax.cli.args import Parser, add_cell_args, add_option_arg, build_cell, positive_int
    p = Parser(description=__doc__.splitlines()[0])
    add_cell_args(p)
    p.add_argument("--repeats", type=positive_int("repeats"), default=3)
    add_option_arg(p, "seed")
    args = p.parse_args(argv)

    import jax
    import numpy as np

    from airec_jax.play import stream
    from airec_jax.search import capacity
    from airec_jax.play.batch import batch_keys
    from airec_jax.play.runner import batched_params, enable_compilation_cache

    enable_compilation_cache()
    spec, cfg, knobs = build_cell(args)
    dom = spec.domain
    params = batched_params(dom, spec.params, args.episodes)
    keys = batch_keys(args.seed, np.arange(args.episodes))
    lanes = stream.default_lanes(args.episodes, "cpu")
    group = stream.default_group(lanes)
    exec_cfg, exec_knobs = capacity.shared(dom, cfg, knobs)

    def compiled(c, kn):
        fn = jax.jit(lambda k, pp, kk: stream.run_stream.__wrapped__(dom, c, k, pp, kk, lanes,
                                                                    group))
        t0 = time.perf_counter()
        exe = fn.lower(keys, params, kn).compile()
        return exe, time.perf_counter() - t0

    runs = {"exact": (*compiled(cfg, knobs), knobs),
            "bucket": (*compiled(exec_cfg, exec_knobs), exec_knobs)}
    best, results = {}, {}
    for _ in range(args.repeats):
        for name, (exe, _, kn) in runs.items():
            t0 = time.perf_counter()
            results[name] = jax.block_until_ready(exe(keys, params, kn))
            wall = time.perf_counter() - t0
            best[name] = min(best.get(name, wall), wall)
    same = all(np.array_equal(np.asarray(results["exact"][f]), np.asarray(results["bucket"][f]))
               for f in ("discounted_return", "actions", "observations", "steps"))
    print(f"{dom.name} {args.planner} sims={args.sims} episodes={args.episodes} "
          f"lanes={lanes} device={jax.devices()[0].platform}")
    for name, (_, comp, _) in runs.items():
        n = cfg.num_simulations if name == "exact" else exec_cfg.num_simulations
        print(f"  {name:6s} capacity {n:7d}: compile {comp:6.1f} s, best of "
              f"{args.repeats} {best[name]:7.2f} s")
    print(f"  bucket / exact wall time: {best['bucket'] / best['exact']:.3f}; "
          f"episodes bit-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
