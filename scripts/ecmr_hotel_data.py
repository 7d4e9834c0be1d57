#!/usr/bin/env python3
"""Write airec_jax/data/ecmr_hotel.json from the authors' ECMR result files.

  python scripts/ecmr_hotel_data.py SOURCE_DIR [--out airec_jax/data/ecmr_hotel.json]

SOURCE_DIR is a local copy of the folder src/rageplan of DFKI-NI/intention_recognition_ros
(nothing of it enters this repository); the values are read from its
ECMR/DATA/hotel.{P,R}.1-16_{1,4,6,8}.out. Each file is one planner on one problem file
(ECMR/insectHotel<i>.prob, perception accuracy 0.45 + 0.05 i): columns Sims, Runs,
undiscounted Reward and Error, discounted Reward and Error, Time (seconds per step), No.
Terminated. "P" is POMCP; "R" is their "RAGE" run with fTable 0 (no IRE), which is our
`pgs` (docs/hotel.md#the-ecmr-study), so it is stored under "pgs".
"""
import argparse
import json
import os
import sys

FILES = {1: "p50", 4: "p65", 6: "p75", 8: "p85"}
PLANNERS = {"P": "pomcp", "R": "pgs"}


def parse(path):
    rows = []
    with open(path) as fh:
        for line in fh:
            parts = line.split()
            if len(parts) != 8 or not parts[0].isdigit():
                continue
            sims, runs, ur, ue, dr, de, t, term = parts
            rows.append({"sims": int(sims), "runs": int(runs), "mean": float(dr),
                         "se": float(de), "undiscounted_mean": float(ur),
                         "undiscounted_se": float(ue), "seconds_per_step": float(t),
                         "terminated": int(term)})
    if not rows:
        raise SystemExit(f"ecmr_hotel_data: no result rows in {path}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("source_dir")
    ap.add_argument("--out", default=os.path.join(
        os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "airec_jax", "data",
        "ecmr_hotel.json"))
    args = ap.parse_args(argv)
    data = os.path.join(args.source_dir, "ECMR", "DATA")
    if not os.path.isdir(data):
        print(f"ecmr_hotel_data: error: {data} not found (SOURCE_DIR must be the rageplan "
              "folder)", file=sys.stderr)
        return 2
    curves, files = {}, []
    for letter, planner in PLANNERS.items():
        for i, setting in FILES.items():
            name = f"hotel.{letter}.1-16_{i}.out"
            curves.setdefault(planner, {})[setting] = parse(os.path.join(data, name))
            files.append(f"src/rageplan/ECMR/DATA/{name}")
    doc = {
        "source": {"repository": "DFKI-NI/intention_recognition_ros",
                   "paths": files,
                   "problem_files": {s: f"src/rageplan/ECMR/insectHotel{i}.prob"
                                     for i, s in FILES.items()},
                   "script": "src/rageplan/ECMR/expRun.sh"},
        "metric": "average discounted return over 100 runs of at most 100 steps; se = the "
                  "files' error column (standard error); undiscounted values alongside",
        "planners": {"pomcp": "their 'P': rolloutKnowledge 1, fTable 0",
                     "pgs": "their 'R' (called RAGE there): rolloutKnowledge 3 (PGS "
                            "rollouts and shaping), fTable 0 (no IRE) = our pgs"},
        "note": "made with the C++'s pooled start-state leak (docs/hotel.md#differences-and-"
                "quirks), which our model and the peer_cpp build do not have",
        "figures": {"hotel": curves},
    }
    with open(args.out, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
