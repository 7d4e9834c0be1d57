"""Compile-time option for the planner executables: XLA's classic CPU fusion emitter.

Our programs are long chains of small integer fusions inside nested while loops (one
Maintenance POMCP executable has about 470 fusions). XLA 0.10's default CPU path emits
every fusion through its MLIR fusion emitters, which spend most of the compile in MLIR
pattern rewriting; the classic LLVM IR emitter builds the same kernels about a quarter
faster. Both emit the same arithmetic, so every result is bit-identical (the committed
cells are verified with ``scripts/verify_cells.py``) and run time is unchanged
(``scripts/compile_profile.py --compare-emitters`` prints both).

The option goes into each jit (``jax.jit(..., compiler_options=...)``), never into
``XLA_FLAGS``: it holds for a user's process whatever JAX was initialised with, and only
for our executables. It is passed on the JAX versions it was measured on
(:data:`TESTED_VERSIONS`); elsewhere nothing is passed (an option a newer XLA does not
know would fail the compile). ``AIREC_JAX_FUSION_EMITTERS=1`` keeps XLA's default.
The option is a CPU one; other backends ignore it.
"""
from __future__ import annotations

import functools
import os

TESTED_VERSIONS = ((0, 10, 0), (0, 11, 0))       # [low, high): 0.10.x


@functools.lru_cache(maxsize=None)
def compiler_options() -> dict:
    """The compiler options every planner executable is compiled with (maybe empty)."""
    import jax

    from airec_jax.xla.cpu_rng import _version
    lo, hi = TESTED_VERSIONS
    if os.environ.get("AIREC_JAX_FUSION_EMITTERS", "0") == "1":
        return {}
    if not lo <= _version(jax.__version__) < hi:
        return {}
    return {"xla_cpu_use_fusion_emitters": False}


def jit(fun, **kwargs):
    """``jax.jit`` with :func:`compiler_options`."""
    import jax
    return jax.jit(fun, compiler_options=compiler_options() or None, **kwargs)
