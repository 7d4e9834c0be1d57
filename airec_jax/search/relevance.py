"""Relevance: PGS reward shaping, the PGS rollout policy and IRE.

See docs/models.md#pgs-shaping, docs/models.md#pgs-rollout-policy, docs/models.md#ire and,
per domain, docs/models.md#maintenance-pgs, docs/models.md#maintenance-ire,
docs/models.md#assembly-pgs and docs/models.md#assembly-ire.

All functions act on one particle / one episode and are vmapped by the callers.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax import rng
from airec_jax.search import tree as tree_lib


# ---- shaping ---------------------------------------------------------------------------
def shaping_bonus(domain, cfg, knobs, params, state, action, next_state):
    """alpha * (p_hat(s, a, s') - p(s)) (incremental, the model's default) or
    alpha * (gamma_phi p(s') - p(s)) (exact, the paper's formula)."""
    if cfg.shaping_mode == "incremental":
        d = domain.pgs_delta(state, action, next_state, params)
    else:
        d = (knobs["shaping_discount"] * domain.pgs(next_state, params)
             - domain.pgs(state, params))
    return knobs["alpha"] * d


# ---- rollout policies ------------------------------------------------------------------
def uniform_rollout_action(domain, key, state, params):
    """Uniformly random legal action."""
    return tree_lib.random_choice(key, domain.legal_actions(state, params))


def rollout_candidates(domain, cfg, state, params, legal):
    """bool[A]: what the uniform-draw rollout policies (``cfg.rollout``, PGS off) choose
    among: the domain's preferred actions, or the legal ones (``legal``, already
    computed). With :func:`airec_jax.search.tree.random_choice` and the rollout key this
    is :func:`rollout_action`, draw for draw."""
    return domain.preferred_actions(state, params) if cfg.rollout == "preferred" else legal


def pgs_scores(domain, key, state, params):
    """Score every action by one unshaped look-ahead step on a copy: v_a = p(s) + delta,
    float32[A]: the domain's ``pgs_lookahead`` hook (:class:`airec_jax.model.domain.Domain`
    steps every action once; a domain may supply a cheaper equivalent)."""
    return domain.pgs_lookahead(key, state, params)


def pgs_rollout_action(domain, key, state, params):
    """PGS rollout policy: uniform among the PGS candidates with maximal look-ahead score."""
    k_look, k_tie = rng.split2(key)
    cand = domain.pgs_candidates(state, params) & domain.legal_actions(state, params)
    return tree_lib.argmax_random_ties(k_tie, pgs_scores(domain, k_look, state, params), cand)


def rollout_action(domain, cfg, key, state, params):
    """The rollout policy: PGS where it is on (pgs, rage), else ``cfg.rollout``: uniform
    over the legal actions or over the domain's preferred actions."""
    if cfg.use_pgs_rollout:
        return pgs_rollout_action(domain, key, state, params)
    legal = domain.legal_actions(state, params)
    return tree_lib.random_choice(key, rollout_candidates(domain, cfg, state, params, legal))


# ---- IRE -------------------------------------------------------------------------------
def entry_of_action(domain) -> np.ndarray:
    """int32[A]: the IRE table entry of each action, -1 for actions outside the table."""
    table = np.full((domain.num_actions,), -1, np.int32)
    for e, a in enumerate(domain.entry_action):
        table[a] = e
    return table


def feature_matrix(domain) -> np.ndarray:
    """float32[E, F] one-hot: entry e belongs to feature f."""
    m = np.zeros((len(domain.entry_action), domain.num_features), np.float32)
    for e, f in enumerate(domain.entry_feature):
        m[e, f] = 1.0
    return m


def empty_table(domain):
    """Feature table (n, S) per entry, both float32[E]."""
    e = len(domain.entry_action)
    return jnp.zeros((e,), jnp.float32), jnp.zeros((e,), jnp.float32)


def revise_features(domain, knobs, key, table):
    """After a real step: feature on/off from the table, then the table reset
    (docs/models.md#ire).

    Returns (feature_on bool[F], table'). A domain without features (RockSample) has
    nothing to revise: (bool[1], the carry's placeholder (``init_carry`` keeps at least
    one flag), all on; the table unchanged)."""
    if domain.num_features == 0:
        return jnp.ones((1,), bool), table
    n, s = table
    mean = s / jnp.maximum(n, 1.0)
    v = jnp.where(n > 0, jnp.where(mean > 0, mean ** knobs["n_power"], mean), knobs["kappa"])
    m = jnp.asarray(feature_matrix(domain))
    value = (v @ m) / jnp.maximum(m.sum(0), 1.0)
    on = value >= knobs["tau"]
    # All features off: switch one, chosen uniformly, back on.
    pick = jax.random.randint(key, (), 0, domain.num_features)
    on = jnp.where(jnp.any(on), on, jnp.arange(domain.num_features) == pick)
    n2 = jnp.where(n > 0, 1.0, 0.0)
    s2 = jnp.where(n > 0, mean * knobs["transition_rate"], 0.0)
    return on, (n2, s2)


def final_action_mask(domain, feature_on):
    """Actions allowed at the final root choice with IRE on (docs/models.md#ire,
    docs/models.md#assembly-ire).

    The model removes the inactive actions, listed in table order, with a merge walk that
    assumes sorted lists: an inactive action is removed only if it is larger than every
    inactive action listed before it. bool[A]."""
    acts = jnp.asarray(domain.entry_action, jnp.int32)
    feats = jnp.asarray(domain.entry_feature, jnp.int32)
    inactive = ~feature_on[feats]
    listed = jnp.where(inactive, acts, -1)
    prev_max = jnp.concatenate([jnp.full((1,), -1, jnp.int32),
                                jax.lax.cummax(listed)[:-1]])
    removed = inactive & (acts > prev_max)
    mask = jnp.ones((domain.num_actions,), bool)
    return mask.at[acts].set(~removed)
