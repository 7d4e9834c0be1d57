"""Intention readout: how well the belief knows what the worker intends (issue #15).

A domain names its hidden intention variables and reads them from a state (the optional
hook in airec_jax/model/domain.py):

  intention_variables: ((name, labels), ...)    V variables, variable v has k_v labels
  intention_needs: (name, ...)                   the "needed next" variables (lead times)
  intentions(state) -> int32[V]                  value index per variable, -1 = none

In the jitted episode step (pure JAX, vmappable):

  truth(domain, state) -> int32[V]
  posterior(domain, belief, count) -> float32[V, K + 1]     K = max_k k_v
      the histogram of each variable over the first ``count`` particles, divided by
      count. Column K is "none" (value -1); columns k_v..K-1 of a shorter variable are
      padding and stay 0. Each row sums to 1 (0 for an empty belief, count = 0).

On the host, per episode (numpy; n = the episode's steps):

  trace_block(domain, posteriors[n, V, K+1], truths[n, V]) -> {name: {"labels", "posterior",
      "truth", "need"}}: the trace's "intentions" entry, padding dropped; the "none" column
      (label "none", last) is kept for a need variable, or wherever it holds mass.
  episode_metrics(block, threshold=0.9) -> {name: {"accuracy", "log_loss", "brier",
      "lead_time", "needs", "recognised"}}
  cell_metrics([episode_metrics, ...]) -> the same keys, means over episodes.

Metric definitions (variable v, posterior p_t over its columns, truth y_t; steps with
y_t = -1 are excluded from the first three, NaN when no step is left):
  accuracy   mean of [argmax_k p_t(k) == y_t] (ties: the first column; the "none"
             column competes, so believing "nothing needed" when something is counts
             as wrong)
  log_loss   mean of -ln max(p_t(y_t), 1e-6)           (natural log; at most 13.8)
  brier      mean of sum_k (p_t(k) - [k == y_t])^2     (0 best, 2 worst)
  lead_time  need variables only (NaN otherwise). A need is a maximal run of steps with
             y_t = u >= 0 starting at t_need (the need arises) and ending at t_last. Its
             window opens after the last earlier step with any defined truth (or at step
             0). t_rec = the first t in [window start, t_last] with p_t(u) >= threshold;
             lead = t_need - t_rec: > 0 the belief anticipated the need, 0 it knew when
             the need arose, < 0 it learnt late, while the need lasted. A need with no
             such t is missed (no lead). lead_time = the mean lead of the recognised
             needs, NaN if none; "needs" and "recognised" count them.
A posterior row that sums to 0 (an empty belief) is scored as uniform over its columns.
Cell means skip NaN (NaN when every episode is NaN); "needs"/"recognised" are summed.
"""
from __future__ import annotations

import math

import numpy as np

LOG_LOSS_FLOOR = 1e-6
THRESHOLD = 0.9
METRICS = ("accuracy", "log_loss", "brier", "lead_time")


# ---- static description -----------------------------------------------------------------
def variables(domain) -> tuple:
    """((name, labels), ...) of the domain (empty when it has no intention hook)."""
    return tuple((str(n), tuple(labels)) for n, labels in
                 getattr(domain, "intention_variables", ()))


def num_values(domain) -> int:
    """K = the most labels of any variable (0 without variables); posteriors have K + 1
    columns, the last one "none"."""
    return max((len(labels) for _, labels in variables(domain)), default=0)


def needs(domain) -> tuple:
    return tuple(getattr(domain, "intention_needs", ()))


# ---- in the jitted step -------------------------------------------------------------------
def truth(domain, state):
    """int32[V]: the true value index of each variable in ``state`` (-1 = none)."""
    import jax.numpy as jnp
    if not variables(domain):
        return jnp.zeros((0,), jnp.int32)
    return jnp.asarray(domain.intentions(state), jnp.int32)


def posterior(domain, belief, count):
    """float32[V, K+1]: each variable's histogram over particles ``belief[:count]``
    (int32[C, S]), normalised by count; column K counts -1 ("none")."""
    import jax
    import jax.numpy as jnp
    V, K = len(variables(domain)), num_values(domain)
    if V == 0:
        return jnp.zeros((0, K + 1), jnp.float32)
    vals = jax.vmap(domain.intentions)(belief)                       # int32[C, V]
    idx = jnp.where(vals < 0, K, vals)
    live = jnp.arange(belief.shape[0]) < count
    hits = (idx[:, :, None] == jnp.arange(K + 1)) & live[:, None, None]
    hist = jnp.sum(hits, axis=0, dtype=jnp.float32)
    return hist / jnp.maximum(count, 1).astype(jnp.float32)


def readout(domain, belief, count, state):
    """(posterior float32[V, K+1], truth int32[V]) in one call."""
    return posterior(domain, belief, count), truth(domain, state)


# ---- host side: the trace entry -------------------------------------------------------------
def trace_block(domain, posteriors, truths, decimals: int = 4) -> dict:
    """The trace's "intentions" entry for one episode from per-step readouts
    (posteriors float[n, V, K+1], truths int[n, V]; n = the episode's real steps)."""
    P = np.asarray(posteriors, np.float64)
    Y = np.asarray(truths, np.int64)
    K = num_values(domain)
    need = set(needs(domain))
    block = {}
    for v, (name, labels) in enumerate(variables(domain)):
        cols = list(range(len(labels)))
        lab = list(labels)
        if name in need or (P.size and np.any(P[:, v, K] > 0)):
            cols.append(K)
            lab.append("none")
        block[name] = {
            "labels": lab,
            "posterior": np.round(P[:, v, cols], decimals).tolist() if P.size else [],
            "truth": [int(y) for y in Y[:, v]] if Y.size else [],
            "need": name in need,
        }
    return block


# ---- host side: metrics -------------------------------------------------------------------
def _rows(posterior) -> np.ndarray:
    """float[n, k], each row normalised (a zero row becomes uniform)."""
    p = np.asarray(posterior, np.float64)
    if p.ndim != 2:
        p = p.reshape(len(p), -1)
    s = p.sum(axis=1, keepdims=True)
    k = max(p.shape[1], 1)
    return np.where(s > 0, p / np.where(s > 0, s, 1.0), 1.0 / k)


def lead_times(posterior, truth, threshold: float = THRESHOLD) -> list:
    """One entry per need (maximal run of truth u >= 0): t_need - t_rec, or None when
    the need is missed (see the module docstring)."""
    p, y = _rows(posterior), np.asarray(truth, np.int64)
    leads, t, n, last_defined = [], 0, len(y), -1
    while t < n:
        if y[t] < 0:
            t += 1
            continue
        u, t_need = int(y[t]), t
        t_last = t
        while t_last + 1 < n and y[t_last + 1] == u:
            t_last += 1
        start = last_defined + 1
        hit = np.nonzero(p[start:t_last + 1, u] >= threshold)[0] if u < p.shape[1] else []
        leads.append(int(t_need - (start + hit[0])) if len(hit) else None)
        last_defined = t_last
        t = t_last + 1
    return leads


def variable_metrics(posterior, truth, need: bool = False,
                     threshold: float = THRESHOLD) -> dict:
    """The metrics of one variable in one episode (posterior [n][k], truth [n])."""
    y = np.asarray(truth, np.int64)
    nan = float("nan")
    out = {"accuracy": nan, "log_loss": nan, "brier": nan, "lead_time": nan}
    if len(y) == 0:
        return dict(out, needs=0, recognised=0) if need else out
    p = _rows(posterior)
    d = (y >= 0) & (y < p.shape[1])
    if d.any():
        pd, yd = p[d], y[d]
        onehot = np.zeros_like(pd)
        onehot[np.arange(len(yd)), yd] = 1.0
        pt = pd[np.arange(len(yd)), yd]
        out["accuracy"] = float(np.mean(np.argmax(pd, axis=1) == yd))
        out["log_loss"] = float(np.mean(-np.log(np.maximum(pt, LOG_LOSS_FLOOR))))
        out["brier"] = float(np.mean(np.sum((pd - onehot) ** 2, axis=1)))
    if need:
        leads = lead_times(p, y, threshold)
        got = [x for x in leads if x is not None]
        out["lead_time"] = float(np.mean(got)) if got else nan
        out["needs"], out["recognised"] = len(leads), len(got)
    return out


def episode_metrics(block: dict, threshold: float = THRESHOLD) -> dict:
    """{name: metrics} of one episode from its trace entry (:func:`trace_block`)."""
    return {name: variable_metrics(e["posterior"], e["truth"], bool(e.get("need")),
                                   threshold)
            for name, e in block.items()}


def _nanmean(xs) -> float:
    xs = [float(x) for x in xs if x is not None and not math.isnan(float(x))]
    return float(np.mean(xs)) if xs else float("nan")


def cell_metrics(per_episode) -> dict:
    """Means over episodes of :func:`episode_metrics` results (NaN skipped); the need
    counts are summed."""
    per_episode = list(per_episode)
    names = []
    for m in per_episode:
        names += [n for n in m if n not in names]
    out = {}
    for name in names:
        ms = [m[name] for m in per_episode if name in m]
        out[name] = {k: _nanmean(x[k] for x in ms) for k in METRICS}
        if any("needs" in x for x in ms):
            out[name]["needs"] = int(sum(x.get("needs", 0) for x in ms))
            out[name]["recognised"] = int(sum(x.get("recognised", 0) for x in ms))
    return out


def episode_columns(per_episode) -> dict:
    """Per-episode metrics as columns, {name: {metric: [value per episode]}} (NaN as
    None, so the columns are plain JSON): what a cell file keeps, so that the cell
    metrics of merged parts equal those of one run (:func:`cell_metrics_from_columns`
    of the concatenated columns)."""
    per_episode = list(per_episode)
    names = []
    for m in per_episode:
        names += [n for n in m if n not in names]
    cols = {}
    for name in names:
        ms = [m.get(name, {}) for m in per_episode]
        keys = [k for k in METRICS + ("needs", "recognised") if any(k in x for x in ms)]
        cols[name] = {k: [_json_number(x.get(k)) for x in ms] for k in keys}
    return cols


def _json_number(x):
    if x is None:
        return None
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return int(x)
    x = float(x)
    return None if math.isnan(x) or math.isinf(x) else x


def cell_metrics_from_columns(columns: dict) -> dict:
    """:func:`cell_metrics` from :func:`episode_columns` (equal to it on the same
    episodes): means over episodes with None (NaN) skipped, need counts summed."""
    out = {}
    for name, cols in columns.items():
        out[name] = {k: _nanmean(cols.get(k, ())) for k in METRICS}
        if "needs" in cols:
            out[name]["needs"] = int(sum(int(x or 0) for x in cols["needs"]))
            out[name]["recognised"] = int(sum(int(x or 0) for x in cols["recognised"]))
    return out


def concat_columns(a: dict, b: dict) -> dict:
    """The columns of episodes a then b (same variables and metrics; ValueError if not)."""
    if set(a) != set(b) or any(set(a[n]) != set(b[n]) for n in a):
        raise ValueError("the parts' intention columns name different variables or "
                         "metrics")
    return {n: {k: list(a[n][k]) + list(b[n][k]) for k in a[n]} for n in a}


def summarize(traces, threshold: float = THRESHOLD) -> dict:
    """Per-episode and cell metrics from a run's trace list (each with "intentions"):
    {"episodes": [episode_metrics, ...], "cell": cell_metrics}."""
    eps = [episode_metrics(t.get("intentions", {}), threshold) for t in traces]
    return {"episodes": eps, "cell": cell_metrics(eps)}
