"""The public API: a planner on your own problem, one real step at a time or in batches.

    import airec_jax
    planner = airec_jax.Planner("tiger", sims=256)           # or a Domain instance
    belief = planner.initial_belief(seed=0)
    plan = planner.plan(belief, seed=1)                       # plan.action, plan.q_values
    belief = planner.update(belief, plan.action, observation, seed=2, plan=plan)
    result = airec_jax.evaluate("tiger", sims=256, episodes=100, seed=0)

* :func:`get_domain` returns a registered (domain, setting) as a :class:`DomainSpec`.
* :class:`Planner` takes a registered name, ``"package.module:ClassName"`` or a
  :class:`~airec_jax.model.domain.Domain` instance, and the options of ``airec run`` (the table
  of :mod:`airec_jax.options`, same names and defaults). Its search is the fast lane
  search (:func:`airec_jax.search.lane_search.search_lanes`, one tree), its belief update and
  IRE feature revision the episode runner's own (:func:`airec_jax.play.episode.choose_action`
  and :func:`airec_jax.play.episode.observe`); both are jitted once per Planner.
* :func:`evaluate` is :func:`airec_jax.play.runner.evaluate`: seeded episodes batched, exactly
  what ``airec run`` and the sweeps play (``airec run --json`` writes its ``summary()``);
  :func:`evaluate_cells` plays several cells that differ only in setting, seed or
  episodes as one batch, each equal to its own ``evaluate``.

The "tree" belief update (the model's convention, the default) builds the next belief from
the particles the last search stored at root -> action -> observation, and IRE carries its
feature table from the search to the next step: so :meth:`Planner.update` takes the
:class:`Plan` made from that belief (``plan=``). With ``belief_update="rejection"`` and no
IRE it is optional.

Wrong use raises one :class:`~airec_jax.options.ConfigError` (a ValueError) or TypeError
naming the argument, before anything reaches JAX.
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, Optional

import numpy as np

from airec_jax import rng
from airec_jax.model import registry
from airec_jax.xla import xla_options
from airec_jax.model.domain import DomainSpec
from airec_jax.options import OPTIONS, ConfigError, int_problem
from airec_jax.play.runner import Evaluation, evaluate, evaluate_cells  # noqa: F401 - public

__all__ = ["Belief", "Evaluation", "Plan", "Planner", "evaluate", "evaluate_cells",
           "get_domain"]


def get_domain(name, setting: Optional[str] = None) -> DomainSpec:
    """The registered domain ``name`` (or ``"package.module:ClassName"``) with its setting:
    a DomainSpec (``.domain``: the Domain, ``.params``: the setting's parameter overrides,
    ``.description``). ConfigError naming the allowed values otherwise."""
    try:
        return registry.get(name, setting)
    except ValueError as e:
        raise ConfigError(str(e)) from None


@dataclasses.dataclass(frozen=True, eq=False)
class Belief:
    """A particle belief of one Planner (capacity C = particles + transforms, S = state
    size). ``particles``: int32[count, S] (numpy); ``count``; ``empty`` (no particle
    matched the last observation: plan from a new initial belief); ``feature_on``:
    bool[F], the features IRE keeps (all True without IRE). The arrays of the planner
    (``buffer``, ``table``) stay on the device."""
    buffer: Any
    count_array: Any
    table: tuple
    feature_on_array: Any
    owner: tuple = dataclasses.field(repr=False)

    @property
    def count(self) -> int:
        return int(self.count_array)

    @property
    def empty(self) -> bool:
        return self.count == 0

    @property
    def particles(self) -> np.ndarray:
        return np.asarray(self.buffer)[:self.count]

    @property
    def feature_on(self) -> np.ndarray:
        return np.asarray(self.feature_on_array)


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """One search from a belief. ``action``: the planner's choice (int); per action
    (numpy [A]): ``q_values`` (the mean return of the root's action node, shaped for
    pgs/rage; NaN where untried), ``visits``; ``root_visits`` (= sims), ``nodes`` (belief
    nodes in the tree); ``action_name``: the domain's name of the action (its
    ``action_names``, else ``"action N"``). ``records`` keeps the search's depth-1 records
    and IRE table for :meth:`Planner.update` (``plan=``); ``belief`` is the belief it
    searched."""
    action: int
    q_values: np.ndarray
    visits: np.ndarray
    root_visits: int
    nodes: int
    belief: Belief = dataclasses.field(repr=False)
    records: Any = dataclasses.field(repr=False)
    action_name: str = ""


def _key(seed, name="seed"):
    """A PRNG key from a non-negative int or a JAX key (a raw ``jax.random.PRNGKey`` or a
    typed key of the planner's generator, :mod:`airec_jax.rng`); TypeError/ValueError
    naming it."""
    import jax
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        # The run's own range (PRNGKey keeps 32 bits: 2^32 would alias seed 0, and
        # 2^64 stops JAX with an OverflowError).
        problem = int_problem(name, int(seed), OPTIONS["seed"].minimum,
                              OPTIONS["seed"].maximum)
        if problem:
            raise ConfigError(problem)
        return jax.random.PRNGKey(int(seed))
    shape = getattr(seed, "shape", None)
    if rng.is_typed(seed) and shape == ():
        return seed
    if shape == (2,) and np.dtype(getattr(seed, "dtype", None)) == np.uint32:
        return seed
    raise TypeError(f"{name} must be a non-negative int or a jax.random.PRNGKey, got "
                    f"{type(seed).__name__}")


def _index(value, name, n):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
            isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu"):
        raise TypeError(f"{name} must be an int in [0, {n}), got {type(value).__name__}")
    if not 0 <= int(value) < n:
        raise ConfigError(f"{name} must be in [0, {n}), got {int(value)}")
    return int(value)


def _plan_fn(domain, cfg, params, knobs, k_search, k_final, belief, count, table,
             feature_on):
    import jax
    import jax.numpy as jnp
    from airec_jax.play.episode import choose_action
    from airec_jax.search.lane_search import search_lanes
    from airec_jax.search.tree import ROOT, q_values

    from airec_jax import rng
    k_search, k_final = rng.wrap(cfg.rng, k_search), rng.wrap(cfg.rng, k_final)
    one = lambda x: jnp.asarray(x)[None]
    out = search_lanes(domain, cfg, knobs, jax.tree.map(one, params), one(k_search),
                       one(belief), one(jnp.maximum(count, 1)), jax.tree.map(one, table),
                       jnp.full((1,), cfg.searches))     # random: an empty tree
    out = jax.tree.map(lambda x: x[0], out)
    a = choose_action(domain, cfg, knobs, belief, feature_on, k_final, out, params)
    t = out.tree
    visits = t.child_visits[ROOT]
    q = jnp.where(visits > 0, q_values(t, ROOT), jnp.nan)
    records = out.replace(tree=None)
    return a, q, visits, t.node_visits[ROOT], t.num_nodes, records


def _update_fn(domain, cfg, params, knobs, k_bel, k_ire, belief, count, feature_on,
               records, action, obs):
    import jax.numpy as jnp
    from airec_jax import rng
    from airec_jax.play.episode import observe
    k_bel, k_ire = rng.wrap(cfg.rng, k_bel), rng.wrap(cfg.rng, k_ire)
    return observe(domain, cfg, knobs, params, belief, jnp.maximum(count, 1), feature_on,
                   records, action, obs, k_bel, k_ire)


class Planner:
    """POMCP / PGS / RAGE on one domain and setting, one real step at a time.

    ``domain``: a registered name (``"tiger"``, ``"maintenance"``, ...),
    ``"package.module:ClassName"`` or a Domain instance; ``setting``: as in ``airec run``
    (a user domain's ``settings()`` names); ``planner``: pomcp, pgs or rage; ``sims``:
    simulations per step; ``options``: every other option of ``airec run``
    (``particles``, ``belief_update``, ``alpha``, ``exploration``, ...; see
    ``airec run --help``), same names (with underscores) and defaults.
    """

    def __init__(self, domain, setting: Optional[str] = None, planner: str = "pomcp",
                 sims: int = 1024, **options):
        from airec_jax.play import runner
        from airec_jax.xla import cpu_rng
        particles = options.pop("particles", None)
        for k in ("episodes", "seed", "lanes"):
            if k in options:
                raise ConfigError(f"{k} is an option of evaluate, not of Planner")
        self.setting = runner._setting_name(domain, setting)
        spec, cfg, knobs = runner.build(domain, setting, planner, sims, particles, **options)
        runner.enable_compilation_cache()
        cpu_rng.apply()
        import jax

        self.name = registry.display_name(domain)
        self.spec, self.config, self.knobs = spec, cfg, knobs
        self.domain = spec.domain
        self.params = self.domain.make_params(**spec.params)
        self._owner = (self.domain, cfg)
        self._init = xla_options.jit(functools.partial(_init_fn, self.domain, cfg))
        self._plan = xla_options.jit(functools.partial(_plan_fn, self.domain, cfg))
        self._update = xla_options.jit(functools.partial(_update_fn, self.domain, cfg))
        # A seed's two keys, from the planner's generator (airec_jax.rng), as raw key data
        # (the programs wrap them again). Jitted: drawn eagerly, op by op, a typed key's
        # split costs milliseconds per plan.
        self._split = jax.jit(lambda k: jax.random.key_data(
            jax.random.split(rng.wrap(cfg.rng, k))))

    def __repr__(self):
        c = self.config
        return (f"Planner({self.name!r}, setting={self.setting!r}, planner={c.planner!r}, "
                f"sims={c.num_simulations})")

    # ---- beliefs --------------------------------------------------------------------
    def initial_belief(self, seed=0) -> Belief:
        """``particles`` i.i.d. draws of the domain's initial state."""
        buf, count, table, on = self._init(self.params, _key(seed))
        return Belief(buf, count, table, on, self._owner)

    def _check_belief(self, belief, name="belief"):
        if not isinstance(belief, Belief):
            raise TypeError(f"{name} must be a Belief from Planner.initial_belief or "
                            f"Planner.update, got {type(belief).__name__}")
        if belief.owner != self._owner:
            raise ConfigError(f"{name} comes from another domain or planner configuration "
                              f"({belief.owner[0].name}); use this planner's "
                              "initial_belief/update")

    # ---- one real step --------------------------------------------------------------
    def plan(self, belief: Belief, seed=0) -> Plan:
        """Search from ``belief`` and choose the action (see :class:`Plan`)."""
        import jax
        self._check_belief(belief)
        if belief.empty:
            raise ConfigError("belief is empty (no particle explained the last "
                              "observation); start from planner.initial_belief(...)")
        k_search, k_final = self._split(_key(seed))
        return self._plan_keys(belief, k_search, k_final)

    def _plan_keys(self, belief, k_search, k_final) -> Plan:
        a, q, visits, root, nodes, records = self._plan(
            self.params, self.knobs, k_search, k_final, belief.buffer, belief.count_array,
            belief.table, belief.feature_on_array)
        return Plan(action=int(a), q_values=np.asarray(q), visits=np.asarray(visits),
                    root_visits=int(root), nodes=int(nodes), belief=belief, records=records,
                    action_name=self.action_name(int(a)))

    def action_name(self, action: int) -> str:
        """The domain's name of ``action`` (``action_names``), else ``"action N"``."""
        names = tuple(getattr(self.domain, "action_names", ()) or ())
        return str(names[action]) if 0 <= action < len(names) else f"action {action}"

    def update(self, belief: Belief, action, observation, seed=0,
               plan: Optional[Plan] = None) -> Belief:
        """The belief after taking ``action`` and observing ``observation``.

        ``plan``: the Plan made from ``belief`` (needed by the "tree" belief update and by
        IRE; optional with ``belief_update="rejection"`` without IRE). The action need
        not be the planned one. The result may be ``empty``."""
        import jax
        self._check_belief(belief)
        action = _index(action, "action", self.domain.num_actions)
        observation = _index(observation, "observation", self.domain.num_obs)
        k_bel, k_ire = self._split(_key(seed))
        return self._update_keys(belief, action, observation, plan, k_bel, k_ire)

    def _records(self, belief, plan):
        if plan is None:
            if self.config.belief_update == "tree" or self.config.use_ire:
                why = ("the tree belief update" if self.config.belief_update == "tree"
                       else "IRE")
                raise ConfigError(f"plan is required: {why} uses the last search; pass "
                                  "plan=planner.plan(belief, ...)")
            from airec_jax.search.search_core import D1Record
            return D1Record.zeros((self.config.num_simulations,),
                                  self.domain.state_size).output(None, belief.table)
        if not isinstance(plan, Plan):
            raise TypeError(f"plan must be a Plan from Planner.plan, got "
                            f"{type(plan).__name__}")
        if plan.belief is not belief:
            raise ConfigError("plan was made from another belief; pass the Plan of "
                              "planner.plan(belief, ...) for this belief")
        return plan.records

    def _update_keys(self, belief, action, observation, plan, k_bel, k_ire) -> Belief:
        import jax.numpy as jnp
        records = self._records(belief, plan)
        buf, count, _, table, on = self._update(
            self.params, self.knobs, k_bel, k_ire, belief.buffer, belief.count_array,
            belief.feature_on_array, records, jnp.int32(action), jnp.int32(observation))
        return Belief(buf, count, table, on, self._owner)


def _init_fn(domain, cfg, params, key):
    import jax.numpy as jnp
    from airec_jax.play import belief as belief_lib
    from airec_jax.search import relevance
    buf, count = belief_lib.initial_belief(domain, cfg, key, params)
    F = max(domain.num_features, 1)
    return buf, count, relevance.empty_table(domain), jnp.ones((F,), bool)
