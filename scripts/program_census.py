#!/usr/bin/env python3
"""What a planner program is made of: jaxpr equations of the bucket executable
``airec run`` compiles, counted by the repository file and function that emitted them
(innermost frame of this repository), and the call sites of the domain's step and
local move (each traced call site is a copy of the model in the program).
Program size drives compile time (``scripts/compile_profile.py``).

  python3 scripts/program_census.py --domain maintenance --planner pomcp --sims 1024
"""
import collections
import os
import sys

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None):
    from airec_jax.cli.args import Parser, add_cell_args, bucket_batch
    ap = Parser(description=__doc__.splitlines()[0])
    add_cell_args(ap)
    args = ap.parse_args(argv)

    import jax
    import jax.extend
    from jax._src import source_info_util

    from airec_jax.play import stream
    dom, cfg, knobs, keys, params, lanes, group = bucket_batch(args)
    jaxpr = jax.make_jaxpr(lambda k, p, kn: stream.run_stream.__wrapped__(
        dom, cfg, k, p, kn, lanes, group))(keys, params, knobs)
    by_file, by_fn, steps = collections.Counter(), collections.Counter(), collections.Counter()
    total = 0
    for eqn in _eqns(jaxpr.jaxpr, jax.extend.core.jaxprs_in_params):
        total += 1
        tb = eqn.source_info.traceback
        frames = [f for f in (source_info_util.user_frames(tb) if tb else [])
                  if os.path.abspath(f.file_name).startswith(ROOT + os.sep)]
        if not frames:
            continue
        f = frames[0]
        rel = os.path.relpath(f.file_name, ROOT)
        by_file[rel] += 1
        by_fn[f"{rel}:{f.function_name}"] += 1
        names = [g.function_name for g in frames]
        for target in ("step", "local_move"):   # the model's call sites
            hits = [i for i, n in enumerate(names) if n.split(".")[-1] == target]
            if hits:
                i = hits[0]
                steps[f"{target} < " + " < ".join(names[i + 1:i + 3])] += 1
                break
    print(f"{args.domain} {args.planner} sims={args.sims} (capacity "
          f"{cfg.num_simulations}) episodes={args.episodes}: {total} jaxpr equations")
    print("  by file: " + ", ".join(f"{k} {v}" for k, v in by_file.most_common(8)))
    print("  top functions:")
    for k, v in by_fn.most_common(12):
        print(f"    {v:6d} {k}")
    print(f"  Domain.step / local_move call sites ({len(steps)}), equations under each:")
    for k, v in steps.most_common():
        print(f"    {v:6d} {k}")
    return 0


def _eqns(jaxpr, subs):
    for eqn in jaxpr.eqns:
        yield eqn
        for sub in subs(eqn.params):
            yield from _eqns(sub, subs)


if __name__ == "__main__":
    raise SystemExit(main())
