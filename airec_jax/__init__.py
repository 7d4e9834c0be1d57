"""airec-jax: a JAX-vectorised batch POMCP / RAGE planner for active intention recognition.

The public API (imported lazily, so ``import airec_jax`` stays cheap and imports no JAX;
it only adds one XLA CPU flag to ``XLA_FLAGS``, :mod:`airec_jax.xla.xla_flags`):

* :func:`get_domain` (a registered domain and setting, a :class:`DomainSpec`),
* :class:`Planner` (``initial_belief`` / ``plan`` / ``update``, one real step at a time),
* :func:`evaluate` (seeded episodes batched; what ``airec run`` runs), and
  :func:`evaluate_cells` (several cells as one batch; what ``airec sweep`` runs),
* :class:`Domain`, :func:`check_domain` (writing a domain: docs/domains.md),
  :class:`TabularDomain` (a POMDP from NumPy tables: docs/domains.md#tables-as-a-domain),
* :class:`ConfigError` (bad input: a ValueError naming the argument).
"""
__version__ = "0.1.0"

# Before JAX starts a backend: run every while loop of our programs as one kernel
# (airec_jax/xla/xla_flags.py says why; AIREC_XLA_SMALL_LOOPS=0 keeps XLA's default).
from airec_jax.xla import xla_flags as _xla_flags  # noqa: E402

_xla_flags.apply()

_API = {
    "get_domain": "airec_jax.api", "Planner": "airec_jax.api", "Belief": "airec_jax.api",
    "Plan": "airec_jax.api", "evaluate": "airec_jax.api", "Evaluation": "airec_jax.api",
    "evaluate_cells": "airec_jax.api",
    "Domain": "airec_jax.model.domain", "DomainSpec": "airec_jax.model.domain",
    "check_domain": "airec_jax.model.domain", "DomainCheckError": "airec_jax.model.domain",
    "ConfigError": "airec_jax.options", "TabularDomain": "airec_jax.model.tabular",
}

__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        import importlib
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'airec_jax' has no attribute {name!r}")
