"""``airec sweep`` and ``airec plot`` (registered by ``cli.make_parser``).

    airec sweep CONFIG.toml [--out DIR] [--max-sims N] [--episodes E] [--seed S]
    airec sweep --preset paper|quick|smoke [--out DIR] [--max-sims N] [--episodes E]
                [--pgs | --no-pgs] [--seed S]
    airec sweep ... --executor local|ray [--ray-address ADDR]
    airec plot RESULTS_DIR [--paper PATH/paper_results.json]

Imports stay light here (no jax) so that ``airec --help`` is fast.
"""
from __future__ import annotations

import argparse
import os
import sys

from airec_jax.cli.args import fail, int_arg, positive_int
from airec_jax.options import OPTIONS, ConfigError

EXECUTORS = ("local", "ray")


def add_commands(sub):
    from airec_jax.experiments.presets import PRESETS

    p = sub.add_parser("sweep", help="run a grid of cells (resumable)",
                       description="Run a grid of (domain, setting, planner, sims) cells, "
                       "one JSON file per finished cell; rerunning resumes.")
    p.add_argument("config", nargs="?", default=None, help="sweep config (TOML)")
    p.add_argument("--preset", default=None,
                   help=f"a named sweep instead of a config: {', '.join(PRESETS)}")
    p.add_argument("--out", default=None,
                   help="results folder (default: the config's 'out', or results/<name>)")
    p.add_argument("--max-sims", type=positive_int("max-sims"), default=None,
                   help="drop budgets above N (for quick: both problems go up to N)")
    p.add_argument("--episodes", default=None,
                   type=int_arg("episodes", OPTIONS["episodes"].minimum,
                                OPTIONS["episodes"].maximum),
                   help="episodes per cell (overrides the config)")
    p.add_argument("--seed", type=int_arg("seed", OPTIONS["seed"].minimum, OPTIONS["seed"].maximum), default=None,
                   help="seed shared by all cells (overrides the config; default 0)")
    p.add_argument("--chunk-episodes", type=positive_int("chunk-episodes"), default=None,
                   metavar="K",
                   help="episodes per cell per chunk: each finished chunk is merged into "
                        "its cell file at once, so a stop loses at most one chunk "
                        "(default: the config's chunk_episodes, else sized from the "
                        "measured time per episode so that a batch runs about 10 minutes)")
    p.add_argument("--pgs", default=None, action=argparse.BooleanOptionalAction,
                   help="presets: add (or drop) PGS as an extra planner")
    p.add_argument("--dry-run", action="store_true",
                   help="validate and preflight every cell, list the cells and their "
                        "state; run nothing")
    p.add_argument("--compile-only", action="store_true",
                   help="compile the executable of every batch the sweep would play "
                        "(cells of one batch, and batches of one capacity bucket, share "
                        "one) without playing and report the seconds; with an "
                        "empty AIREC_JAX_CACHE this is the cold compile cost of the sweep")
    p.add_argument("--force", action="store_true",
                   help="redo finished cells made for a different request (another "
                        "seed, options or fewer episodes) instead of refusing; each old "
                        "file is kept as NAME.json.replaced-<time>")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-batch-cells", action="store_true",
                   help="--executor local: run every cell in its own batch (default: "
                        "cells that differ only in setting, seed or episodes play as one "
                        "batch, each bit-identical to its own run, their files written "
                        "when the batch ends)")
    p.add_argument("--executor", default="local",
                   help=f"where cells run: {', '.join(EXECUTORS)} (default local: one "
                        "after another in this process; ray: one Ray task per chunk, "
                        "several chunks of a cell at once on spare cores; needs the "
                        "'ray' extra)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="--executor ray: cluster address ('auto', 'ray://host:10001'); "
                        "default: start a local Ray instance")
    p.set_defaults(func=cmd_sweep, _parser=p)

    q = sub.add_parser("plot", help="figures and Table 1 from a results folder",
                       description="Write RESULTS_DIR/figures/fig1_maintenance.png, "
                       "fig3_assembly.png and RESULTS_DIR/table1.md.")
    q.add_argument("results", help="a sweep's results folder")
    q.add_argument("--paper", default=None,
                   help="a paper_results.json with the paper's values (default: the "
                        "copy the package ships, airec_jax/data/paper_results.json)")
    q.add_argument("--no-paper", action="store_true", help="do not draw the paper's values")
    q.set_defaults(func=cmd_plot, _parser=q)


def make_executor(args, create=True):
    """The executor named by --executor (None: run_sweep's local default); ConfigError on
    a bad name, a stray --ray-address or (when ``create``) a missing Ray."""
    name = getattr(args, "executor", "local")
    address = getattr(args, "ray_address", None)
    if name not in EXECUTORS:
        raise ConfigError(f"--executor: unknown executor {name!r}; allowed: "
                          f"{', '.join(EXECUTORS)}")
    if address is not None and name != "ray":
        raise ConfigError("--ray-address applies to --executor ray")
    if getattr(args, "no_batch_cells", False) and name != "local":
        raise ConfigError("--no-batch-cells applies to --executor local")
    if name == "local":
        from airec_jax.experiments import sweep
        return sweep.local_executor if getattr(args, "no_batch_cells", False) else None
    if not create:
        return None
    from airec_jax.experiments.ray_executor import RayExecutor
    return RayExecutor(address=address)


def resolve(args):
    """(cells, config, out, source) from the parsed arguments; ConfigError on bad input."""
    from airec_jax.experiments import presets, sweep
    if args.out is not None and not args.out:      # not replaced by the default folder
        raise ConfigError("--out must be a non-empty path (a folder), got ''")
    if (args.config is None) == (args.preset is None):
        raise ConfigError("give either a CONFIG.toml or --preset "
                          f"{'|'.join(presets.PRESETS)}, not both or neither")
    if args.preset is not None:
        source = f"preset {args.preset}"
        raw = presets.get(args.preset, max_sims=args.max_sims, episodes=args.episodes,
                          pgs=args.pgs, seed=args.seed)
        default_out = os.path.join("results", args.preset)
    else:
        if args.pgs is not None:
            raise ConfigError("--pgs/--no-pgs applies to presets; list the planners in "
                              "the config instead")
        source = args.config
        raw = None
        default_out = os.path.join(
            "results", os.path.splitext(os.path.basename(args.config))[0])
    cells, config = sweep.prepare(args.config if raw is None else raw, args.max_sims,
                                  args.episodes, args.seed, source,
                                  getattr(args, "chunk_episodes", None))
    out = args.out or config.get("out") or default_out
    config = dict(config, out=out)
    return cells, config, out, source


def cmd_sweep(args):
    from airec_jax.io import OutputError, check_output_dir
    from airec_jax.play.runner import enable_compilation_cache
    enable_compilation_cache()          # before anything touches jax
    try:
        if args.dry_run and args.compile_only:
            # --compile-only would win silently and compile for minutes: say so instead.
            raise ConfigError("--dry-run and --compile-only exclude each other: --dry-run "
                              "lists the cells without compiling, --compile-only compiles "
                              "without playing; give one")
        cells, config, out, source = resolve(args)      # validated and preflighted
        check_output_dir(out)
        executor = make_executor(args, create=not (args.dry_run or args.compile_only))
    except ConfigError as e:
        fail(str(e))
    from airec_jax.experiments import sweep
    if args.compile_only:
        return _compile_only(cells, batched=getattr(args, "executor", "local") == "local"
                             and not getattr(args, "no_batch_cells", False),
                             chunk_episodes=config.get("chunk_episodes"))
    if args.dry_run:
        from airec_jax.experiments.sweep_parts import describe as describe_waiting
        from airec_jax.experiments.sweep_parts import load_waiting
        conflicts = []
        for c in cells:
            status, _, detail = sweep.classify(out, c)
            if status == "differs":
                conflicts.append((c, detail))
            _, text = sweep.check_cell_file(out, c)
            if status == "corrupt":
                text = f"{text}: will redo it"
            elif status == "differs":
                text += " (replaced with --force)" if args.force else " (refused)"
            if status in ("missing", "extend", "corrupt"):
                waiting = load_waiting(out, c, detail if status == "extend" else 0,
                                       log=lambda line: None, tidy=False)
                if waiting:
                    text += f"; {describe_waiting(waiting)}"
            print(f"{c.name:40s} episodes={c.episodes} seed={c.seed}  {text}")
        print(f"{len(cells)} cell(s) -> {out}")
        if conflicts and not args.force:
            fail(str(sweep.CellConflict(out, conflicts)))
        return 0
    try:
        sweep.run_sweep(cells, out, executor=executor, config=config,
                        progress=not args.no_progress, force=args.force)
    except ConfigError as e:
        fail(str(e))
    except OutputError as e:
        fail(str(e), code=1)
    except sweep.SweepFailed as e:
        fail(str(e), code=1)
    # Ctrl-C: cli.main's one line ("finished cells are kept, rerun the same command to
    # resume"), exit 130, for the dry run and --compile-only as well.
    return 0


def _compile_only(cells, batched=True, chunk_episodes=None):
    """Compile each distinct executable the sweep would run, one thread per core (XLA
    compiles without the GIL), and report one line per cell in run order, then the
    totals. ``batched``: the cells' batches as the default executor groups them, else one
    batch per cell. Each batch is the sweep's first round from an empty folder: one chunk
    of each cell (``chunk_episodes``, else sized as the sweep sizes it before anything
    is measured; :mod:`airec_jax.experiments.sweep_chunks`). A long cell's later chunks
    can differ once its time per episode is measured, and its last chunk is what is left."""
    import time
    from concurrent.futures import ThreadPoolExecutor

    import jax

    from airec_jax.play.runner import compile_cell, executable_key, usable_cpu_cores
    from airec_jax.experiments.sweep import batch_groups, order_cells
    cells = order_cells(cells)          # cmd_sweep has turned the compilation cache on
    t_all = time.perf_counter()
    groups = batch_groups(cells) if batched else [[c] for c in cells]
    from airec_jax.experiments.sweep_chunks import CellRun, Estimator
    est = Estimator()
    runs = []                           # (group, run kwargs of its first batch)
    for g in groups:
        k = est.chunk_episodes([CellRun(c) for c in g], chunk_episodes)
        kw = dict(g[0].run_kwargs(), episodes=sum(min(k, c.episodes) for c in g))
        kw.pop("first_episode", None)
        runs.append((g, kw))
    try:
        keys = [executable_key(**kw) for _, kw in runs]
    except ConfigError as e:
        fail(str(e))
    first = {}
    for (g, kw), k in zip(runs, keys):
        first.setdefault(k, (g[0], kw))
    jobs = max(1, min(usable_cpu_cores(), len(first)))
    with ThreadPoolExecutor(jobs) as pool:
        futures = {k: pool.submit(compile_cell, **kw) for k, (_, kw) in first.items()}
        seconds = 0.0
        for (g, _), k in zip(runs, keys):
            for c in g:
                owner = first[k][0]
                if c is owner:
                    r = futures[k].result()
                    seconds += r["seconds"]
                    print(f"{c.name:40s} {r['seconds']:7.1f} s  compiled", flush=True)
                elif c is g[0]:
                    print(f"{c.name:40s} {'':9s} shares the executable of {owner.name}",
                          flush=True)
                else:
                    print(f"{c.name:40s} {'':9s} plays in one batch with {g[0].name}",
                          flush=True)
    print(f"{len(first)} executable(s) for {len(cells)} cell(s) in {len(groups)} "
          f"batch(es): {seconds:.1f} s compiling ({jobs} at a time), "
          f"{time.perf_counter() - t_all:.1f} s in all (compilation cache: "
          f"{jax.config.jax_compilation_cache_dir})")
    return 0


def _check_paper(path):
    """--paper must be a JSON object; one line, exit 2 otherwise."""
    import json
    try:
        with open(path, "rb") as f:
            data = json.loads(f.read().decode("utf-8"))
    except IsADirectoryError:
        fail(f"--paper {path!r} is a folder; give paper_results.json")
    except OSError as e:
        fail(f"--paper {path!r}: cannot read it ({e.strerror})")
    except (UnicodeDecodeError, ValueError) as e:
        fail(f"--paper {path!r} is not valid JSON: {' '.join(str(e).split())}")
    if not isinstance(data, dict):
        fail(f"--paper {path!r} is not a JSON object")


def plot_warnings(results) -> list:
    """One line per cell file plot leaves out, and where the cells mix episode counts or
    seeds (their points are then not alike)."""
    from airec_jax.experiments import sweep
    skipped = []
    recs = sweep.collect(results, skipped)
    lines = [f"warning: skipped cell file {name}: {why}" for name, why in sorted(skipped)]
    for key in ("episodes", "seed"):
        values = sorted({r.get(key) for r in recs}, key=str)
        if len(values) > 1:
            lines.append(f"warning: the cells mix {key} ({', '.join(map(str, values))}); "
                         f"their points are not alike")
    return lines


def cmd_plot(args):
    from airec_jax.experiments import plots
    from airec_jax.io import OutputError, check_output_dir
    if not os.path.isdir(args.results):
        fail(f"results folder {args.results!r} not found")
    paper = None if args.no_paper else (args.paper or plots.find_paper_results())
    if args.paper and not args.no_paper:
        if not os.path.exists(args.paper):
            fail(f"--paper {args.paper!r} not found")
        _check_paper(args.paper)
    try:
        check_output_dir(args.results, "plot folder")
    except ConfigError as e:
        fail(str(e))
    if paper is None and not args.no_paper:
        print("the package's paper_results.json is missing (a broken install?); "
              "plotting without the paper's values")
    warnings = plot_warnings(args.results)
    if not plots.load_results(args.results) and not plots.load_peer_points(args.results):
        for line in warnings:
            sys.stderr.write(line + "\n")
        fail(f"no usable cells in {args.results!r} (no {os.path.join('cells', '*.json')} "
             f"there, nor summary.csv): nothing to plot; give the folder of a sweep "
             f"(airec sweep --out)")
    for line in warnings:
        sys.stderr.write(line + "\n")
    try:
        written = plots.make_all(args.results, paper)
    except OutputError as e:
        fail(str(e), code=1)
    for path in written:
        print(f"wrote {path}")
    return 0
