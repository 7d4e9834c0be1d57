#!/usr/bin/env python3
"""What single ``jax.random`` calls cost per lane inside a jitted loop on the CPU, as the
lane engine makes them: ``--lanes`` vmapped lanes, ``--iterations`` iterations of a
``fori_loop``, process CPU time per lane and iteration, with the package's unrolled
threefry lowering (``airec_jax.xla.cpu_rng``) and small-loop flag, as ``airec run`` has them.

  python3 scripts/rng_microbench.py [--lanes 8] [--iterations 200000] [--actions 7]

Cases: ``fold_in`` alone (one threefry block); ``fold_in`` + ``split`` (what
``search_core.step_keys`` does); ``fold_in`` + ``uniform(A)`` + argmax (a tie-break or a
uniform rollout action); and a bare threefry2x32 block in a plain elementwise fusion
(``--actions`` blocks per lane), for the price of the arithmetic itself.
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


def cases(A):
    from jax._src.random import threefry2x32 as tf

    def fold(k, i):
        return jax.random.key_data(jax.random.fold_in(k, i))[0].astype(jnp.float32)

    def fold_split(k, i):
        a, b = jax.random.split(jax.random.fold_in(k, i))
        return (jax.random.key_data(a)[0] ^ jax.random.key_data(b)[1]).astype(jnp.float32)

    def fold_uniform_argmax(k, i):
        return jnp.argmax(jax.random.uniform(jax.random.fold_in(k, i), (A,))).astype(
            jnp.float32)

    def bare_blocks(k, i):
        kd = jax.random.key_data(k)
        c = jnp.arange(A, dtype=jnp.uint32) + i.astype(jnp.uint32)
        b1, b2 = tf.threefry2x32_p.bind(jnp.broadcast_to(kd[0], (A,)),
                                        jnp.broadcast_to(kd[1], (A,)),
                                        jnp.zeros((A,), jnp.uint32), c)
        return jnp.sum(b1 ^ b2).astype(jnp.float32)

    return {"fold_in": fold, "fold_in + split": fold_split,
            f"fold_in + uniform({A}) + argmax": fold_uniform_argmax,
            f"{A} bare threefry blocks": bare_blocks}


def main():
    ap = argparse.ArgumentParser(prog="rng_microbench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lanes", type=int, default=8)
    ap.add_argument("--iterations", type=int, default=200_000)
    ap.add_argument("--actions", type=int, default=7)
    args = ap.parse_args()
    if min(args.lanes, args.iterations, args.actions) < 1:
        ap.error("--lanes, --iterations and --actions must be positive integers")
    cpu_rng.apply()
    L, T = args.lanes, args.iterations
    keys = jax.random.split(jax.random.key(0), L)
    print(f"{L} lanes, {T} iterations, process CPU ns per lane and iteration "
          f"(jax {jax.__version__}, unrolled threefry: {cpu_rng.APPLIED})")
    for name, one in cases(args.actions).items():
        def body(i, acc, one=one):
            return acc + jax.vmap(one, in_axes=(0, None))(keys, i)
        run = jax.jit(lambda: jax.lax.fori_loop(0, T, body, jnp.zeros(L)))
        jax.block_until_ready(run())
        c0 = time.process_time()
        jax.block_until_ready(run())
        print(f"  {name:34s} {1e9 * (time.process_time() - c0) / (T * L):8.1f}")


if __name__ == "__main__":
    main()
