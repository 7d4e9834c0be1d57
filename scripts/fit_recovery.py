"""Recovery study for ``airec fit`` and the closed loop (issue #15 item 4).

1. Recovery: Maintenance traces simulated with known parameters by the planning-free
   policy of :func:`airec_jax.analysis.fit.simulate` (expertise 0.5 / 0.75 / 0.9, accuracy 0.85,
   25 / 100 / 400 episodes), fitted by maximum likelihood; prints true value, estimate,
   stderr, |z| and writes results/fit/recovery.json with provenance.
2. Closed loop (``--closed-loop``): fit on simulated traces at the true setting, then
   play the same seeded episodes in the *true* world with a planner whose model uses
   (a) the true and (b) the fitted parameters. The stock runner uses one parameter set
   for world and model, so this uses :func:`run_mismatched` (the lock-step runner with
   the world's step on separate parameters; with equal parameters it reproduces
   ``airec run`` exactly, which the script checks).

    nice python3 scripts/fit_recovery.py [--episodes 25 100 400] [--closed-loop]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from airec_jax.analysis import fit  # noqa: E402
from airec_jax.play.runner import (device_name, enable_compilation_cache, git_commit,  # noqa: E402
                              mean_se)


# ---- closed loop: world on true parameters, planner on its own -----------------------
def run_mismatched(domain, cfg, keys, params, env_params, knobs):
    """Episodes with the planner's model on ``params`` and the world on ``env_params``
    (both with a leading [B] axis): the lock-step runner, which takes both."""
    from airec_jax.play.lockstep import run_batch_lockstep
    return run_batch_lockstep(domain, cfg, keys, params, knobs, env_params)


def closed_loop(args, log):
    from airec_jax.play import runner
    from airec_jax.play.batch import batch_keys
    spec, cfg, knobs = runner.build("maintenance", args.setting, args.planner, args.sims)
    dom = spec.domain
    true = {k: float(v) for k, v in dom.make_params(**spec.params).items()}
    tr = fit.simulate(args.fit_episodes, true["expertise"], true["accuracy"],
                      seed=args.seed + 1)
    r = fit.fit_traces(tr)
    fitted = {k: r[k]["estimate"] for k in fit.PARAMS}
    log(f"closed loop: {args.setting} (expertise {true['expertise']}, accuracy "
        f"{true['accuracy']}); fitted on {args.fit_episodes} simulated episodes: "
        + ", ".join(f"{k} {r[k]['estimate']:.4f} +- {r[k]['stderr']:.4f}"
                    for k in fit.PARAMS))
    E = args.loop_episodes
    keys = batch_keys(args.seed, np.arange(E))
    bp = lambda p: runner.batched_params(dom, p, E)
    out = {"true_params": true, "fitted": {k: r[k] for k in fit.PARAMS},
           "fit_episodes": args.fit_episodes, "planner": args.planner, "sims": args.sims,
           "episodes": E, "seed": args.seed, "setting": args.setting}
    rets = {}
    for name, model in (("true", true), ("fitted", fitted)):
        t0 = time.perf_counter()
        res = jax.block_until_ready(run_mismatched(dom, cfg, keys, bp(model), bp(true), knobs))
        rets[name] = np.asarray(res.discounted_return, np.float64)
        m, se = mean_se(rets[name])
        out[name] = {"discounted_return_mean": m, "discounted_return_se": se,
                     "mean_steps": float(np.mean(np.asarray(res.steps))),
                     "episode_returns": rets[name].tolist(),
                     "seconds": time.perf_counter() - t0}
        log(f"  planner model {name:6s}: discounted return {m:8.3f} +- {se:.3f}  "
            f"({time.perf_counter() - t0:.0f} s)")
    d = rets["fitted"] - rets["true"]
    dm, dse = mean_se(d)
    out["paired_difference"] = {"mean": dm, "se": dse}
    log(f"  fitted - true (paired, same seeds): {dm:+.3f} +- {dse:.3f}")
    if args.check_runner:
        ref = runner.run_cell("maintenance", args.setting, args.planner, args.sims, E,
                              args.seed)
        same = np.array_equal(np.asarray(ref["episode_returns"], np.float32),
                              rets["true"].astype(np.float32))
        out["true_model_reproduces_airec_run"] = bool(same)
        log(f"  true-model run equals airec run's episode returns: {same}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, nargs="+", default=[25, 100, 400])
    ap.add_argument("--expertise", type=float, nargs="+", default=[0.5, 0.75, 0.9])
    ap.add_argument("--accuracy", type=float, default=0.85)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--labels", action="store_true", help="also fit with activity labels")
    ap.add_argument("--no-recovery", action="store_true")
    ap.add_argument("--closed-loop", action="store_true")
    ap.add_argument("--setting", default="medium")
    ap.add_argument("--planner", default="pomcp")
    ap.add_argument("--sims", type=int, default=256)
    ap.add_argument("--loop-episodes", type=int, default=100)
    ap.add_argument("--fit-episodes", type=int, default=100)
    ap.add_argument("--check-runner", action="store_true",
                    help="check the true-model run against airec run (costs a third run)")
    ap.add_argument("--out", default="results/fit/recovery.json")
    args = ap.parse_args(argv)
    enable_compilation_cache()
    lines = []

    def log(s):
        print(s, flush=True)
        lines.append(s)

    doc = {"command": " ".join(["python3"] + sys.argv), "config": vars(args),
           "seed": args.seed, "git_commit": git_commit(), "jax_version": jax.__version__,
           "device": device_name(), "policy": "fit.simulate (reactive, eps 0.1)"}
    if not args.no_recovery:
        rows = []
        log(f"{'labels':6s} {'param':9s} {'true':>5s} {'episodes':>8s} {'estimate':>9s} "
            f"{'stderr':>8s} {'|z|':>5s}")
        for e in args.expertise:
            for i, n in enumerate(args.episodes):
                tr = fit.simulate(n, e, args.accuracy, seed=args.seed * 1000 + 17 * i
                                  + int(round(100 * e)))
                for labels in ((False, True) if args.labels else (False,)):
                    t0 = time.perf_counter()
                    r = fit.fit_traces(tr, use_labels=labels)
                    for k, true in (("expertise", e), ("accuracy", args.accuracy)):
                        est, se = r[k]["estimate"], r[k]["stderr"]
                        z = abs(est - true) / se
                        rows.append(dict(param=k, true=true, episodes=n, labels=labels,
                                         estimate=est, stderr=se, abs_z=z,
                                         steps=r["steps"], iterations=r["iterations"],
                                         seconds=time.perf_counter() - t0))
                        log(f"{str(labels):6s} {k:9s} {true:5.2f} {n:8d} {est:9.4f} "
                            f"{se:8.4f} {z:5.2f}")
        zs = np.array([r["abs_z"] for r in rows])
        log(f"{np.mean(zs < 1):.2f} of |z| < 1, {np.mean(zs < 2):.2f} < 2, max {zs.max():.2f}")
        doc["recovery"] = rows
    if args.closed_loop:
        doc["closed_loop"] = closed_loop(args, log)
    doc["log"] = lines
    from airec_jax.io import write_json_atomic
    write_json_atomic(args.out, doc)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
