"""Planner configuration: static choices (shapes, code paths) and traced knobs (floats).

Static fields select code paths or set array capacities, so they are compile-time
constants; every float lives in ``Knobs`` and is traced, so one executable serves every
alpha, tau, exploration constant, expertise and seed.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional

PLANNERS = ("pomcp", "pgs", "rage")
BELIEF_UPDATES = ("tree", "rejection")
SHAPING_MODES = ("incremental", "exact")


class ConfigError(ValueError):
    """A bad planner setting; the message names the parameter and the allowed values."""


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings (hashable: used as a jit static argument).

    planner: "pomcp" (uniform rollouts, unshaped), "pgs" (PGS shaping + PGS rollouts) or
      "rage" (PGS + IRE). ``shaping``, ``pgs_rollout`` and ``ire`` override the planner's
      defaults one by one (None = the planner's default), e.g. for ablations.
    num_simulations: simulations per real step (N); the tree holds N + 1 nodes.
    num_particles: belief size P (default N). K = max(1, P // 16) transforms per step.
    belief_update: "tree" (DOMAINS.md C5: the particles stored in root->a->z plus local
      moves) or "rejection" (propagate old particles with the real action, keep those
      whose simulated observation matches, bounded attempts, plus local moves).
    shaping_mode: "incremental" (the model's p_hat, DOMAINS.md C6) or "exact"
      (the paper's gamma_phi * p(s') - p(s), with gamma_phi = Knobs.shaping_discount).
    transform_attempts: attempts per wanted transform (the model: 1000).
    rejection_rounds: rounds of P attempts for the rejection update.
    max_depth: search depth cap; None = floor(log 0.01 / log gamma) (89 for 0.95).
    expand_after: a child belief node is created once its action node has been visited
      this many times before (the model: 1, so a first visit never creates a child, Q21;
      0 = create on the first visit, as in Silver & Veness's POMCP).
    parallel_sims: W simulations of each tree run at once (wave-parallel search with
      virtual visits, :mod:`airec_jax.lane_search`); 1 = the sequential algorithm
      exactly. W > 1 changes the search (results depend on W), and fills wide hardware.
    rollout_burst: rollout steps a lane takes per iteration of the lane loop
      (:mod:`airec_jax.lane_search`); None = the domain's ``rollout_burst`` (measured:
      long uniform rollouts gain, short ones do not). A rollout step never touches the
      tree, so the extra steps skip the tree's bookkeeping (UCB rows, hash probe,
      insertion, path and backup scatters) that every iteration pays. A schedule only:
      with W = 1 the results are identical for every value; with W > 1 it changes which
      simulations overlap, so it is part of the configuration, the same on every platform.
    """
    planner: str = "pomcp"
    num_simulations: int = 1024
    num_particles: Optional[int] = None
    belief_update: str = "tree"
    shaping_mode: str = "incremental"
    shaping: Optional[bool] = None
    pgs_rollout: Optional[bool] = None
    ire: Optional[bool] = None
    transform_attempts: int = 1000
    rejection_rounds: int = 8
    max_depth: Optional[int] = None
    expand_after: int = 1
    parallel_sims: int = 1
    rollout_burst: Optional[int] = None

    def __post_init__(self):
        check_choice("planner", self.planner, PLANNERS)
        check_choice("belief_update", self.belief_update, BELIEF_UPDATES)
        check_choice("shaping_mode", self.shaping_mode, SHAPING_MODES)
        check_positive_int("num_simulations", self.num_simulations)
        if self.num_particles is not None:
            check_positive_int("num_particles", self.num_particles)
        check_positive_int("transform_attempts", self.transform_attempts)
        check_positive_int("rejection_rounds", self.rejection_rounds)
        check_positive_int("parallel_sims", self.parallel_sims)
        if self.rollout_burst is not None:
            check_positive_int("rollout_burst", self.rollout_burst)
        if self.parallel_sims > self.num_simulations:
            raise ConfigError(f"parallel_sims must be at most num_simulations "
                              f"({self.num_simulations}), got {self.parallel_sims}")
        if isinstance(self.expand_after, bool) or not isinstance(self.expand_after, int) \
                or self.expand_after < 0:
            raise ConfigError(f"expand_after must be a non-negative integer, got "
                              f"{self.expand_after!r}")
        if self.max_depth is not None:
            check_positive_int("max_depth", self.max_depth)
        if self.num_simulations + 1 > 2 ** 26:
            raise ConfigError(f"num_simulations must be at most {2 ** 26 - 1}, got "
                              f"{self.num_simulations}")

    @property
    def use_shaping(self) -> bool:
        return self.planner != "pomcp" if self.shaping is None else self.shaping

    @property
    def use_pgs_rollout(self) -> bool:
        return self.planner != "pomcp" if self.pgs_rollout is None else self.pgs_rollout

    @property
    def use_ire(self) -> bool:
        return self.planner == "rage" if self.ire is None else self.ire

    @property
    def particles(self) -> int:
        return self.num_simulations if self.num_particles is None else self.num_particles

    @property
    def num_transforms(self) -> int:
        return max(1, self.particles // 16)

    @property
    def belief_capacity(self) -> int:
        return self.particles + self.num_transforms

    def burst(self, domain) -> int:
        """Rollout steps per lane iteration: ``rollout_burst`` or the domain's default."""
        if self.rollout_burst is not None:
            return self.rollout_burst
        return int(getattr(domain, "rollout_burst", 1))

    def depth(self, discount: float) -> int:
        from airec_jax.domain import horizon
        return horizon(discount) if self.max_depth is None else self.max_depth

    @property
    def needs_relevance(self) -> bool:
        return self.use_shaping or self.use_pgs_rollout or self.use_ire


@dataclasses.dataclass(frozen=True)
class KnobDefaults:
    """Defaults of the traced knobs (DOMAINS.md A9/B9)."""
    alpha: float = 10.0          # PGS shaping scale
    tau: float = -6.0            # IRE activation threshold
    gamma_f: float = 0.5         # IRE feature discount
    kappa: float = -8.0          # IRE value of a never-tried entry
    n_power: float = 2.0         # IRE power applied to positive entry means
    transition_rate: float = 1.0  # IRE reset: S = mean * rate, n = 1
    shaping_discount: float = 1.0  # gamma_phi of the exact shaping


KNOB_NAMES = ("exploration",) + tuple(f.name for f in dataclasses.fields(KnobDefaults))


def make_knobs(domain, **overrides) -> dict:
    """Traced float knobs; exploration defaults to the domain's reward range."""
    import jax.numpy as jnp
    knobs = dataclasses.asdict(KnobDefaults())
    knobs["exploration"] = float(domain.reward_range)
    for k, v in overrides.items():
        if v is None:
            continue
        if k not in knobs:
            raise ConfigError(f"unknown planner knob {k!r}; allowed: {', '.join(KNOB_NAMES)}")
        if not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ConfigError(f"{k} must be a finite number, got {v!r}")
        knobs[k] = float(v)
    if knobs["exploration"] < 0:
        raise ConfigError(f"exploration must be >= 0, got {knobs['exploration']}")
    if not 0.0 < knobs["gamma_f"] <= 1.0:
        raise ConfigError(f"gamma_f must be in (0, 1], got {knobs['gamma_f']}")
    if knobs["n_power"] <= 0:
        raise ConfigError(f"n_power must be > 0, got {knobs['n_power']}")
    if not 0.0 <= knobs["shaping_discount"] <= 1.0:
        raise ConfigError(f"shaping_discount must be in [0, 1], got "
                          f"{knobs['shaping_discount']}")
    if knobs["transition_rate"] < 0:
        raise ConfigError(f"transition_rate must be >= 0, got {knobs['transition_rate']}")
    return {k: jnp.asarray(v, jnp.float32) for k, v in knobs.items()}


def check_choice(name, value, allowed):
    if value not in allowed:
        raise ConfigError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


def check_positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
