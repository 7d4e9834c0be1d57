#!/usr/bin/env python3
"""How well and how early does each planner recognise the worker's intention?

    python3 scripts/intention_study.py [--sims 1024] [--episodes 100] [--seed 0]
        [--out results/intentions] [--cells maintenance-low-pomcp ...] [--views]

Plays each cell (Maintenance low/medium/high and Assembly, POMCP and RAGE by default)
with traces and writes OUT/<domain>-<setting>-<planner>-<sims>.json: the ``airec run
--json`` record (its "intentions" block: accuracy, log-loss, Brier score and lead time
per intention variable, :mod:`airec_jax.model.intentions`) plus the command that made it.
A cell whose file exists is not played again (delete it to redo it), so a killed study
resumes. Then prints one table row per (cell, variable). ``--views`` also draws episode
0 of each cell with ``airec view`` (PNG and HTML beside the JSON).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.play.runner import use_all_cpu_cores  # noqa: E402

use_all_cpu_cores()

from airec_jax import io
from airec_jax.analysis import view  # noqa: E402
from airec_jax.play.runner import run_cell  # noqa: E402

DEFAULT_CELLS = tuple(f"maintenance-{s}-{p}" for s in ("low", "medium", "high")
                      for p in ("pomcp", "rage")) + ("assembly-default-pomcp",
                                                     "assembly-default-rage")


def _fmt(x, spec):
    return "   n/a" if x is None else format(x, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", type=int, default=1024)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/intentions")
    ap.add_argument("--cells", nargs="+", default=list(DEFAULT_CELLS),
                    help="DOMAIN-SETTING-PLANNER names (default: %(default)s)")
    ap.add_argument("--views", action="store_true", help="draw episode 0 of each cell")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    command = " ".join([os.path.basename(sys.executable)] + sys.argv)
    rows = []
    for name in args.cells:
        try:
            domain, setting, planner = name.split("-")
        except ValueError:
            ap.error(f"--cells: {name!r} is not DOMAIN-SETTING-PLANNER")
        path = os.path.join(args.out, f"{name}-{args.sims}.json")
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                res = json.load(f)
        else:
            res = run_cell(domain, setting, planner, args.sims, args.episodes, args.seed,
                           return_traces=True)
            res["command"] = command
            io.write_json_atomic(path, res)
            print(f"wrote {path} ({res['wall_seconds']:.0f} s)", flush=True)
        if args.views:
            base = path[:-len(".json")] + "_ep0"
            view.render(res["traces"][0], domain, base, run_info=res)
        for var, m in res.get("intentions", {}).items():
            rows.append((name, var, res["discounted_return_mean"],
                         res["discounted_return_se"], m))
    print(f"\n{'cell':32s} {'variable':14s} {'return':>15s} {'acc':>6s} {'logloss':>8s} "
          f"{'brier':>6s} {'lead':>6s} {'needs':>6s} {'recog':>6s}")
    for name, var, mean, se, m in rows:
        print(f"{name:32s} {var:14s} {mean:8.2f} +- {se:4.2f} {_fmt(m['accuracy'], '6.3f')} "
              f"{_fmt(m['log_loss'], '8.3f')} {_fmt(m['brier'], '6.3f')} "
              f"{_fmt(m['lead_time'], '6.2f')} {m.get('needs', ''):>6} "
              f"{m.get('recognised', ''):>6}")


if __name__ == "__main__":
    main()
