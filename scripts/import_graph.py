"""Print the package's modules (lines each) and their import graph; exit 1 on a cycle.

    python3 scripts/import_graph.py [--lazy-ok]

Every ``import`` / ``from ... import`` of a package module counts, also those inside
functions (a lazy import still couples the two modules: a circle drawn with one is a
circle). ``--lazy-ok`` leaves function-level imports out of the cycle check (they are
still printed, marked ``(lazy)``). Module-level edges under ``if TYPE_CHECKING:`` are
ignored. Packages read: ``airec_jax`` and ``domains``.
"""
from __future__ import annotations

import argparse
import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("airec_jax", "domains")


def modules():
    """{module name: path} for every .py file of the packages."""
    found = {}
    for pkg in PACKAGES:
        for dirpath, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in sorted(files):
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                    found[rel[:-len(".__init__")] if rel.endswith(".__init__") else rel] = path
    return found


def _targets(node, mods, here):
    """Package modules an import node names."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            parts = here.split(".")[:-node.level] if not here.endswith("__init__") else \
                here.split(".")
            base = ".".join(parts + ([base] if base else []))
        names = [f"{base}.{a.name}" for a in node.names] + [base]
    out = set()
    for n in names:
        while n and n not in mods:
            n = n.rpartition(".")[0]
        if n and n != here and n not in PACKAGES:
            out.add(n)
    return out


def _type_checking(node):
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def edges(mods):
    """{module: {imported module: lazy?}} (lazy: only imported inside functions)."""
    graph = {}
    for name, path in mods.items():
        with open(path, encoding="utf-8") as f:
            tree = ast.parse(f.read(), path)
        deps = {}

        def visit(node, lazy):
            for child in ast.iter_child_nodes(node):
                if _type_checking(child):
                    continue
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    for t in _targets(child, mods, name):
                        deps[t] = deps.get(t, True) and lazy
                inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.Lambda))
                visit(child, inner)
        visit(tree, False)
        graph[name] = deps
    return graph


def cycles(graph, lazy_ok):
    """Every elementary cycle found by a depth-first search (each reported once)."""
    found, seen = [], set()

    def dfs(start, node, path):
        for nxt, lazy in sorted(graph[node].items()):
            if lazy and lazy_ok:
                continue
            if nxt == start:
                key = frozenset(path)
                if key not in seen:
                    seen.add(key)
                    found.append(path + [start])
            elif nxt not in path and nxt > start:
                dfs(start, nxt, path + [nxt])
    for m in sorted(graph):
        dfs(m, m, [m])
    return found


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lazy-ok", action="store_true",
                    help="leave function-level imports out of the cycle check")
    args = ap.parse_args(argv)
    mods = modules()
    graph = edges(mods)
    total = 0
    print(f"{'module':32s} {'lines':>5s}  imports")
    for name in sorted(mods):
        with open(mods[name], encoding="utf-8") as f:
            n = sum(1 for _ in f)
        total += n
        deps = ", ".join(d.split(".", 1)[-1] + (" (lazy)" if lazy else "")
                         for d, lazy in sorted(graph[name].items()))
        print(f"{name:32s} {n:5d}  {deps}")
    print(f"{'total':32s} {total:5d}")
    found = cycles(graph, args.lazy_ok)
    for c in found:
        print("cycle: " + " -> ".join(c))
    print(f"{len(found)} import cycle(s)")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
