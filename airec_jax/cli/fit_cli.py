"""``airec fit TRACES.json --domain maintenance``: maximum-likelihood worker expertise and
perception accuracy from recorded episodes (see :mod:`airec_jax.analysis.fit`).

Wire into cli.py's make_parser with ``fit_cli.add_fit_parser(sub)``; bad input gives one
line on stderr naming the parameter, exit 2.
"""
from __future__ import annotations

import sys

from airec_jax.options import ConfigError


def _fail(msg):
    sys.stderr.write(f"airec fit: error: {msg}\n")
    raise SystemExit(2)


def add_fit_parser(subparsers):
    p = subparsers.add_parser(
        "fit", help="estimate worker expertise and perception accuracy from traces")
    p.add_argument("traces", metavar="TRACES.json",
                   help="the JSON of airec run --traces --json PATH")
    p.add_argument("--domain", required=True, help="maintenance (the only fittable one)")
    p.add_argument("--labels", action="store_true",
                   help="also use the recorded true worker activity (a labelled data set)")
    p.add_argument("--json", default=None, help="write the estimates here")
    p.set_defaults(func=main_fit)
    return p


def main_fit(args):
    from airec_jax.analysis import fit
    from airec_jax.play.runner import device_name, enable_compilation_cache, git_commit
    from airec_jax.io import OutputError, check_output_file
    enable_compilation_cache()
    try:
        if args.json is not None:           # before the fit; '' too, not skipped
            check_output_file(args.json, "--json")
    except ConfigError as e:
        _fail(str(e))
    try:
        traces, doc = fit.load_traces(args.traces, args.domain)
        res = fit.fit_traces(traces, use_labels=args.labels)
    except fit.FitError as e:
        _fail(str(e))
    import jax
    out = {"expertise": res["expertise"], "accuracy": res["accuracy"],
           "episodes": res["episodes"], "steps": res["steps"], "labels": res["labels"],
           "loglik": res["loglik"], "covariance": res["covariance"],
           "iterations": res["iterations"], "domain": args.domain,
           "traces_file": args.traces,
           "traces_params": doc.get("params"), "jax_version": jax.__version__,
           "device": device_name(), "git_commit": git_commit()}
    for k in fit.PARAMS:
        print(f"{k:10s} {out[k]['estimate']:.4f} +- {out[k]['stderr']:.4f}")
    print(f"  {out['episodes']} episodes, {out['steps']} steps, log-likelihood "
          f"{out['loglik']:.2f}{', with activity labels' if args.labels else ''}")
    if args.json is not None:
        from airec_jax.io import write_json_atomic
        try:
            write_json_atomic(args.json, out)
        except OutputError as e:            # a full disk: one line, as run and bench
            sys.stderr.write(f"airec fit: error: {e}\n")
            raise SystemExit(1)
        print(f"  wrote {args.json}")
    return out


def main(argv=None):
    """Stand-alone entry (``python -m airec_jax.cli.fit_cli``) until cli.py is wired."""
    import argparse

    class _Parser(argparse.ArgumentParser):
        def error(self, message):
            sys.stderr.write(f"{self.prog}: error: {message}\n")
            raise SystemExit(2)

    parser = _Parser(prog="airec")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True
    add_fit_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    main()
