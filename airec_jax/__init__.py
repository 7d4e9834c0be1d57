"""airec-jax: a JAX-vectorised batch POMCP / RAGE planner for active intention recognition."""
__version__ = "0.1.0"
