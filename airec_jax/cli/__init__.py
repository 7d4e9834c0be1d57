"""Command line: ``airec run | sweep | plot | bench | view | fit``.

Bad input gives one line on stderr naming the parameter and the allowed values, exit 2.
The arguments and helpers shared by the subcommands live in :mod:`airec_jax.cli.args`.
"""
from __future__ import annotations

import sys

from airec_jax import __version__
from airec_jax.analysis import view
from airec_jax.cli import bench_cli, fit_cli, sweep_cli
from airec_jax.cli.args import (Parser, add_domain_args, add_planner_args, add_run_args, fail,
                            planner_options)
from airec_jax.options import ConfigError


def cmd_run(args):
    from airec_jax.play import runner
    from airec_jax.io import OutputError, check_output_file
    from airec_jax.play.runner import run_cell
    try:
        if args.json is not None:           # '' too: refused, not skipped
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
    if args.json is not None:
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


# What `airec --help` says (the module docstring is for developers).
DESCRIPTION = ("Online active intention recognition with POMCP and RAGE: play seeded "
               "episodes (run), grids of cells (sweep), their figures and Table 1 (plot), "
               "timings (bench), one episode drawn (view) and the worker model fitted from "
               "traces (fit). Bad input: one line naming the parameter, exit status 2.")


def make_parser():
    parser = Parser(prog="airec", description=DESCRIPTION)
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


def _exit_interrupted():
    """Exit 130 without the interpreter's finalisation. After a Ctrl-C that stopped an
    XLA compile midway, finalising the interpreter crashes (SIGSEGV: exit -11 instead of
    130, seen with and without this handler), so: the exit handlers (atexit: Ray's
    shutdown, JAX's own) run, the streams are flushed, then the process ends at once.
    Only for the process's own command line (``main()`` without ``argv``): a caller
    that passes ``argv`` in process gets SystemExit(130)."""
    import atexit
    import os
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(130)


# What is left after Ctrl-C, per command (main's one line).
INTERRUPTED = {
    "run": "nothing was written",
    "bench": "nothing was written",
    "fit": "nothing was written",
    "view": "the files listed above are complete; the others were not written",
    "sweep": "finished cells are kept, rerun the same command to resume",
    "plot": "the files listed above are complete; the others were not written",
}


def main(argv=None):
    import sys
    if not isinstance(sys.stdout, _QuietWhenClosed) and sys.stdout is not None:
        sys.stdout = _QuietWhenClosed(sys.stdout)
    from airec_jax.play.runner import use_all_cpu_cores
    try:
        use_all_cpu_cores()
    except ConfigError as e:
        fail(str(e))
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        status = args.func(args)
    except KeyboardInterrupt:
        # One line and the shell's status for SIGINT (128 + 2), for every command.
        # Nothing is half-written: every result file is written atomically
        # (airec_jax.io), so it is whole or absent.
        sys.stderr.write(f"airec: interrupted; {INTERRUPTED.get(args.command, '')}\n")
        if argv is None:
            _exit_interrupted()
        raise SystemExit(130)
    # The console script passes this to sys.exit: a command's own return value (fit
    # returns its result dict) must not become exit status 1 and a dump on stderr.
    return status if isinstance(status, int) and not isinstance(status, bool) else 0


if __name__ == "__main__":
    sys.exit(main())
