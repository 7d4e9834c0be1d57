"""Traced switches: planners that differ in one gated code path share one executable.

PGS and RAGE run the same program but for IRE (docs/models.md#ire): RAGE adds the
feature table to the search's backups and, after each real step, revises the features,
applies them to the belief and masks the final action. With IRE's code compiled in and
its effects gated by one traced flag, :data:`IRE_ON`, a PGS cell runs bit-identically on
the RAGE executable: the gate drops the table's updates (so its table stays empty), keeps
every feature on and leaves the belief and the legal actions alone. Random draws do not
move: the IRE key of a real step is split whether or not it is used, and the search
draws nothing for IRE.

IRE's search work (the path rewards, their discounted suffixes, the table's scatters) sits
behind ``lax.cond`` branches that carry only small arrays (:func:`gated`), so PGS skips it:
computing it and dropping it cost PGS about 20 % on Maintenance at 1024 sims; behind the
branches PGS runs as fast as on its own program (``scripts/ab_worktrees.py``).

So a sweep of both planners compiles one executable per domain and capacity bucket where
it compiled two (the paper preset at factor 8: 10 relevance executables where there were
20), and POMCP keeps its own, smaller program: it would pay for the PGS look-ahead of
every rollout step.

:func:`shared_config` maps a config to its executable's (the IRE code path on, the
planner named ``rage``); :func:`knobs` gives the flag to add to the traced knobs; code
below the batch layer reads it through :func:`ire_on`, which returns the traced flag when
it is there and a static True otherwise (the sequential reference, the lock-step runner,
the API's single searches, each compiled for its own config).
"""
from __future__ import annotations

import dataclasses

IRE_ON = "ire_on"


def merges(cfg) -> bool:
    """Whether ``cfg`` runs on the shared relevance executable: any config with PGS
    shaping or PGS rollouts (pgs, rage and their ablations)."""
    return bool(cfg.use_shaping or cfg.use_pgs_rollout)


def shared_config(cfg):
    """The config of the executable ``cfg`` runs on: for the relevance family, the
    planner named ``rage`` with its three relevance flags explicit and IRE on; any other
    config unchanged."""
    if not merges(cfg):
        return cfg
    return dataclasses.replace(cfg, planner="rage", shaping=cfg.use_shaping,
                               pgs_rollout=cfg.use_pgs_rollout, ire=True)


def knobs(cfg) -> dict:
    """The traced switches to add to ``cfg``'s knobs on its shared executable."""
    import jax.numpy as jnp
    return {IRE_ON: jnp.bool_(cfg.use_ire)} if merges(cfg) else {}


def ire_on(knobs):
    """IRE's gate: the traced flag of a shared executable, else True (the code path is
    only traced where the config has IRE on)."""
    return knobs[IRE_ON] if knobs is not None and IRE_ON in knobs else True


def gated(knobs, fn, operand):
    """``fn(operand)`` where IRE is on, ``operand`` unchanged where it is off: a branch
    (``lax.cond``) on a shared executable, so PGS skips IRE's work instead of computing
    it and throwing it away (PGS paid about 20 % for that on Maintenance at 1024 sims);
    a plain call where IRE is static. ``operand`` must be small (the feature table, a
    lane's path rewards): a branch copies what it carries."""
    on = ire_on(knobs)
    if on is True:
        return fn(operand)
    import jax
    return jax.lax.cond(on, fn, lambda x: x, operand)
