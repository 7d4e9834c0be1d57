#!/usr/bin/env python3
"""Time the authors' C++ planner against ours on the same cells, one core each.

  python scripts/peer_cpp.py SOURCE_DIR [--cells maintenance-pomcp,maintenance-rage,
        assembly-pomcp,assembly-rage] [--sims N] [--episodes 100] [--repeats 2]
        [--setting medium] [--rollout uniform|preferred] [--rng threefry|threefry13] [--cpp-only]
        [--cpp-core 0]
        [--our-core 0] [--without-patch q27|hotel_reset] [--json PATH]

SOURCE_DIR is a local copy of the folder src/rageplan of DFKI-NI/intention_recognition_ros
(nothing of it enters this repository). It is copied to ~/.cache/airec_jax/peer_cpp/<hash>
(--cache-dir), patched there (Assembly's two per-truck glue flags set to true, the
start-state reset of docs/models.md#assembly-differences-and-quirks, the hotel's start-state
reset and its IRE table fix of docs/hotel.md, and step counters) and built with g++ -O3
(no ROS needed). Then, per cell and repeat, the C++ runs (taskset --cpp-core), then ours
(`airec run`, one JAX CPU device, taskset --our-core), alternating; the fastest wall time
of the repeats is kept. Ours is timed without compilation (reported apart). It prints, per
cell, both wall times, the ratio ours/C++ and both discounted returns (mean +- SE over
episodes).

Default budgets: Maintenance 1024 sims, Assembly 8192 sims, hotel and RockSample 1024
(--sims overrides all; a power of two). `--rollout preferred` runs the POMCP cells with
preferred-action rollouts (the C++'s --rolloutKnowledge 2, ours --rollout preferred;
cell names get a `-preferred` suffix). `--cpp-only` runs the C++ alone (ours comes from a
sweep, e.g. configs/rocksample_rollouts.toml): no timing ratio, no our-side columns. Hotel cells write the authors' problem file of --setting (hotel.prob
or ECMR/insectHotel<i>.prob, docs/hotel.md#settings) for the C++ and run ours on the same
setting. `--without-patch q27` (or `hotel_reset`) builds the C++ without that model
fix, in its own cache folder: the published start-state leak, to see what it does to a
number (the crash fixes and the step counters always stay in). Bad input, a failed build
or a failed run: one line, exit 2.

`--cpp-chunk-episodes K` (with `--cpp-only`, `--json` and one repeat) plays each C++ cell
as chunks of K episodes, chunk c its own process seeded c past the C++'s fixed seed 0
(the `seed` patch; chunk 0 is the first K episodes of the one-stream run), and rewrites
the JSON after every chunk: the same command after a stop resumes at the first chunk not
written, so a run of many hours loses at most one chunk.
"""
import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load_helpers():
    """airec_jax/bench/peer_cpp.py by path, not through the package: this process never
    needs JAX (ours runs in its own pinned process), and a bad argument must be reported
    at once (the helpers import only the JAX-free option table)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "airec_jax_peer_cpp", os.path.join(ROOT, "airec_jax", "bench", "peer_cpp.py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod      # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


sys.path.insert(0, ROOT)
pc = _load_helpers()
from airec_jax.cli.args import int_arg  # noqa: E402  (no JAX: argument parsing only)


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        error(message)


def parse_args(argv=None):
    ap = _OneLineParser(prog="peer_cpp", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("source_dir", metavar="SOURCE_DIR",
                    help="local copy of intention_recognition_ros/src/rageplan")
    ap.add_argument("--cells", default=",".join(pc.DEFAULT_CELLS),
                    help="comma list of DOMAIN-PLANNER (maintenance|assembly|hotel, pomcp|pgs|rage)")
    ap.add_argument("--sims", type=int_arg("sims", 1), default=None,
                    help="simulations per step for every cell (default: Maintenance 1024, "
                         "Assembly 8192)")
    ap.add_argument("--episodes", type=int_arg("episodes", 1), default=100)
    ap.add_argument("--repeats", type=int_arg("repeats", 1), default=2,
                    help="alternating C++/ours runs per cell; the fastest is kept")
    ap.add_argument("--setting", default=None,
                    help="Maintenance: low, medium (default), high; hotel: default, "
                         "p50 .. p95 (docs/hotel.md#settings)")
    ap.add_argument("--rollout", default="uniform",
                    help="uniform (default) or preferred: the POMCP cells' rollout policy "
                         "(C++ --rolloutKnowledge 1 or 2)")
    ap.add_argument("--rng", default="threefry",
                    help="our random generator: threefry (default) or threefry13 "
                         "(docs/models.md#random-streams)")
    ap.add_argument("--cpp-only", action="store_true",
                    help="run the C++ planner only (our side from a sweep)")
    ap.add_argument("--seed", type=int_arg("seed", 0), default=0, help="our seed (the C++ uses 0)")
    ap.add_argument("--cpp-core", type=int_arg("cpp-core", 0), default=0)
    ap.add_argument("--our-core", type=int_arg("our-core", 0), default=0)
    ap.add_argument("--cache-dir", default=None,
                    help=f"build cache root (default {pc.default_cache_root()})")
    ap.add_argument("--rebuild", action="store_true", help="ignore a cached build")
    ap.add_argument("--build-only", action="store_true", help="build, print the path, stop")
    ap.add_argument("--peer-commit", default=None,
                    help="commit of SOURCE_DIR to record (default: git rev-parse there)")
    ap.add_argument("--without-patch", action="append", default=[], metavar="NAME",
                    help="build the C++ without this model patch (repeatable; "
                         f"{', '.join(pc.OPTIONAL_PATCHES)}): the published code's behaviour "
                         "there; its own cached build")
    ap.add_argument("--json", default=None, help="write results with provenance here")
    ap.add_argument("--cpp-chunk-episodes", type=int_arg("cpp-chunk-episodes", 1),
                    default=None, metavar="K",
                    help="with --cpp-only and --json: play each C++ cell in chunks of K "
                         "episodes (chunk c seeded c), the JSON rewritten after each; "
                         "rerunning resumes")
    args = ap.parse_args(argv)
    if args.cpp_chunk_episodes is not None:
        for ok, what in ((args.cpp_only, "--cpp-only"), (args.json, "--json PATH"),
                         (args.repeats == 1, "--repeats 1")):
            if not ok:
                ap.error(f"--cpp-chunk-episodes needs {what}")
    return args


def error(msg):
    print(f"peer_cpp: error: {msg}", file=sys.stderr)
    sys.exit(2)


def _git(*args):
    try:
        res = subprocess.run(["git", "-C", ROOT, *args], capture_output=True, text=True,
                             timeout=10)
        return res.stdout.strip() if res.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _cpu_model():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def run_ours(cell, args, workdir):
    path = os.path.join(workdir, "ours.json")
    cmd = pc.ours_command(cell, args.episodes, args.seed, path, args.our_core, sys.executable)
    env = dict(os.environ, AIREC_CPU_DEVICES="1",
               PYTHONPATH=os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p))
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if res.returncode != 0 or not os.path.isfile(path):
        tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
        error(f"our planner failed on {cell.name} (exit {res.returncode}): {tail}")
    with open(path) as fh:
        out = json.load(fh)
    out["command"] = cmd
    return out


def _ratio(x):
    return "-" if x is None else f"{x:.2f}"


def fmt_ret(m, se):
    return f"{m:8.2f} +- {se:5.2f}"


def main(argv=None):
    args = parse_args(argv)
    try:
        source = pc.validate_source(args.source_dir)
        cells = pc.parse_cells(args.cells, args.sims, args.setting, args.rollout, args.rng)
        if not _which("taskset"):
            raise pc.PeerError("taskset not found (util-linux): needed to pin each run to "
                               "one core")
        ncpu = os.cpu_count() or 1
        for core in (args.cpp_core, args.our_core):
            if core >= ncpu:
                raise pc.PeerError(f"core {core} does not exist (this machine has {ncpu})")
        info = pc.build(source, args.cache_dir, args.rebuild,
                        log=lambda m: print(m, flush=True), without=args.without_patch)
    except pc.PeerError as e:
        error(str(e))
    commit = args.peer_commit or pc.source_commit(source)
    print(f"C++ planner: {info['exe']} ({'cached build' if info['cached'] else 'built in %.0f s' % info['build_seconds']}; "
          f"patches {', '.join(info['patches'])}; source commit {commit or 'unknown'})", flush=True)
    if args.build_only:
        return 0

    def document(results):
        return {
            "command": [sys.executable, *sys.argv] if argv is None else ["peer_cpp", *argv],
            "git_commit": _git("rev-parse", "HEAD"),
            "git_dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
            "jax_version": results[0].get("jax_version") if results else None,
            "device": results[0].get("device") if results else None,
            "cpp_only": args.cpp_only, "rollout": args.rollout, "rng": args.rng,
            "host": {"cpu": _cpu_model(), "cpus": os.cpu_count(), "python": platform.python_version()},
            "episodes": args.episodes, "repeats": args.repeats, "seed_ours": args.seed,
            "seed_cpp": 0, "cpp_chunk_episodes": args.cpp_chunk_episodes,
            "cpp_core": args.cpp_core, "our_core": args.our_core,
            "peer": {"repository": "DFKI-NI/intention_recognition_ros", "folder": "src/rageplan",
                     "source_dir": source, "source_commit": commit,
                     "source_hash": info["hash"], "cache_dir": info["cache_dir"],
                     "patches": [{"name": p.name, "file": p.path, "why": p.why}
                                 for p in pc.patches_without(args.without_patch)],
                     "without_patches": sorted(args.without_patch),
                     "compiler": info["compiler_version"], "flags": info["flags"]},
            "cells": results,
        }

    def write(results):
        from airec_jax.io import write_json_atomic
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        write_json_atomic(args.json, document(results))

    stopped = {}
    if args.cpp_chunk_episodes is not None:
        try:
            stopped = pc.stopped_chunks(args.json, info["hash"], args.episodes,
                                        args.cpp_chunk_episodes)
        except pc.PeerError as e:
            error(str(e))

    # A resumed file's cells that this run does not play stay in it as they were.
    others = [r for name, r in stopped.items() if name not in {c.name for c in cells}]
    results = []
    work_root = tempfile.mkdtemp(prefix="peer_cpp_")
    for cell in cells:
        cpp_runs, our_runs = [], []
        chunks = None
        if args.cpp_chunk_episodes is not None:
            def save(got, cell=cell):
                write(others + results
                      + [_cpp_only_result(cell, args, [pc.merge_chunks(got)], got)])
            done = stopped[cell.name]["cpp"]["chunks"] if cell.name in stopped else []
            try:
                chunks = pc.run_cpp_chunks(info["exe"], cell, args.episodes,
                                           args.cpp_chunk_episodes,
                                           os.path.join(work_root, cell.name), args.cpp_core,
                                           done, save)
            except pc.PeerError as e:
                error(str(e))
            results.append(_cpp_only_result(cell, args, [pc.merge_chunks(chunks)], chunks))
            print(f"  {cell.name}: {len(chunks)} chunks, C++ "
                  f"{results[-1]['cpp_wall_seconds']:.2f} s", file=sys.stderr, flush=True)
            continue
        for r in range(args.repeats):
            wd = os.path.join(work_root, f"{cell.name}-{r}")
            try:
                cpp_runs.append(pc.run_cpp(info["exe"], cell, args.episodes, wd, args.cpp_core))
            except pc.PeerError as e:
                error(str(e))
            if args.cpp_only:
                print(f"  {cell.name} repeat {r + 1}/{args.repeats}: C++ "
                      f"{cpp_runs[-1]['wall_seconds']:.2f} s", file=sys.stderr, flush=True)
                continue
            our_runs.append(run_ours(cell, args, wd))
            print(f"  {cell.name} repeat {r + 1}/{args.repeats}: C++ "
                  f"{cpp_runs[-1]['wall_seconds']:.2f} s, ours {our_runs[-1]['wall_seconds']:.2f} s "
                  f"(+{our_runs[-1]['compile_seconds']:.1f} s compile)", file=sys.stderr, flush=True)
        if args.cpp_only:
            results.append(_cpp_only_result(cell, args, cpp_runs))
            continue
        cpp_wall = pc.summarise([c["wall_seconds"] for c in cpp_runs])
        cpp_row = _cpp_row(cell, cpp_runs)
        our_wall = pc.summarise([o["wall_seconds"] for o in our_runs])
        # CPU seconds beside wall: on a shared core they are what stays comparable (a
        # build of ours from before cpu_seconds existed gives None).
        our_cpus = [o.get("cpu_seconds") for o in our_runs]
        cpp_cpu = pc.summarise([c["cpu_seconds"] for c in cpp_runs])
        our_cpu = pc.summarise(our_cpus) if None not in our_cpus else None
        o0 = our_runs[0]
        results.append({
            "cell": cell.name, "domain": cell.domain, "setting": cell.setting,
            "planner": cell.planner, "rollout": cell.rollout, "rng": cell.rng,
            "sims": cell.sims, "episodes": args.episodes,
            "cpp_wall_seconds": cpp_wall, "our_wall_seconds": our_wall,
            "our_compile_seconds": [o["compile_seconds"] for o in our_runs],
            "ratio_ours_over_cpp": our_wall / cpp_wall,
            "cpp_cpu_seconds": cpp_cpu, "our_cpu_seconds": our_cpu,
            "cpu_ratio_ours_over_cpp": our_cpu / cpp_cpu if our_cpu and cpp_cpu else None,
            "cpp": cpp_row,
            "ours": {"wall_seconds": [o["wall_seconds"] for o in our_runs],
                     "cpu_seconds": our_cpus,
                     **{k: o0.get(k) for k in ("discounted_return_mean", "discounted_return_se",
                                               "undiscounted_return_mean",
                                               "undiscounted_return_se", "terminal_fraction",
                                               "episode_returns", "lanes_per_device",
                                               "devices")},
                     "command": o0["command"]},
            "jax_version": o0.get("jax_version"), "device": o0.get("device"),
        })

    shutil.rmtree(work_root, ignore_errors=True)
    if args.cpp_only:
        print(f"\n{args.episodes} episodes, fastest of {args.repeats} runs; C++ on core "
              f"{args.cpp_core}")
        for r in results:
            c = r["cpp"]
            print(f"{r['cell']:40s} {r['cpp_wall_seconds']:9.2f} s  "
                  f"{fmt_ret(c['discounted_return_mean'], c['discounted_return_se'])}")
    else:
        head = (f"{'cell':34s} {'C++ s':>8s} {'ours s':>8s} {'compile s':>9s} {'ours/C++':>8s} "
                f"{'CPU o/C':>7s}  {'C++ return':>17s}  {'our return':>17s}")
        print(f"\n{args.episodes} episodes, fastest of {args.repeats} alternating runs; "
              f"C++ on core {args.cpp_core}, ours on core {args.our_core} (one JAX CPU device)")
        print(head, "-" * len(head), sep="\n")
        for r in [r for r in results if "ours" in r]:
            c, o = r["cpp"], r["ours"]
            print(f"{r['cell']:34s} {r['cpp_wall_seconds']:8.2f} {r['our_wall_seconds']:8.2f} "
                  f"{max(r['our_compile_seconds']):9.1f} {r['ratio_ours_over_cpp']:8.2f} "
                  f"{_ratio(r['cpu_ratio_ours_over_cpp']):>7s}  "
                  f"{fmt_ret(c['discounted_return_mean'], c['discounted_return_se'])}  "
                  f"{fmt_ret(o['discounted_return_mean'], o['discounted_return_se'])}")
        print("(returns: discounted, mean +- SE over episodes; compile s: the largest of the "
              "repeats, excluded from ours s; CPU o/C: ours / C++ by process CPU seconds, "
              "fastest of the repeats each)")

    if args.json:
        write((others if args.cpp_chunk_episodes is not None else []) + results)
        print(f"wrote {args.json}")
    return 0


def _cpp_row(cell, cpp_runs, chunks=None):
    """The C++ side of a cell's record, from its repeats (the first gives the returns)
    or, for a chunked run, its merged chunks (one "repeat") and the chunks themselves."""
    c0 = cpp_runs[0]
    row = {"wall_seconds": [c["wall_seconds"] for c in cpp_runs],
           "cpu_seconds": [c["cpu_seconds"] for c in cpp_runs],
           **{k: c0[k] for k in ("discounted_return_mean", "discounted_return_se",
                                 "undiscounted_return_mean", "undiscounted_return_se",
                                 "terminated", "episode_returns",
                                 "episode_undiscounted_returns")},
           **{k: c0[k] for k in ("tree_steps", "rollout_steps", "searches") if k in c0},
           "rolloutKnowledge": cell.knowledge[0], "fTable": cell.knowledge[1],
           "command": c0["command"]}
    if chunks is not None:
        row["chunks"] = chunks
    return row


def _cpp_only_result(cell, args, cpp_runs, chunks=None):
    """The record of a --cpp-only cell: from its repeats, or for a chunked run from its
    merged chunks (``[merged]``, one run) and the chunks themselves (``episodes``: those
    played so far, ``requested_episodes``: the run's target)."""
    rec = {"cell": cell.name, "domain": cell.domain, "setting": cell.setting,
           "planner": cell.planner, "rollout": cell.rollout, "sims": cell.sims,
           "episodes": args.episodes}
    if chunks is not None:
        rec.update(episodes=sum(c["episodes"] for c in chunks),
                   requested_episodes=args.episodes)
    rec.update(cpp_wall_seconds=pc.summarise([c["wall_seconds"] for c in cpp_runs]),
               cpp=_cpp_row(cell, cpp_runs, chunks))
    return rec


def _which(name):
    return shutil.which(name)


if __name__ == "__main__":
    sys.exit(main())
