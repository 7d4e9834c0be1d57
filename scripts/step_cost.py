#!/usr/bin/env python3
"""The cost model (issue #27): nanoseconds per simulated step, ours and the C++'s, and
ours split by phase.

For each cell (default: Maintenance medium POMCP and RAGE at 1024 sims, Assembly POMCP
and RAGE at 8192; also the hotel p85 and RockSample(7,8) at 1024, and with ``--rollout
preferred`` the POMCP cells with preferred-action rollouts, the C++'s
``--rolloutKnowledge 2``) it

1. counts the simulated steps (tree steps + rollout steps) of our episodes, exactly: the
   sequential reference search (which equals the lane engine bit for bit) replayed on
   the same episodes with counters, its returns checked against the timed run's;
2. times the streaming runner as ``airec run`` plays the cell on one JAX CPU device
   (compile excluded, fastest of --repeats), and divides by the count;
3. splits our time by **doubling ablation** (:mod:`airec_jax.search.phases`): for each
   phase, the same program with that phase computed twice (the second result discarded
   behind an optimisation barrier, or for in-place scatters the same scatter again with
   every index dropped), so episodes and loop trip counts stay identical; the extra time
   is the phase's marginal cost. What no phase claims is the loop itself (selects,
   carries, the iteration, the small per-lane bookkeeping);
4. with ``--cpp SOURCE_DIR`` (a local copy of the authors' ``src/rageplan``, built by
   ``scripts/peer_cpp.py``'s helpers with a step-counting patch) times the C++ on the same
   number of episodes and divides by its own counted steps.

Our programs run every loop as one compiled kernel on a CPU (airec_jax/xla/xla_flags.py),
so no kernel-level profile can see inside a lane step; that is why the split is by
ablation. Doubling measures a phase in the context of the others (caches warm, the
kernel's registers shared), so the shares are marginal costs, not a partition: read
them as where a cut would pay.

  python3 scripts/step_cost.py --cpp /path/to/rageplan --json results/bench/step_cost.json
  python3 scripts/step_cost.py --cells maintenance-pomcp --phases ucb,domain_step --episodes 10
  python3 scripts/step_cost.py --cells maintenance-pomcp --phases "" --latency-parallel 1,8

Run it on an idle core (taskset -c N): it takes minutes per cell (one compilation per
phase).
"""
import argparse
import datetime
import os
import platform
import sys
import time

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import jax  # noqa: E402
import numpy as np  # noqa: E402

from airec_jax.bench import peer_cpp as pc  # noqa: E402
from airec_jax.cli.args import (Parser, add_cell_args, add_option_arg, bucket_batch,  # noqa: E402
                                fail, int_arg)
from airec_jax.io import write_json_atomic  # noqa: E402
from airec_jax.play import reference, stream  # noqa: E402
from airec_jax.search import phases  # noqa: E402
from airec_jax.xla import xla_options  # noqa: E402

DEFAULT_CELLS = ("maintenance-pomcp", "maintenance-rage", "assembly-pomcp", "assembly-rage")
SIMS = {"maintenance": 1024, "assembly": 8192, "hotel": 1024, "rocksample": 1024}
# The hotel at the ECMR study's most accurate perception run here (insectHotel8.prob);
# RockSample(7,8), issue #29's problem.
SETTING = {"maintenance": "medium", "assembly": "default", "hotel": "p85",
           "rocksample": "7x8"}
# About 10 s per run and cell (RockSample PGS: about 10 s for its 2 episodes).
EPISODES = {"maintenance": 20, "assembly": 5, "hotel": 5, "rocksample": 2}


# ------------------------------------------------------------------ counting the steps

def count_steps(dom, cfg, knobs, keys, params):
    """(EpisodeResult, int64[E, 2] tree and rollout steps per episode) of the reference
    runner with its step counters (:func:`airec_jax.play.reference.run_episode_counted`)."""
    res, steps = xla_options.jit(jax.vmap(
        lambda k, p: reference.run_episode_counted(dom, cfg, k, p, knobs)))(keys, params)
    return res, np.asarray(steps, np.int64).sum(axis=1)


# ------------------------------------------------------------------ timing

def compiled_stream(dom, cfg, knobs, keys, params, lanes, group, doubled=()):
    phases.set_doubled(doubled)
    jax.clear_caches()         # the phase set is read at trace time
    try:
        return stream.run_stream.lower(dom, cfg, keys, params, knobs, lanes, group).compile()
    finally:
        phases.set_doubled(())


CLOCK = {"wall": time.perf_counter, "cpu": time.process_time}


def fastest(compiled, keys, params, knobs, repeats, warm=True, clock="wall"):
    """(fastest seconds of ``repeats`` runs by ``clock``, the last run's results); a
    first, untimed run if ``warm``. clock "cpu" is the process's CPU time (all threads),
    which other load on the core does not inflate."""
    out = jax.block_until_ready(compiled(keys, params, knobs)) if warm else None
    now, times = CLOCK[clock], []
    for _ in range(repeats):
        t0 = now()
        out = jax.block_until_ready(compiled(keys, params, knobs))
        times.append(now() - t0)
    return min(times), out


def cell_args(domain, planner, episodes, rng="threefry", rollout="uniform"):
    ap = Parser(prog="step_cost")
    add_cell_args(ap)
    # --rollout is POMCP's (PGS and RAGE roll out with PGS).
    return ap.parse_args(["--domain", domain, "--setting", SETTING[domain], "--planner",
                          planner, "--sims", str(SIMS[domain]), "--episodes", str(episodes),
                          "--rng", rng]
                         + (["--rollout", rollout] if planner == "pomcp" else []))


def measure_cell(name, args, cpp_exe):
    domain, planner = name.split("-")
    episodes = args.episodes or EPISODES[domain]
    dom, cfg, knobs, keys, params, lanes, group = bucket_batch(
        cell_args(domain, planner, episodes, args.rng, args.rollout))
    from airec_jax.search import capacity
    N = int(capacity.sims(cfg, knobs))
    rollout = f"-{args.rollout}" if planner == "pomcp" and args.rollout != "uniform" else ""
    row = {"cell": f"{domain}-{SETTING[domain]}-{planner}-{N}{rollout}", "episodes": episodes,
           "lanes": lanes}

    t0 = time.perf_counter()
    ref, steps = count_steps(dom, cfg, knobs, keys, params)
    row["count_seconds"] = time.perf_counter() - t0
    tree_steps, rollout_steps = int(steps[:, 0].sum()), int(steps[:, 1].sum())
    total = tree_steps + rollout_steps
    row.update(tree_steps=tree_steps, rollout_steps=rollout_steps, sim_steps=total)

    base_c = compiled_stream(dom, cfg, knobs, keys, params, lanes, group)
    base, out = fastest(base_c, keys, params, knobs, args.repeats, clock=args.clock)
    same = np.array_equal(np.asarray(out.discounted_return), np.asarray(ref.discounted_return))
    if not same:
        fail(f"{name}: the counting replay's returns differ from the timed run's")
    searches = int(np.asarray(out.steps).sum() - np.asarray(out.belief_empty).sum())
    row.update(ours_seconds=base, ours_ns_per_step=1e9 * base / total,
               simulations=N * searches, steps_per_simulation=total / max(1, N * searches),
               discounted_return_mean=float(np.mean(np.asarray(out.discounted_return))))
    print(f"{row['cell']}: {episodes} episodes, {total:,} simulated steps "
          f"({tree_steps:,} tree + {rollout_steps:,} rollout, "
          f"{row['steps_per_simulation']:.2f} per simulation); ours {base:.3f} s = "
          f"{row['ours_ns_per_step']:.1f} ns per step", flush=True)

    split = {}
    for ph in args.phases:
        if ph == "shaping" and not cfg.use_shaping:
            continue
        c = compiled_stream(dom, cfg, knobs, keys, params, lanes, group, doubled=(ph,))
        o2 = jax.block_until_ready(c(keys, params, knobs))                 # warm
        if not np.array_equal(np.asarray(o2.discounted_return),
                              np.asarray(out.discounted_return)):
            fail(f"{name}: doubling {ph} changed the episodes (a bug in its hook)")
        # Alternate base and variant runs (the machine drifts); keep the fastest of each.
        t = float("inf")
        for _ in range(args.repeats):
            t = min(t, fastest(c, keys, params, knobs, 1, warm=False, clock=args.clock)[0])
            base = min(base, fastest(base_c, keys, params, knobs, 1, warm=False,
                                     clock=args.clock)[0])
        split[ph] = t
        print(f"  {ph:15s} doubled {t:8.3f} s", flush=True)
    row["ours_seconds"] = base
    row["ours_ns_per_step"] = 1e9 * base / total
    row["phase_ns_per_step"] = {ph: 1e9 * max(0.0, t - base) / total for ph, t in split.items()}
    row["phase_doubled_seconds"] = split

    if cpp_exe:
        cell = pc.parse_cells(f"{domain}-{planner}", sims=N, setting=SETTING[domain],
                              rollout=args.rollout)[0]
        walls, cpp = [], None
        for i in range(args.repeats):
            cpp = pc.run_cpp(cpp_exe, cell, episodes,
                             os.path.join(args.workdir, f"{name}-{i}"), None)
            walls.append(cpp["cpu_seconds" if args.clock == "cpu" else "wall_seconds"])
        if "tree_steps" not in cpp:
            fail("the C++ build does not count its steps (rebuild: its patches changed)")
        cpp_total = cpp["tree_steps"] + cpp["rollout_steps"]
        row.update(cpp_seconds=min(walls), cpp_tree_steps=cpp["tree_steps"],
                   cpp_rollout_steps=cpp["rollout_steps"], cpp_sim_steps=cpp_total,
                   cpp_ns_per_step=1e9 * min(walls) / cpp_total,
                   cpp_searches=cpp["searches"],
                   cpp_ms_per_real_step=1e3 * min(walls) / cpp["searches"],
                   cpp_discounted_return_mean=cpp["discounted_return_mean"])
    return row


def plan_latency(calls=50, parallel_sims=1):
    """Milliseconds per warm ``airec_jax.Planner.plan`` call at 1024 sims on Maintenance
    medium (POMCP) from the initial belief: the median and the fastest of ``calls``,
    each with its own seed. ``parallel_sims`` W > 1: W simulations of the one tree at
    once (virtual visits: another search, not the sequential one)."""
    import airec_jax
    planner = airec_jax.Planner("maintenance", setting="medium", sims=1024,
                                parallel_sims=parallel_sims)
    belief = planner.initial_belief(seed=0)
    planner.plan(belief, seed=0)                 # compile
    times = []
    for i in range(calls):
        t0 = time.perf_counter()
        planner.plan(belief, seed=i)
        times.append(1e3 * (time.perf_counter() - t0))
    return {"calls": calls, "parallel_sims": parallel_sims,
            "median_ms": float(np.median(times)), "fastest_ms": min(times)}


def parallel_list(text):
    """--latency-parallel: a comma list of W in 1..32 (simulations per tree at once)."""
    try:
        ws = [int(w) for w in text.split(",") if w.strip()]
    except ValueError:
        ws = []
    if not ws or any(not 1 <= w <= 32 for w in ws):
        raise argparse.ArgumentTypeError(
            f"a comma list of integers in 1..32 (simulations per tree at once), got {text!r}")
    return ws


def print_table(rows, phase_names):
    cells = [r["cell"] for r in rows]
    w = max(14, *(len(c) for c in cells))
    print()
    print("ns per simulated step (tree + rollout steps, counted); ours split by doubling "
          "ablation")
    print(f"{'':18s}" + "".join(f"{c:>{w + 1}s}" for c in cells))

    def line(label, vals, fmt="{:.1f}"):
        print(f"{label:18s}" + "".join(f"{(fmt.format(v) if v is not None else '-'):>{w + 1}s}"
                                       for v in vals))

    line("steps / sim", [r["steps_per_simulation"] for r in rows], "{:.2f}")
    line("ours", [r["ours_ns_per_step"] for r in rows])
    line("C++", [r.get("cpp_ns_per_step") for r in rows])
    line("ours / C++", [r["ours_ns_per_step"] / r["cpp_ns_per_step"]
                        if "cpp_ns_per_step" in r else None for r in rows], "{:.2f}")
    for ph in phase_names:
        line(f"  {ph}", [r["phase_ns_per_step"].get(ph) for r in rows])
    line("  (unclaimed)", [r["ours_ns_per_step"] - sum(r["phase_ns_per_step"].values())
                           for r in rows])


def main():
    ap = Parser(prog="step_cost", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", default=",".join(DEFAULT_CELLS),
                    help="comma list of DOMAIN-PLANNER (maintenance|assembly|hotel|"
                         "rocksample, pomcp|pgs|rage)")
    ap.add_argument("--episodes", type=int_arg("episodes", 1), default=None,
                    help="episodes per cell (seed 0), ours and the C++'s (default: "
                         f"{', '.join(f'{d} {n}' for d, n in EPISODES.items())})")
    ap.add_argument("--repeats", type=int_arg("repeats", 1), default=2)
    ap.add_argument("--clock", choices=sorted(CLOCK), default="wall",
                    help="what every time is: wall seconds (an idle core) or process CPU "
                         "seconds (ours and the C++'s alike; for a core shared with other "
                         "work)")
    add_option_arg(ap, "rng")
    add_option_arg(ap, "rollout")
    ap.add_argument("--phases", default=",".join(phases.PHASES),
                    help=f"comma list of phases to double ({', '.join(phases.PHASES)}); "
                         "empty: none")
    ap.add_argument("--cpp", default=None, metavar="SOURCE_DIR",
                    help="local copy of intention_recognition_ros/src/rageplan")
    ap.add_argument("--workdir", default=None, help="C++ run folders (default: a temp dir)")
    ap.add_argument("--no-plan-latency", dest="plan_latency", action="store_false",
                    help="skip the Planner.plan latency (median of 50 warm calls)")
    ap.add_argument("--latency-parallel", type=parallel_list, default=[1], metavar="W,...",
                    help="the latency also with W simulations of the tree at once "
                    "(--parallel-sims; W > 1 is another search); default 1")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    names = [c for c in args.cells.split(",") if c]
    for c in names:
        d, _, p = c.partition("-")
        if d not in SIMS or p not in ("pomcp", "pgs", "rage"):
            ap.error(f"--cells: {c!r} is not DOMAIN-PLANNER with DOMAIN in "
                     f"{', '.join(SIMS)} and PLANNER in pomcp, pgs, rage")
    if args.rollout not in pc.ROLLOUTS:
        ap.error(f"--rollout must be one of {', '.join(pc.ROLLOUTS)}; got {args.rollout!r}")
    args.phases = [p for p in args.phases.split(",") if p]
    bad = sorted(set(args.phases) - set(phases.PHASES))
    if bad:
        ap.error(f"--phases: unknown {', '.join(bad)}; allowed: {', '.join(phases.PHASES)}")
    cpp_exe = None
    if args.cpp:
        try:
            cpp_exe = pc.build(pc.validate_source(args.cpp))["exe"]
        except pc.PeerError as e:
            ap.error(str(e))
    if args.workdir is None:
        import tempfile
        args.workdir = tempfile.mkdtemp(prefix="step_cost_")

    rows = [measure_cell(n, args, cpp_exe) for n in names]
    print_table(rows, args.phases)
    latency = None
    if args.plan_latency:
        # the latency is of uniform POMCP: a --rollout preferred run has no C++ figure
        cpp_row = next((r for r in rows if r["cell"] == "maintenance-medium-pomcp-1024"
                        and "cpp_ms_per_real_step" in r), None)
        cpp_ms = cpp_row["cpp_ms_per_real_step"] if cpp_row else None
        print()
        runs = []
        for w in args.latency_parallel:
            lat = plan_latency(parallel_sims=w)
            lat["cpp_ms_per_real_step"] = cpp_ms
            runs.append(lat)
            what = "" if w == 1 else f", {w} simulations at once (another search)"
            print(f"Planner.plan, Maintenance medium POMCP 1024 sims{what}, initial belief, "
                  f"warm: median {lat['median_ms']:.2f} ms, fastest {lat['fastest_ms']:.2f} ms "
                  f"of {lat['calls']} calls; C++ per real step of the same cell: "
                  + (f"{cpp_ms:.2f} ms" if cpp_ms else
                     "not run (--cpp, maintenance-pomcp, uniform rollouts)"))
        # The first run's figures at the top level, as before; every run under "runs".
        latency = dict(runs[0], runs=runs)
    if args.json:
        from airec_jax.play.runner import environment
        write_json_atomic(args.json, {
            "command": " ".join(sys.argv), "episodes_seed": 0, "repeats": args.repeats, "rng": args.rng,
            "rollout": args.rollout,
            "clock": args.clock,
            "rows": rows, "plan_latency": latency, **environment(),
            "cpu": platform.processor() or platform.machine(),
            "finished_at": datetime.datetime.now(datetime.timezone.utc).isoformat()})
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
