"""From a batch's EpisodeResult (device arrays, padded to T steps) to what a person reads:
per-episode traces without padding and the intention summary of a cell.

    episode_traces(domain, res) -> [trace, ...]   the run JSON's "traces" (``--traces``)
    intention_summary(domain, res) -> {VARIABLE: {"accuracy", "log_loss", "brier",
        "lead_time", "needs", "recognised"}}   the run JSON's "intentions" (always)
    intention_columns(domain, res) -> {VARIABLE: {metric: [per episode]}}
        the run JSON's "episode_intentions", from which merged parts recompute it

A trace has, per real step: the action and its name, the observation, the reward, the
true worker activity, the root's visits and mean values per action (None where untried),
the belief size the search started from and how many particles the local move added to
the next belief, and each intention variable's posterior with its truth
(:mod:`airec_jax.model.intentions`). Numbers that are not finite become None (JSON null).
"""
from __future__ import annotations

import math

import numpy as np

from airec_jax.model import intentions


def _host(res) -> dict:
    return {k: np.asarray(v) for k, v in res.items()}


def _finite_or_none(x):
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _blocks(domain, r) -> list:
    """Each episode's intention trace entry (empty dicts without intention variables)."""
    if not intentions.variables(domain):
        return [{} for _ in r["steps"]]
    return [intentions.trace_block(domain, r["intent_posterior"][e, :n],
                                   r["intent_truth"][e, :n])
            for e, n in enumerate(r["steps"].tolist())]


def intention_columns(domain, res) -> dict:
    """Each episode's intention metrics as columns ({name: {metric: [per episode]}},
    NaN as None; {} without variables): what a cell keeps so that merged parts give
    the same cell metrics as one run."""
    r = _host(res)
    if not intentions.variables(domain):
        return {}
    return intentions.episode_columns(intentions.episode_metrics(b)
                                      for b in _blocks(domain, r))


def intention_summary(domain, res) -> dict:
    """The cell's intention metrics (means over episodes), {} without variables."""
    return summary_from_columns(intention_columns(domain, res))


def summary_from_columns(columns: dict) -> dict:
    """The cell's intention metrics from :func:`intention_columns` (NaN as None)."""
    return _finite_or_none(intentions.cell_metrics_from_columns(columns))


def episode_traces(domain, res) -> list:
    """One dict per episode, each as long as the episode (no padding)."""
    r = _host(res)
    names = tuple(getattr(domain, "action_names", ()))
    out = []
    for e, (n, block) in enumerate(zip(r["steps"].tolist(), _blocks(domain, r))):
        acts = r["actions"][e, :n].tolist()
        visits = r["root_visits"][e, :n]
        q = np.where(visits > 0, r["q_values"][e, :n], np.nan)
        trace = {
            "steps": n,
            "actions": acts,
            "action_names": [names[a] if 0 <= a < len(names) else str(a) for a in acts],
            "observations": r["observations"][e, :n].tolist(),
            "rewards": [float(x) for x in r["rewards"][e, :n]],
            "activity": r["activity"][e, :n].tolist(),
            "root_visits": visits.tolist(),
            "q_values": [[None if math.isnan(v) else float(v) for v in row] for row in q],
            "belief_size": r["belief_size"][e, :n].tolist(),
            "reinvigorated": [bool(x) for x in r["reinvigorated"][e, :n] > 0],
            "reinvigorated_particles": r["reinvigorated"][e, :n].tolist(),
        }
        if block:
            trace["intentions"] = block
        out.append(trace)
    return out


def cell_statistics(arrays: dict) -> dict:
    """Every statistic of a cell from its per-episode data (``EPISODE_ARRAYS`` lists and
    the ``episode_intentions`` columns): what a fresh run reports and what merged parts
    recompute, by the same code."""
    return {
        **return_statistics(arrays),
        "terminal_fraction": float(np.mean(np.asarray(arrays["episode_terminal"], bool))),
        "belief_empty_episodes": int(np.sum(np.asarray(arrays["episode_belief_empty"],
                                                       bool))),
        "intentions": summary_from_columns(arrays["episode_intentions"]),
    }


def return_statistics(arrays: dict) -> dict:
    """The statistics of the returns and steps (what schema-1 cells keep lists for)."""
    from airec_jax.stats import mean_se
    d_mean, d_se = mean_se(arrays["episode_returns"])
    u_mean, u_se = mean_se(arrays["episode_undiscounted_returns"])
    return {"discounted_return_mean": d_mean, "discounted_return_se": d_se,
            "undiscounted_return_mean": u_mean, "undiscounted_return_se": u_se,
            "mean_steps": float(np.mean(np.asarray(arrays["episode_steps"], np.int64)))}
