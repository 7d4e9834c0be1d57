#!/usr/bin/env python3
"""Every planner against POMCP, budget by budget, in combined standard errors.

  python3 scripts/differences.py results/hotel [--sims 1024,4096]

For each problem (domain, setting) and budget of a results folder where POMCP and another
planner both ran, prints the other's mean minus POMCP's and that difference over
sqrt(SE_other^2 + SE_POMCP^2) (``airec_jax.experiments.plots.combined_se_units``, the
figure Table 1 gives at the largest budget), with both cells' episode counts. Reads the
cell files (or summary.csv) as ``airec plot`` does; exit 2 if the folder holds no cells.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.experiments import plots  # noqa: E402


def rows(records, sims=None):
    """[(domain, setting, sims, planner, pomcp episodes, its episodes, diff, in SE)]."""
    data = plots.curves(records)
    eps = plots.episode_counts(records)
    out = []
    for (domain, setting, planner), pts in sorted(data.items()):
        if planner == "pomcp":
            continue
        base = {p[0]: p for p in data.get((domain, setting, "pomcp"), [])}
        for n, mean, se in pts:
            if n not in base or (sims and n not in sims):
                continue
            b = base[n]
            out.append((domain, setting, n, planner,
                        eps.get((domain, setting, "pomcp", n)),
                        eps.get((domain, setting, planner, n)), mean - b[1],
                        plots.combined_se_units((mean, se), b[1:])))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="differences", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", help="a results folder (airec sweep --out)")
    ap.add_argument("--sims", default=None,
                    help="comma list of budgets to show (default: every budget)")
    args = ap.parse_args(argv)
    sims = None
    if args.sims:
        try:
            sims = {int(x) for x in args.sims.split(",")}
        except ValueError:
            ap.error(f"--sims: a comma list of integers, got {args.sims!r}")
    records = plots.load_results(args.results)
    if not records:
        print(f"differences: error: no cells in {args.results}", file=sys.stderr)
        return 2
    print("| problem | sims | planner | episodes (POMCP/planner) | planner − POMCP | in SE |")
    print("|---|---|---|---|---|---|")
    for domain, setting, n, planner, ep0, ep1, d, z in rows(records, sims):
        print(f"| {domain} {setting} | {n} | {plots.PLANNER_LABELS.get(planner, planner)} | "
              f"{ep0}/{ep1} | {d:+.2f} | {z:+.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
