"""Named phases of a search step, for the cost model (``scripts/step_cost.py``).

On a CPU our programs run every loop as one compiled kernel (:mod:`airec_jax.xla.xla_flags`),
so a profiler sees one call and cannot say where the time inside a lane step goes. The
cost model measures it by *doubling*: a program traced with a phase in :data:`DOUBLED`
runs that phase twice, the second time on its small inputs hidden behind an optimisation
barrier (so XLA can neither reuse the first result nor drop the second), and keeps the
first result. The episodes stay bit-identical, every loop runs the same iterations, and the
extra wall time is the marginal cost of the phase.

Phases that write into big arrays in place (backups, hash insertions, path and depth-1
writes) are doubled differently: :func:`scatter` runs the same scatter a second time with
every index out of range (dropped), so the state is unchanged and no buffer is copied; a
scatter on a CPU costs per update, dropped or not.

With :data:`DOUBLED` empty (always, outside the cost model) :func:`run` and
:func:`scatter` are plain calls: the traced program is exactly the one without them.
The set is read at trace time, so a script that changes it must clear JAX's caches
(``jax.clear_caches()``) before tracing again.
"""
from __future__ import annotations

import jax

# The phases the cost model can double (scripts/step_cost.py names them in its table).
PHASES = ("ucb", "rollout_policy", "domain_step", "shaping", "hash_probe", "node_insert",
          "backup", "lane_start", "lane_select", "path_writes", "real_step")

DOUBLED: frozenset = frozenset()


def set_doubled(names) -> None:
    """Double the phases ``names`` in programs traced from now on (empty: none)."""
    global DOUBLED
    bad = sorted(set(names) - set(PHASES))
    if bad:
        raise ValueError(f"unknown phase(s) {', '.join(bad)}; phases: {', '.join(PHASES)}")
    DOUBLED = frozenset(names)


# Arguments at most this big go behind the barrier; bigger ones (trees, hash tables,
# beliefs) are passed as they are: a barrier makes XLA materialise what goes through it,
# and copying a tree per iteration would be counted as the phase's cost.
BARRIER_MAX_ELEMENTS = 1 << 12


def _hide(x):
    small = getattr(x, "size", 0) <= BARRIER_MAX_ELEMENTS
    return jax.lax.optimization_barrier(x) if small else x


def run(name, fn, *args):
    """``fn(*args)``; computed twice (the second result discarded) if ``name`` is doubled."""
    out = fn(*args)
    if name not in DOUBLED:
        return out
    again = fn(*jax.tree.map(_hide, args))
    out, _ = jax.lax.optimization_barrier((out, again))
    return out


def scatter(name, fn, state, index, dropped):
    """``fn(state, index)`` for an in-place scatter; if ``name`` is doubled, first the same
    scatter with ``dropped`` (indices all out of range, hidden behind a barrier)."""
    if name in DOUBLED:
        state = fn(state, jax.lax.optimization_barrier(dropped))
    return fn(state, index)
