"""airec-jax: a JAX-vectorised batch POMCP / RAGE planner for active intention recognition."""
from airec_jax import cpu_rng as _cpu_rng

_cpu_rng.apply()

__version__ = "0.1.0"
