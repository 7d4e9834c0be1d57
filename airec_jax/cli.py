"""Command line: ``airec run | sweep | plot | bench``.

Bad input gives one line on stderr naming the parameter and the allowed values, exit 2.
"""
from __future__ import annotations

import argparse
import sys

from airec_jax.config import BELIEF_UPDATES, PLANNERS, SHAPING_MODES, ConfigError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _fail(msg):
    sys.stderr.write(f"airec: error: {msg}\n")
    raise SystemExit(2)


def add_planner_args(p):
    p.add_argument("--planner", default="pomcp", help=f"one of {', '.join(PLANNERS)}")
    p.add_argument("--particles", type=int, default=None,
                   help="belief size (default: = sims)")
    p.add_argument("--belief-update", default="tree", help=", ".join(BELIEF_UPDATES))
    p.add_argument("--shaping-mode", default="incremental", help=", ".join(SHAPING_MODES))
    p.add_argument("--exploration", type=float, default=None,
                   help="UCB constant (default: the domain's reward range)")
    p.add_argument("--alpha", type=float, default=None, help="PGS shaping scale (10)")
    p.add_argument("--tau", type=float, default=None, help="IRE threshold (-6)")
    p.add_argument("--gamma-f", type=float, default=None, help="IRE feature discount (0.5)")
    p.add_argument("--kappa", type=float, default=None, help="IRE never-tried value (-8)")
    p.add_argument("--n-power", type=float, default=None, help="IRE power (2)")
    p.add_argument("--shaping-discount", type=float, default=None,
                   help="gamma_phi of --shaping-mode exact (1)")
    p.add_argument("--parallel-sims", type=int_arg("parallel-sims", 1), default=1,
                   help="W simulations per tree at once (virtual visits); 1 = sequential")
    p.add_argument("--rollout-burst", type=int_arg("rollout-burst", 1), default=None,
                   help="rollout steps per lane iteration (default: the domain's; with "
                        "--parallel-sims 1 results do not depend on it)")
    p.add_argument("--no-shaping", action="store_true", help="ablation: switch shaping off")
    p.add_argument("--no-pgs-rollout", action="store_true",
                   help="ablation: uniform rollouts")


def add_lanes_arg(p):
    p.add_argument("--lanes", type=int_arg("lanes", 1), default=None,
                   help="search lanes per device (default: from the episode count; "
                        "results do not depend on it)")


def planner_options(args) -> dict:
    opts = dict(belief_update=args.belief_update, shaping_mode=args.shaping_mode,
                exploration=args.exploration, alpha=args.alpha, tau=args.tau,
                gamma_f=args.gamma_f, kappa=args.kappa, n_power=args.n_power,
                shaping_discount=args.shaping_discount)
    if args.parallel_sims != 1:
        opts["parallel_sims"] = args.parallel_sims
    if args.rollout_burst is not None:
        opts["rollout_burst"] = args.rollout_burst
    if args.no_shaping:
        opts["shaping"] = False
    if args.no_pgs_rollout:
        opts["pgs_rollout"] = False
    return opts


def cmd_run(args):
    from airec_jax.runner import run_cell
    try:
        res = run_cell(args.domain, args.setting, args.planner, args.sims, args.episodes,
                       args.seed, particles=args.particles, return_traces=args.traces,
                       lanes=args.lanes, **planner_options(args))
    except ConfigError as e:
        _fail(str(e))
    print(f"{res['domain']}/{res['setting']} {res['planner']} sims={res['sims']} "
          f"episodes={res['episodes']} seed={res['seed']}")
    print(f"  discounted return   {res['discounted_return_mean']:8.3f} +- "
          f"{res['discounted_return_se']:.3f}")
    print(f"  undiscounted return {res['undiscounted_return_mean']:8.3f} +- "
          f"{res['undiscounted_return_se']:.3f}")
    print(f"  terminal {res['terminal_fraction']:.2f}  mean steps {res['mean_steps']:.1f}  "
          f"belief emptied in {res['belief_empty_episodes']} episode(s)")
    print(f"  {res['wall_seconds']:.1f} s run ({res['sims_per_second']:.0f} sims/s), "
          f"{res['compile_seconds']:.1f} s compile, {res['device']}")
    if args.json:
        from airec_jax.io import write_json_atomic
        write_json_atomic(args.json, res)
        print(f"  wrote {args.json}")


def int_arg(name, minimum):
    """argparse type: an integer >= minimum, with a one-line message naming ``name``."""
    what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
    if minimum == 0:
        what = "a non-negative integer"

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {v}")
        return v
    return parse


def positive_int(name):
    return int_arg(name, 1)


nonneg_int = int_arg("seed", 0)


def make_parser():
    from airec_jax import registry
    parser = _Parser(prog="airec", description=__doc__)
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("run", help="play E seeded episodes with one planner and budget")
    p.add_argument("--domain", required=True, help=", ".join(registry.domain_names()))
    p.add_argument("--setting", default=None, help="e.g. low/medium/high for maintenance")
    add_planner_args(p)
    p.add_argument("--sims", type=positive_int("sims"), default=1024)
    p.add_argument("--episodes", type=positive_int("episodes"), default=100)
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--json", default=None, help="write the summary JSON here")
    p.add_argument("--traces", action="store_true", help="include per-step traces in JSON")
    add_lanes_arg(p)
    p.set_defaults(func=cmd_run)

    try:
        from airec_jax import sweep_cli
        sweep_cli.add_commands(sub, positive_int)
    except ImportError:
        pass
    try:
        from airec_jax import bench
        bench.add_command(sub, positive_int, add_planner_args, planner_options)
    except ImportError:
        pass
    return parser


def main(argv=None):
    from airec_jax.runner import use_all_cpu_cores
    try:
        use_all_cpu_cores()
    except ConfigError as e:
        _fail(str(e))
    parser = make_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    main()
