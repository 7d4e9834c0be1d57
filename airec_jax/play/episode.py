"""One episode's real step and its records (docs/models.md#episode-discount-and-horizon,
docs/models.md#belief-update-and-local-moves, docs/models.md#search-and-statistics),
shared by every episode runner (:mod:`airec_jax.play.stream`, :mod:`airec_jax.play.reference`,
:mod:`airec_jax.play.lockstep`); running and batching episodes is theirs.

One episode: for t < max_steps: search from the particle belief, take the final action
in the real (unshaped) environment, stop if terminal, else update the belief; with IRE,
revise the features. If the belief ever empties, the rest of the episode is played by the
rollout policy on the true state (the model's fallback), and the episode is counted in
``belief_empty``. Episode i's randomness derives from its key alone, so its result does
not depend on the batch it runs in.
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from airec_jax import rng
from airec_jax.model import intentions
from airec_jax.play import belief as belief_lib
from airec_jax.search import relevance, switches
from airec_jax.search.search_core import final_action
from airec_jax.search.tree import ROOT, q_values


@chex.dataclass(frozen=True)
class StepRecords:
    """What each real step of an episode leaves behind ([T, ...]; [B] prefix when
    batched). T = domain.max_steps, A = actions, V intention variables with at most K
    values (:mod:`airec_jax.model.intentions`).

    actions, observations: int32[T]  per step (-1 after the end)
    rewards: float32[T]         per step (0 after the end)
    activity: int32[T]          the true worker activity after each step (-1 after the end)
    root_visits: int32[T, A]    the search's visits of each root action (0 after the end)
    q_values: float32[T, A]     the root's mean value of each action (0 if untried)
    belief_size: int32[T]       particles the search started from (0 in the fallback)
    reinvigorated: int32[T]     local-move particles added to the next belief
    intent_posterior: float32[T, V, K+1]  the next belief's histogram of each intention
                                variable (0 once the belief has emptied)
    intent_truth: int32[T, V]   its true value after the step (-1: none / after the end)
    """
    actions: chex.Array
    observations: chex.Array
    rewards: chex.Array
    activity: chex.Array
    root_visits: chex.Array
    q_values: chex.Array
    belief_size: chex.Array
    reinvigorated: chex.Array
    intent_posterior: chex.Array
    intent_truth: chex.Array


@chex.dataclass(frozen=True)
class EpisodeResult(StepRecords):
    """Per-episode outputs ([B] prefix when batched): the step records and

    discounted_return, undiscounted_return: float32  real, unshaped rewards
    steps: int32                real robot steps taken
    terminal: bool              the episode reached a terminal state
    belief_empty: int32         1 if the belief emptied and the fallback played on
    """
    discounted_return: chex.Array
    undiscounted_return: chex.Array
    steps: chex.Array
    terminal: chex.Array
    belief_empty: chex.Array


@chex.dataclass(frozen=True)
class EpisodeCarry:
    """An episode between real steps. C = particles, S = state size, F = features.

    t: int32 real steps taken; done: bool terminal; state: int32[S] the true state.
    belief: int32[C, S], count: int32  the particle belief.
    fallback: bool  the belief emptied; the rollout policy plays on.
    table: IRE feature table; feature_on: bool[F] the features IRE keeps.
    disc_ret, undisc_ret, disc: float32  returns so far and gamma^t.
    records: StepRecords  the steps so far.
    """
    t: chex.Array
    done: chex.Array
    state: chex.Array
    belief: chex.Array
    count: chex.Array
    fallback: chex.Array
    table: tuple
    feature_on: chex.Array
    disc_ret: chex.Array
    undisc_ret: chex.Array
    disc: chex.Array
    records: StepRecords


def empty_records(domain) -> StepRecords:
    T, A = domain.max_steps, domain.num_actions
    V, K = len(intentions.variables(domain)), intentions.num_values(domain)
    return StepRecords(
        actions=jnp.full((T,), -1, jnp.int32), observations=jnp.full((T,), -1, jnp.int32),
        rewards=jnp.zeros((T,), jnp.float32), activity=jnp.full((T,), -1, jnp.int32),
        root_visits=jnp.zeros((T, A), jnp.int32), q_values=jnp.zeros((T, A), jnp.float32),
        belief_size=jnp.zeros((T,), jnp.int32), reinvigorated=jnp.zeros((T,), jnp.int32),
        intent_posterior=jnp.zeros((T, V, K + 1), jnp.float32),
        intent_truth=jnp.full((T, V), -1, jnp.int32))


def init_carry(domain, cfg, key, params, knobs=None):
    """(the episode's carry before its first step, its step-key root). ``knobs`` carries
    the traced budget of a bucket executable (:mod:`airec_jax.search.capacity`), if any."""
    # The episode's key enters here: as a key of the planner's generator (airec_jax.rng).
    k_true, k_bel, k_steps = jax.random.split(rng.wrap(cfg.rng, key), 3)
    bel, count = belief_lib.initial_belief(domain, cfg, k_bel, params, knobs)
    F = max(domain.num_features, 1)
    return EpisodeCarry(
        t=jnp.int32(0), done=jnp.bool_(False), state=domain.init_state(k_true, params),
        belief=bel, count=count, fallback=jnp.bool_(False),
        table=relevance.empty_table(domain), feature_on=jnp.ones((F,), bool),
        disc_ret=jnp.float32(0.0), undisc_ret=jnp.float32(0.0), disc=jnp.float32(1.0),
        records=empty_records(domain),
    ), k_steps


def real_step_keys(k_steps, t):
    """(search, final-action, env, belief, fallback, IRE) keys of real step t."""
    return jax.random.split(jax.random.fold_in(k_steps, t), 6)


def search_count(c: EpisodeCarry):
    """The particle count a search from ``c``'s belief is given (at least 1)."""
    return jnp.maximum(c.count, 1)


def choose_action(domain, cfg, knobs, belief, feature_on, key, out, params):
    """The planner's action after search ``out`` (SearchOutput) from ``belief``: the
    final root choice among the legal actions (of the belief's first particle), minus the
    actions IRE switched off."""
    legal = domain.legal_actions(belief[0], params)
    if cfg.use_ire:
        keep = relevance.final_action_mask(domain, feature_on)
        # (logical_not: ire_on is a Python True off the shared executable, and ~True is -2)
        legal = legal & (keep | jnp.logical_not(switches.ire_on(knobs)))
    return final_action(domain, key, out.tree, legal)


def observe(domain, cfg, knobs, params, belief, count, feature_on, out, action, obs,
            k_bel_up, k_ire, enabled=True):
    """The belief and the features after the real step (action, obs), from search
    ``out`` (its depth-1 records for the tree update, its IRE table) and the belief it
    searched (``count`` as given to the search). Returns (belief, count, kept, table,
    feature_on); ``kept`` particles came from the update itself, count - kept from the
    local move."""
    new_bel, new_count, kept = belief_lib.update(domain, cfg, k_bel_up, belief, count, out,
                                           action, obs, params, enabled=enabled,
                                           knobs=knobs)
    table = out.table
    if cfg.use_ire:
        # PGS on RAGE's program (airec_jax.search.switches): its table stayed empty, so
        # the revision leaves it empty; every feature stays on, the belief as it is.
        on = switches.ire_on(knobs)
        revised, table = relevance.revise_features(domain, knobs, k_ire, table)
        feature_on = jnp.where(on, revised, feature_on)
        applied = jax.vmap(domain.apply_features, in_axes=(0, None))(new_bel, feature_on)
        new_bel = jnp.where(on, applied, new_bel)
    return new_bel, new_count, kept, table, feature_on


def real_step(domain, cfg, knobs, params, c: EpisodeCarry, keys, out,
              enabled=True, env_params=None) -> EpisodeCarry:
    """Everything after the search (SearchOutput ``out``): act, observe, update the
    belief and the features. The real world steps on ``env_params`` (default: the
    planner's ``params``)."""
    _, k_final, k_env, k_bel_up, k_fb, k_ire = keys
    t = c.t
    a_plan = choose_action(domain, cfg, knobs, c.belief, c.feature_on, k_final, out, params)
    a_fb = relevance.rollout_action(domain, cfg, k_fb, c.state, params)
    a = jnp.where(c.fallback, a_fb, a_plan)
    s2, z, r, done = domain.step(k_env, c.state, a, params if env_params is None
                                 else env_params)

    new_bel, new_count, kept, table, feature_on = observe(
        domain, cfg, knobs, params, c.belief, search_count(c), c.feature_on, out, a, z,
        k_bel_up, k_ire, enabled=enabled & ~c.fallback & ~done)
    empty = ~c.fallback & ~done & (new_count == 0)
    keep_old = c.fallback          # the belief no longer matters in the fallback
    # The robot's view after the step: the next belief's intention histogram (none once
    # the belief has emptied) against the truth of the state it describes.
    post_count = jnp.where(keep_old | empty, 0, new_count)
    post, true_int = intentions.readout(domain, new_bel, post_count, s2)
    return EpisodeCarry(
        t=t + 1, done=done, state=s2,
        belief=jnp.where(keep_old, c.belief, new_bel),
        count=jnp.where(keep_old, c.count, new_count),
        fallback=c.fallback | empty,
        table=table, feature_on=feature_on,
        disc_ret=c.disc_ret + c.disc * r, undisc_ret=c.undisc_ret + r,
        disc=c.disc * domain.discount,
        records=_record(c.records, t, actions=a, observations=z, rewards=r,
                        activity=domain.worker_activity(s2),
                        root_visits=out.tree.child_visits[ROOT],
                        q_values=q_values(out.tree, ROOT),
                        belief_size=jnp.where(c.fallback, 0, c.count),
                        reinvigorated=jnp.where(keep_old, 0, new_count - kept),
                        intent_posterior=post, intent_truth=true_int),
    )


def _record(records: StepRecords, t, **row) -> StepRecords:
    """``records`` with step t set to ``row`` (one value per field)."""
    return records.replace(**{k: getattr(records, k).at[t].set(v) for k, v in row.items()})


def result(c: EpisodeCarry) -> EpisodeResult:
    return EpisodeResult(
        discounted_return=c.disc_ret, undiscounted_return=c.undisc_ret, steps=c.t,
        terminal=c.done, belief_empty=c.fallback.astype(jnp.int32), **c.records)
