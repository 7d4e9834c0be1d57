"""Command-line building blocks shared by the subcommands (run, bench, sweep, plot).

The parser class whose errors are one line with exit 2, :func:`fail` for the same kind
of error found after parsing, integer argument types, and the arguments generated from
the option table of :mod:`airec_jax.options` (with their help, every default shown).
Below :mod:`airec_jax.cli`, :mod:`airec_jax.bench.bench` and :mod:`airec_jax.cli.sweep_cli`, which
all import it; it imports none of them (and no jax: ``airec --help`` stays fast).
"""
from __future__ import annotations

import argparse
import sys

from airec_jax.options import OPTIONS, int_problem, role


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def fail(msg, code=2):
    """One ``airec: error:`` line on stderr, then exit (2: bad input)."""
    sys.stderr.write(f"airec: error: {msg}\n")
    raise SystemExit(code)


def int_arg(name, minimum, maximum=None, why=""):
    """argparse type: an integer in [minimum, maximum], with a one-line message naming
    ``name`` (``why``: what the maximum is for)."""
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            v = text
        problem = int_problem(name, v, minimum, maximum, why)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return v
    return parse


def positive_int(name):
    return int_arg(name, 1)


def option_help(opt) -> str:
    text = f"ablation: switch off {opt.help}" if opt.kind == "flag" else opt.help
    if opt.kind == "choice":
        text += f"; one of {', '.join(opt.choices)}"
    shown = opt.shown_default()
    return f"{text} (default: {shown})" if shown else text


def add_option_arg(p, name, **overrides):
    """The argument of option ``name`` (its flag, type and help from the table); for an
    option with a None default, argparse's default is None (= unset)."""
    opt = OPTIONS[name]
    kw = dict(default=opt.default, help=option_help(opt))
    if opt.kind == "int":
        kw["type"] = int_arg(opt.flag[2:], opt.minimum, opt.maximum, opt.maximum_why)
    elif opt.kind == "float":
        kw["type"] = float
    if opt.kind == "flag":
        p.add_argument("--no-" + opt.flag[2:], dest=opt.name, action="store_const",
                       const=False, **dict(kw, **overrides))
    else:
        p.add_argument(opt.flag, **dict(kw, **overrides))


def add_domain_args(p):
    from airec_jax.model import registry
    p.add_argument("--domain", required=True,
                   help=", ".join(registry.domain_names()) + ", or your own as "
                   "package.module:ClassName (imported from the current folder or "
                   "sys.path; see docs/domains.md)")
    p.add_argument("--setting", default=None,
                   help="e.g. low/medium/high for maintenance; a user domain's settings() "
                   "names (default: the domain's)")


def add_planner_args(p):
    """Every grid, static and traced option. The grid ones (planner, sims, particles)
    carry the table's default; the others default to None here (= not given: the
    table's default applies downstream), so ``planner_options`` passes only what the
    user gave, and the help still shows each default."""
    for opt in role("grid") + role("static") + role("traced"):
        if opt.role == "grid":
            add_option_arg(p, opt.name)
        else:
            add_option_arg(p, opt.name, default=None)


def add_cell_args(p, sims=None, episodes=None):
    """--domain (default maintenance), --setting, --planner, --sims, --episodes, --rng,
    --rollout (POMCP's uniform or preferred rollouts) and --rollout-burst (a schedule:
    with one simulation per tree at a time, the same episodes at every value) for the
    measurement scripts, validated by the option table (defaults: ``sims``, ``episodes``
    or the table's). ``--rollout`` is spelled out here, not left to argparse's prefix
    match: without it ``--rollout preferred`` read as ``--rollout-burst preferred``."""
    p.add_argument("--domain", default="maintenance")
    p.add_argument("--setting", default=None)
    add_option_arg(p, "planner")
    add_option_arg(p, "sims", **({} if sims is None else {"default": sims}))
    add_option_arg(p, "episodes", **({} if episodes is None else {"default": episodes}))
    add_option_arg(p, "rng")
    add_option_arg(p, "rollout")
    add_option_arg(p, "rollout_burst")


def build_cell(args, **options):
    """``runner.build`` of the cell named by :func:`add_cell_args`'s arguments; a bad
    name or value is one line and exit 2."""
    from airec_jax.config import ConfigError
    from airec_jax.play.runner import build
    for name in ("rng", "rollout", "rollout_burst"):
        if getattr(args, name, None) is not None:
            options.setdefault(name, getattr(args, name))
    try:
        return build(args.domain, args.setting, args.planner, args.sims, None, **options)
    except ConfigError as e:
        fail(str(e))


def bucket_batch(args, lanes=None, **options):
    """The batch ``airec run`` would play for :func:`add_cell_args`'s cell, on its capacity
    bucket's executable (seed 0): (domain, cfg, knobs, keys, params, lanes, group), ready
    for ``stream.run_stream(domain, cfg, keys, params, knobs, lanes, group)``. ``lanes``:
    at most that many (default: the runner's choice for the episode count)."""
    import numpy as np

    from airec_jax.play import stream
    from airec_jax.search import capacity
    from airec_jax.xla import cpu_rng
    from airec_jax.play.batch import batch_keys
    from airec_jax.play.runner import batched_params
    cpu_rng.apply()
    spec, cfg, knobs = build_cell(args, **options)
    dom = spec.domain
    cfg, knobs = capacity.shared(dom, cfg, knobs)
    params = batched_params(dom, spec.params, args.episodes)
    keys = batch_keys(0, np.arange(args.episodes))
    lanes = stream.default_lanes(args.episodes) if lanes is None else min(lanes, args.episodes)
    return dom, cfg, knobs, keys, params, lanes, stream.default_group(lanes)


def add_run_args(p):
    """--episodes, --seed, --lanes (the ``run`` options)."""
    for opt in role("run"):
        add_option_arg(p, opt.name)


def planner_options(args) -> dict:
    """The static and traced options the user gave (grid and run options excluded)."""
    opts = {}
    for opt in role("static") + role("traced"):
        v = getattr(args, opt.name)
        if v is not None:
            opts[opt.name] = v
    return opts
