#!/usr/bin/env python3
"""What a fresh process pays to import JAX (or any module) before it does any work.

  python3 scripts/import_time.py [--module jax] [--repeats 3] [--top 8]

Every CLI command, sweep worker, test worker and CLI test subprocess imports JAX once, so
its import time is paid per process. Runs ``python -X importtime -c "import MODULE"`` in
``--repeats`` fresh processes and prints the fastest process wall time, the module's
cumulative import time and the modules with the largest self time (their fastest run),
with the versions of the packages that decide it.

Why pyproject.toml keeps ml_dtypes below 0.7: with 0.7.0 its C extension alone took
3.2-4.8 s to import on the 2-core development machine (registering its ufunc loops; a
profile shows numpy's PyUFunc_AddLoop comparing signature tuples), against ~0.5 s for
0.6.0; a fresh process's `import jax` took 6.3 s against 2.65 s. To compare, install the
other version beside the environment's and put it first on the path:
  pip install --target /tmp/mld07 --no-deps ml_dtypes==0.7.0
  PYTHONPATH=/tmp/mld07 python3 scripts/import_time.py
"""
import argparse
import importlib.metadata
import os
import subprocess
import sys
import time

PACKAGES = ("numpy", "ml_dtypes", "jax", "jaxlib")


def one_run(module):
    """(process wall seconds, {module: (self us, cumulative us)})."""
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        lines = res.stderr.strip().splitlines() or ["(no output)"]
        raise SystemExit(f"import_time: error: importing {module!r} failed: {lines[-1]}")
    times = {}
    for line in res.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, cum_us, name = line[len("import time:"):].split("|")
        times[name.strip()] = (int(self_us), int(cum_us))
    return wall, times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--module", default="jax", help="the module to import (default jax)")
    ap.add_argument("--repeats", type=int, default=3, help="fresh processes (default 3)")
    ap.add_argument("--top", type=int, default=8, help="modules listed by self time")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be a positive integer, got {args.repeats}")
    if args.top < 0:
        ap.error(f"--top must be a non-negative integer, got {args.top}")
    runs = [one_run(args.module) for _ in range(args.repeats)]
    versions = []
    for p in PACKAGES:
        try:
            versions.append(f"{p} {importlib.metadata.version(p)}")
        except importlib.metadata.PackageNotFoundError:
            versions.append(f"{p} (not installed)")
    print(f"python {sys.version.split()[0]}, {', '.join(versions)}, {os.cpu_count()} cores")
    walls = [w for w, _ in runs]
    cum = [t.get(args.module, (0, 0))[1] / 1e6 for _, t in runs]
    print(f"import {args.module}: fastest process {min(walls):.2f} s wall "
          f"(all: {', '.join(f'{w:.2f}' for w in walls)}); the import itself "
          f"{min(cum):.2f} s")
    best = {}
    for _, t in runs:
        for name, (self_us, _) in t.items():
            best[name] = min(best.get(name, self_us), self_us)
    if args.top:
        print(f"largest self times (fastest of {args.repeats}):")
        for name, us in sorted(best.items(), key=lambda kv: -kv[1])[:args.top]:
            print(f"  {us / 1e6:7.3f} s  {name}")


if __name__ == "__main__":
    main()
