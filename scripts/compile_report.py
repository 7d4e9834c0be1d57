#!/usr/bin/env python3
"""Sum up a ``pytest --compile-report PATH`` file: wall and XLA compile seconds per test
file, then the tests that compile most, with the programs that took over a second.

  python3 -m pytest -q -n 0 --compile-report /tmp/compiles.jsonl && \\
      python3 scripts/compile_report.py /tmp/compiles.jsonl --top 25

Run it on an empty compilation cache (``AIREC_JAX_CACHE=/tmp/empty``) to see every
compile; with a warm cache a test shows only what it compiled itself.
"""
import argparse
import collections
import json
import os
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("path", help="the file pytest --compile-report wrote")
    ap.add_argument("--top", type=int, default=20, help="tests to list (default 20)")
    args = ap.parse_args(argv)
    rows = []
    with open(args.path) as f:
        for n, line in enumerate(f, 1):
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                ap.error(f"{args.path}:{n} is not a JSON line of --compile-report")
    if not rows:
        ap.error(f"{args.path} holds no tests")
    by_file = collections.defaultdict(lambda: [0, 0.0, 0.0])
    for r in rows:
        agg = by_file[r["id"].split("::")[0]]
        agg[0] += 1
        agg[1] += r["wall"]
        agg[2] += r["compile"]
    wall, comp = sum(r["wall"] for r in rows), sum(r["compile"] for r in rows)
    print(f"{len(rows)} tests: {wall:.0f} s wall, {comp:.0f} s XLA compile in-process "
          f"({100 * comp / wall:.0f} %)")
    print(f"{'file':44} {'tests':>5} {'wall s':>8} {'compile s':>9}")
    for name, (n, w, c) in sorted(by_file.items(), key=lambda kv: -kv[1][1]):
        print(f"{name:44} {n:5d} {w:8.1f} {c:9.1f}")
    print(f"\nthe {args.top} tests that compile most:")
    for r in sorted(rows, key=lambda r: -r["compile"])[:args.top]:
        big = ", ".join(f"{fn} {s:.0f} s" for fn, s in r["compiled"] if s >= 1)
        print(f"{r['compile']:7.1f} s of {r['wall']:7.1f} s  {r['id']}  [{big}]")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except BrokenPipeError:          # `... | head`: the reader has gone, nothing is lost
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        raise SystemExit(0)
