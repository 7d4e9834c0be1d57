"""CPU speed-up: lower threefry2x32 unrolled instead of as a rolled loop.

On the CPU, JAX lowers every ``jax.random`` call to a small ``while`` loop (5 iterations)
to save compile time. Inside our planner loops each random call then costs a nested loop
with its own per-iteration overhead, which made the random draws, not the model, the
largest cost of a simulation step. The unrolled lowering is the same algorithm (GPU
backends use it), so every random number is bit-identical; only speed and compile time
change. If JAX's private layout moves, we keep the default lowering and say so.
"""
from __future__ import annotations

import functools
import warnings

APPLIED = False


def apply() -> bool:
    global APPLIED
    if APPLIED:
        return True
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as tf

        rule = mlir.lower_fun(functools.partial(tf._threefry2x32_lowering,
                                                use_rolled_loops=False),
                              multiple_results=True)
        mlir.register_lowering(tf.threefry2x32_p, rule, platform="cpu")
        APPLIED = True
    except Exception as e:  # noqa: BLE001 - an optimisation only
        warnings.warn(f"airec_jax: could not unroll threefry on the CPU ({e}); "
                      "results are unchanged, simulations will be slower")
    return APPLIED
