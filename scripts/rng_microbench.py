#!/usr/bin/env python3
"""What single ``jax.random`` calls cost per lane inside a jitted loop on the CPU, as the
lane engine makes them: ``--lanes`` vmapped lanes, ``--iterations`` iterations of a
``fori_loop``, process CPU time per lane and iteration, with the package's unrolled
threefry lowering (``airec_jax.xla.cpu_rng``) and small-loop flag, as ``airec run`` has them.

  python3 scripts/rng_microbench.py [--lanes 8] [--iterations 200000] [--actions 7]
      [--rng threefry|threefry13|jax]

Keys: ``--rng`` the planner's generator (``airec_jax.rng``, default ``threefry``, as every
planner program draws since the planner computes threefry itself) or ``jax``, JAX's own
threefry primitive (what the planner used before).

Cases: ``fold_in`` alone (one threefry block); ``fold_in`` + ``split`` (what
``search_core.step_keys`` does); ``fold_in`` + ``uniform(A)`` + ``jnp.argmax`` (a tie-break
or a uniform rollout action, as ``tree.random_choice`` took it before) and the same with
``tree.first_max`` (as it takes it now: the same index); and ``--actions`` bare
threefry2x32 blocks in a plain elementwise fusion, for the price of the arithmetic itself.
"""
import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + " --xla_force_host_platform_device_count=1").strip()

import airec_jax  # noqa: E402,F401  (sets the small-loop flag before JAX starts)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from airec_jax.xla import cpu_rng  # noqa: E402


def cases(A, rng):
    from airec_jax import rng as planner_rng
    from airec_jax.search.tree import first_max

    def fold(k, i):
        return jax.random.key_data(jax.random.fold_in(k, i))[0].astype(jnp.float32)

    def fold_split(k, i):
        a, b = jax.random.split(jax.random.fold_in(k, i))
        return (jax.random.key_data(a)[0] ^ jax.random.key_data(b)[1]).astype(jnp.float32)

    def fold_uniform_argmax(k, i):
        return jnp.argmax(jax.random.uniform(jax.random.fold_in(k, i), (A,))).astype(
            jnp.float32)

    def fold_uniform_first_max(k, i):
        return first_max(jax.random.uniform(jax.random.fold_in(k, i), (A,))).astype(
            jnp.float32)

    def bare_blocks(k, i):
        kd = jax.random.key_data(k)
        c = jnp.arange(A, dtype=jnp.uint32) + i.astype(jnp.uint32)
        k0, k1 = jnp.broadcast_to(kd[0], (A,)), jnp.broadcast_to(kd[1], (A,))
        if rng == "jax":
            from jax._src.random import threefry2x32 as tf
            b1, b2 = tf.threefry2x32_p.bind(k0, k1, jnp.zeros((A,), jnp.uint32), c)
        else:
            b1, b2 = planner_rng.threefry2x32(k0, k1, jnp.zeros((A,), jnp.uint32), c,
                                              planner_rng.ROUNDS[rng])
        return jnp.sum(b1 ^ b2).astype(jnp.float32)

    return {"fold_in": fold, "fold_in + split": fold_split,
            f"fold_in + uniform({A}) + argmax": fold_uniform_argmax,
            f"fold_in + uniform({A}) + first_max": fold_uniform_first_max,
            f"{A} bare threefry blocks": bare_blocks}


def main():
    ap = argparse.ArgumentParser(prog="rng_microbench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lanes", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=200_000)
    ap.add_argument("--actions", type=int, default=7)
    ap.add_argument("--rng", choices=("threefry", "threefry13", "jax"), default="threefry",
                    help="the planner's generator, or JAX's own threefry (default: threefry)")
    args = ap.parse_args()
    if min(args.lanes, args.iterations, args.actions) < 1:
        ap.error("--lanes, --iterations and --actions must be positive integers")
    cpu_rng.apply()
    L, T = args.lanes, args.iterations
    raw = jax.random.split(jax.random.PRNGKey(0), L)
    if args.rng == "jax":
        keys = jax.random.wrap_key_data(raw)
    else:
        from airec_jax import rng as planner_rng
        keys = jax.vmap(lambda r: planner_rng.wrap(args.rng, r))(raw)
    print(f"{L} lanes, {T} iterations, process CPU ns per lane and iteration, fastest of "
          f"3 (jax {jax.__version__}, keys: {args.rng}, unrolled threefry lowering: "
          f"{cpu_rng.APPLIED})")
    for name, one in cases(args.actions, args.rng).items():
        def body(i, acc, one=one):
            return acc + jax.vmap(one, in_axes=(0, None))(keys, i)
        run = jax.jit(lambda: jax.lax.fori_loop(0, T, body, jnp.zeros(L)))
        jax.block_until_ready(run())
        best = float("inf")
        for _ in range(3):
            c0 = time.process_time()
            jax.block_until_ready(run())
            best = min(best, time.process_time() - c0)
        print(f"  {name:38s} {1e9 * best / (T * L):8.1f}")


if __name__ == "__main__":
    main()
