#!/usr/bin/env python3
"""Side-by-side peer benchmark: our batched JAX POMCP against pomdp_py's POMCP.

  python scripts/peer_pomdp_py.py [--sims 1024] [--episodes-ours 100] [--episodes-peer 10]
                                  [--json PATH]

For Tiger and RockSample(7,8) it prints our simulations per second (compile excluded, all
episodes batched), pomdp_py's (total simulations / wall time inside planner.plan, one
episode at a time), the ratio ours/peer, and both mean discounted returns +- SE, followed
by the list of the remaining differences between the two models/planners.

pomdp_py runs its shipped Tiger and RockSample problem classes, configured like ours:
same rewards, noise, discount 0.95, UCB constant = reward range (110 / 20), N simulations
per step, uniform random legal rollouts, depth 89, N particles with pomdp_py's own
particle reinvigoration. pomdp_py's Tiger resets after an open; its episodes are stopped
at the first open (and --peer-tiger terminal adds an absorbing terminal state instead).

pomdp_py is an optional dependency: pip install -e '.[bench]'.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from airec_jax.cli.args import int_arg  # noqa: E402
from airec_jax.bench import peer  # noqa: E402  (numpy only; pomdp_py is imported lazily)

DOMAINS = {"tiger": ("Tiger", None), "rocksample": ("RockSample(7,8)", "7x8")}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sims", type=int_arg("sims", 1), default=1024,
                    help="simulations per step (and particles) for both planners")
    ap.add_argument("--episodes-ours", type=int_arg("episodes-ours", 1), default=100)
    ap.add_argument("--episodes-peer", type=int_arg("episodes-peer", 1), default=10)
    ap.add_argument("--episodes-ours-rocksample", type=int_arg("episodes-ours-rocksample", 1), default=None,
                    help="RockSample episodes for ours (default: --episodes-ours)")
    ap.add_argument("--episodes-peer-rocksample", type=int_arg("episodes-peer-rocksample", 1), default=None,
                    help="RockSample episodes for pomdp_py (default: --episodes-peer; "
                         "about a minute each at 1024 sims)")
    ap.add_argument("--domains", default="tiger,rocksample",
                    help="comma list out of: tiger, rocksample")
    ap.add_argument("--peer-tiger", choices=("shipped", "terminal"), default="shipped",
                    help="pomdp_py Tiger: the shipped resetting model (episodes stopped at "
                         "the first open) or the shipped classes with a terminal state")
    ap.add_argument("--peer-tree-reuse", choices=("on", "off"), default="on",
                    help="on: pomdp_py keeps the subtree after each real step (its default); "
                         "off: every search starts on a fresh tree, as ours does")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the full results here")
    args = ap.parse_args(argv)
    doms = [d.strip() for d in args.domains.split(",") if d.strip()]
    bad = [d for d in doms if d not in DOMAINS]
    if bad or not doms:
        ap.error(f"--domains: unknown {bad or doms!r}; allowed: tiger, rocksample")
    if args.seed < 0:
        ap.error("--seed must be a non-negative integer")
    args.domain_list = doms
    return args


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def fmt_ret(r):
    return (f"{r['discounted_return_mean']:7.2f} +- {r['discounted_return_se']:5.2f} "
            f"(E={r['episodes']})")


def main(argv=None):
    args = parse_args(argv)
    if not peer.have_pomdp_py():
        print("pomdp_py is not installed: pip install -e '.[bench]'  (or pip install pomdp-py)")
        return 2

    from airec_jax.play.runner import device_name, git_commit, run_cell
    import jax

    load0 = os.getloadavg()
    rows = []
    for dom in args.domain_list:
        label, setting = DOMAINS[dom]
        e_ours = args.episodes_ours
        e_peer = args.episodes_peer
        reuse = args.peer_tree_reuse == "on"
        if dom == "rocksample":
            e_ours = args.episodes_ours_rocksample or e_ours
            e_peer = args.episodes_peer_rocksample or e_peer
        log(f"[{label}] ours: {e_ours} episodes x {args.sims} sims (batched) ...")
        t0 = time.perf_counter()
        ours = run_cell(dom, setting, "pomcp", args.sims, e_ours, args.seed)
        log(f"[{label}] ours done in {time.perf_counter() - t0:.1f} s "
            f"(compile {ours['compile_seconds']:.1f} s)")
        log(f"[{label}] pomdp_py: {e_peer} episodes x {args.sims} sims ...")
        if dom == "tiger":
            theirs = peer.run_peer_tiger(args.sims, e_peer, args.seed, args.peer_tiger,
                                         progress=log, tree_reuse=reuse)
        else:
            theirs = peer.run_peer_rocksample(args.sims, e_peer, args.seed, progress=log,
                                              tree_reuse=reuse)
        ours.pop("traces", None)
        rows.append({"domain": dom, "label": label, "ours": ours, "peer": theirs,
                     "ratio_sims_per_second": peer.ratio(ours["sims_per_second"],
                                                         theirs["sims_per_second"])})
    load1 = os.getloadavg()

    print(f"airec-jax POMCP vs pomdp_py POMCP: {args.sims} sims/step, {args.sims} particles, "
          f"depth 89, discount 0.95, seed {args.seed}")
    print(f"ours: airec-jax (jax {jax.__version__}, {device_name()}), all episodes batched, "
          f"compile excluded; peer: pomdp-py {peer.pomdp_py_version()}, one episode at a "
          f"time, sims/s = simulations / time in plan()")
    print(f"load average (1 min) {load0[0]:.2f} before, {load1[0]:.2f} after, "
          f"{os.cpu_count()} CPUs")
    print()
    head = (f"{'domain':16s} {'ours sims/s':>12s} {'peer sims/s':>12s} {'ours/peer':>10s}   "
            f"{'ours disc. return':>27s}   {'peer disc. return':>27s}   "
            f"{'steps ours/peer':>15s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        o, p = r["ours"], r["peer"]
        print(f"{r['label']:16s} {o['sims_per_second']:12.0f} {p['sims_per_second']:12.0f} "
              f"{r['ratio_sims_per_second']:9.2f}x   {fmt_ret(o):>27s}   {fmt_ret(p):>27s}   "
              f"{o['mean_steps']:7.1f}/{p['mean_steps']:<7.1f}")
    print()
    for r in rows:
        o, p = r["ours"], r["peer"]
        extra = f", peer Tiger model: {args.peer_tiger}" if r["domain"] == "tiger" else ""
        extra += f", peer tree reuse: {args.peer_tree_reuse}"
        print(f"{r['label']}: ours {o['episodes']} eps in {o['wall_seconds']:.1f} s "
              f"(+{o['compile_seconds']:.1f} s compile), belief-empty {o['belief_empty_episodes']}; "
              f"peer {p['total_simulations']} sims in {p['planning_seconds']:.1f} s planning, "
              f"particle deprivations {p['deprivations']}, belief-empty "
              f"{p['belief_empty_episodes']}{extra}")
    print()
    print("Differences between the two models/planners:")
    notes = list(peer.MISMATCH_NOTES["common"])
    for r in rows:
        notes += peer.MISMATCH_NOTES[r["domain"]]
    if args.peer_tiger == "terminal" and "tiger" in args.domain_list:
        notes.append("(this run: --peer-tiger terminal, so pomdp_py plans for a terminating "
                     "Tiger; its rollouts still run to depth 89 in the absorbing state)")
    notes.append("Both sides are timed on the same CPU under whatever load is running; "
                 "returns with few episodes have wide standard errors.")
    for n in notes:
        print(f"  * {n}")

    if args.json:
        from airec_jax.io import write_json_atomic
        write_json_atomic(args.json, {
            "command": " ".join([os.path.basename(sys.executable)] + sys.argv),
            "args": {k: v for k, v in vars(args).items()},
            "git_commit": git_commit(), "loadavg_before": load0, "loadavg_after": load1,
            "rows": rows, "notes": notes})
        print("wrote", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
