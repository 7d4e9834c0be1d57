"""CPU speed-up: lower threefry2x32 unrolled instead of as a rolled loop.

On the CPU, JAX lowers every ``jax.random`` call to a small ``while`` loop (5 iterations)
to save compile time. Inside our planner loops each random call then costs a nested loop
with its own per-iteration overhead, which made the random draws, not the model, the
largest cost of a simulation step. The unrolled lowering is the same algorithm (GPU
backends use it), so every random number is bit-identical; only speed and compile time
change. If JAX's private layout moves, we keep the default lowering and say so.

Scope: it replaces a private lowering rule inside JAX (``jax._src``), process-wide, for
the CPU only. It is applied when a planner first runs (:func:`apply`, called by
``runner.enable_compilation_cache``, ``batch.compile_batch`` and ``api.Planner``), never at
``import airec_jax``, and only on the JAX versions it was tested on
(:data:`TESTED_VERSIONS`, 0.4.30 .. 0.10.x); elsewhere it is skipped with a warning.
``AIREC_JAX_UNROLL_RNG=0`` switches it off.
"""
from __future__ import annotations

import functools
import os
import re
import warnings

APPLIED = False
_TRIED = False
TESTED_VERSIONS = ((0, 4, 30), (0, 11, 0))     # [low, high): 0.4.30 .. 0.10.x


def _version(text: str) -> tuple:
    return tuple(int(x) for x in re.findall(r"\d+", text)[:3])


def tested(version: str) -> bool:
    lo, hi = TESTED_VERSIONS
    return lo <= _version(version) < hi


def apply() -> bool:
    """Register the unrolled CPU lowering once (True if it is in place)."""
    global APPLIED, _TRIED
    if APPLIED or _TRIED:
        return APPLIED
    _TRIED = True
    if os.environ.get("AIREC_JAX_UNROLL_RNG", "1") == "0":
        return False
    import jax
    if not tested(jax.__version__):
        warnings.warn(f"airec_jax: JAX {jax.__version__} is outside the versions the "
                      "threefry CPU lowering change was tested on (0.4.30 .. 0.10.x); "
                      "keeping JAX's default lowering (results are unchanged, "
                      "simulations will be slower)")
        return False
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
