"""Command line: ``airec run | sweep | plot | bench``.

Bad input gives one line on stderr naming the parameter and the allowed values, exit 2.
The arguments and helpers shared by the subcommands live in :mod:`airec_jax.args`.
"""
from __future__ import annotations

import sys

from airec_jax import __version__, bench_cli, fit_cli, sweep_cli, view
from airec_jax.args import (Parser, add_domain_args, add_planner_args, add_run_args, fail,
                            planner_options)
from airec_jax.options import ConfigError


def cmd_run(args):
    from airec_jax import runner
    from airec_jax.io import OutputError, check_output_file
    from airec_jax.runner import run_cell
    try:
        if args.json:
            check_output_file(args.json, "--json")
        runner.check_run(args.domain, args.setting, args.planner, args.sims,
                            args.episodes, args.particles, args.lanes, args.traces,
                            **planner_options(args))
        res = run_cell(args.domain, args.setting, args.planner, args.sims, args.episodes,
                       args.seed, particles=args.particles, return_traces=args.traces,
                       lanes=args.lanes, log=_note, **planner_options(args))
    except ConfigError as e:
        fail(str(e))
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
        try:
            write_json_atomic(args.json, res)
        except OutputError as e:
            fail(str(e), code=1)
        print(f"  wrote {args.json}")


def _note(msg):
    """Progress notes go to stderr (stdout and --json stay the results)."""
    sys.stderr.write(f"airec: {msg}\n")
    sys.stderr.flush()


def make_parser():
    parser = Parser(prog="airec", description=__doc__)
    parser.add_argument("--version", action="version", version=f"airec-jax {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    sub.required = True

    p = sub.add_parser("run", help="play E seeded episodes with one planner and budget")
    add_domain_args(p)
    add_planner_args(p)
    add_run_args(p)
    p.add_argument("--json", default=None, help="write the summary JSON here")
    p.add_argument("--traces", action="store_true", help="include per-step traces in JSON")
    p.set_defaults(func=cmd_run)

    sweep_cli.add_commands(sub)
    bench_cli.add_command(sub)
    view.add_view_parser(sub)
    fit_cli.add_fit_parser(sub)
    return parser


class _QuietWhenClosed:
    """stdout that stops printing, instead of killing the command, once its reader has
    gone (``airec sweep ... | head -3``): the work goes on and its files are written."""

    def __init__(self, stream):
        self._stream, self._closed = stream, False

    def _guard(self, fn, *a):
        if self._closed:
            return None
        try:
            return fn(*a)
        except (BrokenPipeError, ValueError):
            self._closed = True
            try:                    # let the interpreter's last flush find a sink
                import os
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self._stream.fileno())
            except (OSError, ValueError):
                pass
            return None

    def write(self, text):
        self._guard(self._stream.write, text)
        return len(text)

    def flush(self):
        self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None):
    import sys
    if not isinstance(sys.stdout, _QuietWhenClosed) and sys.stdout is not None:
        sys.stdout = _QuietWhenClosed(sys.stdout)
    from airec_jax.runner import use_all_cpu_cores
    try:
        use_all_cpu_cores()
    except ConfigError as e:
        fail(str(e))
    parser = make_parser()
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    main()
