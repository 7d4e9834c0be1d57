"""Planner configuration: static choices (shapes, code paths) and traced knobs (floats).

Both are generated from the option table of :mod:`airec_jax.options`: the ``grid`` and
``static`` options are the fields of :class:`PlannerConfig`, compile-time constants; the
``traced`` ones are the float knobs of :func:`make_knobs`, traced, so one executable
serves every alpha, tau, exploration constant, expertise and seed.
"""
from __future__ import annotations

import dataclasses
import numbers
from typing import Optional

# PLANNERS, BELIEF_UPDATES, SHAPING_MODES and ConfigError are re-exported (old imports).
from airec_jax.options import (BELIEF_UPDATES, CONFIG_OPTIONS, KNOB_NAMES,  # noqa: F401
                               OPTIONS, PLANNERS, SHAPING_MODES, ConfigError, role)


def transforms_for(particles):
    """K = max(1, P // 16): the local-move transforms that top up a belief of P particles
    each real step (P / 16 in the C++ planner: ``TransformDoubles = -4``). The one place
    the rule is written: :attr:`PlannerConfig.num_transforms` (static, a Python int) and
    :func:`airec_jax.search.capacity.transforms` (P traced, an int32 of a bucket executable)
    both call it."""
    k = particles // 16
    if isinstance(k, numbers.Integral):
        return max(1, k)
    import jax.numpy as jnp
    return jnp.maximum(1, k)


class _PlannerConfigMethods:
    """Static planner settings (hashable: used as a jit static argument).

    One field per ``grid`` and ``static`` option of :data:`airec_jax.options.OPTIONS`
    (its help says what it does), under the option's ``config_field`` name:
    planner, num_simulations (N), num_particles (P), belief_update, shaping_mode,
    shaping / pgs_rollout / ire (None = the planner's default, for ablations), rollout
    (uniform | preferred: the rollout policy where PGS rollouts are off),
    transform_attempts, rejection_rounds, max_depth (None = the discount's horizon),
    expand_after, parallel_sims (W, :mod:`airec_jax.search.lane_search`), rollout_burst (None =
    the domain's; a schedule only: with W = 1 the results are identical for every value,
    with W > 1 it changes which simulations overlap, so it is part of the configuration).
    """

    def __post_init__(self):
        for opt in CONFIG_OPTIONS:
            opt.check(getattr(self, opt.config_field), opt.config_field)
        if self.parallel_sims > self.num_simulations:
            raise ConfigError(f"parallel_sims must be at most num_simulations "
                              f"({self.num_simulations}), got {self.parallel_sims}")
        if not self.searches:
            # The random baseline builds no tree: nothing to shape, roll out or revise,
            # and no depth-1 particles for the tree update (runner.build gives it the
            # rejection update unless told otherwise).
            if self.belief_update == "tree":
                raise ConfigError("planner random has no search tree, so it cannot use "
                                  "belief_update 'tree' (the particles a search stored "
                                  "at root -> a -> z); use belief_update 'rejection' "
                                  "(its default for random)")
            on = [n for n in ("shaping", "pgs_rollout", "ire") if getattr(self, n)]
            if self.rollout != "uniform":
                on.append(f"rollout {self.rollout!r}")
            if on:
                raise ConfigError(f"planner random has no search: {', '.join(on)} "
                                  "cannot be switched on for it")
        if self.rollout != "uniform" and self.use_pgs_rollout:
            raise ConfigError(f"rollout {self.rollout!r} has no effect with PGS rollouts "
                              f"(planner {self.planner!r} rolls out with PGS); use it with "
                              "planner pomcp, or with pgs_rollout false (--no-pgs-rollout)")

    @property
    def searches(self) -> bool:
        """Whether the planner searches: False for ``random``, whose real steps take a
        uniformly random legal action from an empty tree (no simulation at all)."""
        return self.planner != "random"

    @property
    def use_shaping(self) -> bool:
        return self.planner in ("pgs", "rage") if self.shaping is None else self.shaping

    @property
    def use_pgs_rollout(self) -> bool:
        return (self.planner in ("pgs", "rage") if self.pgs_rollout is None
                else self.pgs_rollout)

    @property
    def use_ire(self) -> bool:
        return self.planner == "rage" if self.ire is None else self.ire

    @property
    def particles(self) -> int:
        return self.num_simulations if self.num_particles is None else self.num_particles

    @property
    def num_transforms(self) -> int:
        return transforms_for(self.particles)

    @property
    def belief_capacity(self) -> int:
        return self.particles + self.num_transforms

    def burst(self, domain) -> int:
        """Rollout steps per lane iteration: ``rollout_burst`` or the domain's default."""
        return resolve_burst(self.rollout_burst, domain)

    def depth(self, discount: float) -> int:
        return horizon(discount) if self.max_depth is None else self.max_depth

    @property
    def needs_relevance(self) -> bool:
        return self.use_shaping or self.use_pgs_rollout or self.use_ire


_TYPES = {"choice": str, "int": int, "flag": bool}
PlannerConfig = dataclasses.make_dataclass(
    "PlannerConfig",
    [(o.config_field, _TYPES[o.kind] if o.default is not None else Optional[_TYPES[o.kind]],
      dataclasses.field(default=o.default)) for o in CONFIG_OPTIONS],
    bases=(_PlannerConfigMethods,), frozen=True,
    namespace={"__module__": __name__, "__doc__": _PlannerConfigMethods.__doc__})


def horizon(discount: float) -> int:
    """Search depth cap floor(log 0.01 / log gamma) (1000 for gamma = 1)
    (docs/models.md#episode-discount-and-horizon)."""
    import numpy as np
    if discount >= 1.0:
        return 1000
    return int(np.floor(np.log(0.01) / np.log(discount)))


def make_knobs(domain, **overrides) -> dict:
    """Traced float knobs: the table's defaults (a None default is the domain's value,
    e.g. exploration = its reward range) with ``overrides`` (None = keep the default)."""
    import jax.numpy as jnp
    for k in overrides:
        if k not in KNOB_NAMES:
            raise ConfigError(f"unknown planner knob {k!r}; allowed: {', '.join(KNOB_NAMES)}")
    knobs = {}
    for opt in role("traced"):
        v = overrides.get(opt.name)
        if v is None:
            v = opt.default if opt.default is not None \
                else getattr(domain, opt.domain_default)
        knobs[opt.name] = float(opt.check(v))
    return {k: jnp.asarray(v, jnp.float32) for k, v in knobs.items()}


def resolve_burst(rollout_burst, domain) -> int:
    """Rollout steps per lane iteration: ``rollout_burst`` when given, else ``domain``'s
    default (the ``rollout_burst`` option's domain attribute)."""
    if rollout_burst is not None:
        return int(rollout_burst)
    return int(getattr(domain, OPTIONS["rollout_burst"].domain_default))
