"""``airec bench`` (registered by ``cli.make_parser``): one throughput measurement of
:mod:`airec_jax.bench.bench`, printed and optionally written as JSON.

Imports stay light here (no jax) so that ``airec --help`` is fast.
"""
from __future__ import annotations

import json

from airec_jax.cli.args import (add_domain_args, add_planner_args, add_run_args, fail,
                            planner_options, positive_int)
from airec_jax.options import ConfigError

MODES = ("episodes", "search")


def add_command(sub):
    p = sub.add_parser("bench", help="measure simulations per second")
    add_domain_args(p)
    add_planner_args(p)
    add_run_args(p)
    p.add_argument("--mode", default="episodes",
                   help="episodes (full batch) or search (default: episodes)")
    p.add_argument("--repeats", type=positive_int("repeats"), default=1,
                   help="timed runs, the fastest kept (default: 1)")
    p.add_argument("--json", default=None, help="write the result JSON here")
    p.add_argument("--lockstep", action="store_true",
                   help="time the lock-step baseline runner instead of the streaming one")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args):
    opts = planner_options(args)
    try:
        if args.particles is not None:
            raise ConfigError("--particles is not supported by bench")
        if args.mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(MODES)}; got {args.mode!r}")
        if args.json is not None:           # '' too: refused, not skipped
            from airec_jax.io import check_output_file
            check_output_file(args.json, "--json")
        from airec_jax.play import runner
        runner.check_run(args.domain, args.setting, args.planner, args.sims,
                            args.episodes, None, args.lanes, **opts)
        from airec_jax.bench.bench import bench_episodes, bench_search
        if args.mode == "episodes":
            res = bench_episodes(args.domain, args.setting, args.planner, args.sims,
                                 args.episodes, args.seed, args.repeats, args.lanes,
                                 args.lockstep, **opts)
        else:
            res = bench_search(args.domain, args.setting, args.planner, args.sims,
                               args.episodes, args.seed, **opts)
    except ConfigError as e:
        fail(str(e))
    print(json.dumps(res, indent=1))
    if args.json is not None:
        from airec_jax.io import OutputError, write_json_atomic
        try:
            write_json_atomic(args.json, res)
        except OutputError as e:
            fail(str(e), code=1)
