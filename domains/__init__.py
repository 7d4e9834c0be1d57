"""Domains shipped with airec-jax: the paper's two problems and two standard benchmarks."""
