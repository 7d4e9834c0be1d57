"""Worker-model fitting: maximum-likelihood expertise and perception accuracy from traces.

Maintenance only (the domain with worker parameters,
docs/models.md#maintenance-worker-policy and docs/models.md#maintenance-observations). The
likelihood is an *exact* HMM forward pass over the worker's hidden state given the robot's
actions:

* Hidden state: the 10 head bits of the compact state (act, pose, out, ok[2], insp[2]).
  A tick reads only these and present[0..2] (see ``domains.maintenance.compact_tick``);
  ``present`` is known to the robot (it is set by its own deliveries), and ``needed``
  never feeds back into the worker, so the head bits are a sufficient hidden state. Only
  48 head values are reachable from the 4 initial states (``reachable_heads``).
* Transitions come from the domain's own ``tick_table()`` (the rules themselves,
  tabulated): for each present pattern and each of the 8 coin-bit patterns, the next
  head. A tick's matrix is ``sum_c P(c; e) M_c``, with the coin-bit probabilities exactly
  those of ``Maintenance._coins`` (bits 0 and 1 come from the *same* uniform: u0 < 0.5,
  u0 < e; bit 2 is u1 < e), so it is linear (piecewise) in the expertise e.
* A robot step is the product of its ticks: ``cost[j]`` travel ticks with present as
  before, then delivery, then the regular tick (bring j); or the perception emission of
  the *pre-tick* triple followed by one tick (perceive). Emission of a perceive
  (``noisy_fields``): ``a 1[z = x] + (1 - a)/3 sum_f 1[z, x agree off field f] / size_f``.
  A bring always returns z = 2 (probability 1).
* Termination is observed (the episode stops): step t is terminal iff the head after it
  has act = DONE (completion is sticky, and DONE is entered only on completion). The
  last step of an episode that ran to ``max_steps`` carries no termination evidence (the
  traces do not record it); its act is then marginalised.
* Optional labels: ``activity[t]`` (the true act after step t) as extra evidence.

Rewards are not used (they carry ``needed`` information, which would need the needed
bits in the hidden state; leaving them out marginalises them, a valid likelihood of the
rest). Actions enter as known inputs: this is the exact likelihood when the robot's
policy depends only on its own history (actions, observations) and independent noise, as
for POMCP/RAGE and for :func:`simulate`'s policy; the model's belief-empty fallback plays
on the true state and is the exception. The only differences from the sampled domain are
float32 effects: ``u < p`` for a float32 uniform and ``floor(u * n)`` are exact to
about 1e-7.

Parameters are optimised in logit space with optax L-BFGS; standard errors are the
square roots of the diagonal of the inverse observed information, the Hessian of the
log-likelihood taken in the natural parameters at the estimate (equal to the delta
method applied to the logit-space Hessian there).
"""
from __future__ import annotations

import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from domains import maintenance as mt

PARAMS = ("expertise", "accuracy")
N_PRESENT = 8                     # present[0..2]: the tools a tick reads
FIELD_SIZES = (5, 2, 4)           # act, pose, out (docs/models.md#maintenance-observations)


class FitError(ValueError):
    """Bad input to the fit: one line naming the parameter or field."""


# ---- the exact worker chain ----------------------------------------------------------
def _head(act, pose, out, ok0=0, ok1=0, insp0=0, insp1=0):
    return act | pose << 3 | out << 4 | ok0 << 6 | ok1 << 7 | insp0 << 8 | insp1 << 9


def _head_fields(h):
    return dict(act=h & 7, pose=(h >> 3) & 1, out=(h >> 4) & 3, ok0=(h >> 6) & 1,
                ok1=(h >> 7) & 1, insp0=(h >> 8) & 1, insp1=(h >> 9) & 1)


def initial_heads():
    """The 4 equally likely initial heads (docs/models.md#maintenance-initial-state)."""
    return [_head(mt.NONE, mt.BOARD, mt.OUT_NONE, o0, o1) for o0 in (0, 1) for o1 in (0, 1)]


def _next_head(table, h, p, c):
    return int(table[((h | p << mt.HEAD_BITS) << 3) | c]) & ((1 << mt.HEAD_BITS) - 1)


@functools.lru_cache(maxsize=None)
def reachable_heads():
    """Sorted head values reachable from the initial states under any present pattern."""
    table = mt.tick_table()
    seen, todo = set(initial_heads()), list(initial_heads())
    while todo:
        h = todo.pop()
        for p in range(N_PRESENT):
            for c in range(8):
                n = _next_head(table, h, p, c)
                if n not in seen:
                    seen.add(n)
                    todo.append(n)
    return tuple(sorted(seen))


@functools.lru_cache(maxsize=None)
def chain_tables():
    """numpy tables of the chain over the reachable heads (N of them):
    move[p, c, s, s'] 0/1 (tick from s with present pattern p and coin bits c),
    eq[s, z], near[s, z] (perception: exact reading; (1/3) sum_f 1[agree off f]/size_f),
    act[s], init[s]."""
    heads = reachable_heads()
    idx = {h: i for i, h in enumerate(heads)}
    N = len(heads)
    table = mt.tick_table()
    move = np.zeros((N_PRESENT, 8, N, N), np.float64)
    for p in range(N_PRESENT):
        for c in range(8):
            for i, h in enumerate(heads):
                move[p, c, i, idx[_next_head(table, h, p, c)]] = 1.0
    eq = np.zeros((N, mt.Maintenance.num_obs))
    near = np.zeros((N, mt.Maintenance.num_obs))
    act = np.zeros(N, np.int32)
    for i, h in enumerate(heads):
        f = _head_fields(h)
        x = (f["act"], f["pose"], f["out"])
        act[i] = f["act"]
        eq[i, mt.obs_index(*x)] = 1.0
        for fld, size in enumerate(FIELD_SIZES):
            for v in range(size):
                y = list(x)
                y[fld] = v
                near[i, mt.obs_index(*y)] += 1.0 / (3 * size)
    init = np.zeros(N)
    for h in initial_heads():
        init[idx[h]] = 0.25
    return dict(move=move, eq=eq, near=near, act=act, init=init, heads=np.asarray(heads))


def coin_probs(e):
    """P(coin bits = c), c = b0 | b1 << 1 | b2 << 2, for Maintenance._coins:
    b0 = u0 < 0.5, b1 = u0 < e (the same uniform), b2 = u1 < e."""
    p11 = jnp.minimum(0.5, e)
    p10 = jnp.maximum(0.5 - e, 0.0)
    p01 = jnp.maximum(e - 0.5, 0.0)
    p00 = 1.0 - jnp.maximum(0.5, e)
    b01 = jnp.stack([p00, p10, p01, p11])          # index b0 | b1 << 1
    return jnp.concatenate([b01 * (1.0 - e), b01 * e])


def step_matrices(e):
    """float[A, 8, N, N]: the worker transition over one robot step, per action and
    present pattern (before the step): travel ticks, delivery, regular tick."""
    t = chain_tables()
    tick = jnp.einsum("c,pcij->pij", coin_probs(e), jnp.asarray(t["move"]))   # [8,N,N]
    pows = [tick]                                  # tick^1 .. tick^MAX_TRAVEL, per p
    for _ in range(mt.MAX_TRAVEL - 1):
        pows.append(pows[-1] @ tick)
    pows = jnp.stack(pows)                         # [5, 8, N, N]
    cost = np.asarray(mt.FETCH_COST)
    p = np.arange(N_PRESENT)
    after = np.asarray([[q | (1 << j) if j < 3 else q for q in p]
                        for j in range(mt.NUM_TOOLS)])          # [6, 8] present after
    bring = pows[cost[:, None] - 1, p[None, :]] @ tick[after]   # [6, 8, N, N]
    return jnp.concatenate([tick[None], bring])


def emission(a):
    """float[N, 40]: P(perceived z | head) at accuracy a."""
    t = chain_tables()
    return a * jnp.asarray(t["eq"]) + (1.0 - a) * jnp.asarray(t["near"])


# ---- data ----------------------------------------------------------------------------
def padded_traces(traces, fields=("actions", "observations", "rewards", "activity")):
    """The run JSON's traces, a list of per-episode dicts of unpadded step lists, as one
    dict of [episodes][steps] lists padded with -1; a dict is returned as it is."""
    if not isinstance(traces, list):
        return traces
    if not traces or not all(isinstance(e, dict) for e in traces):
        raise FitError("traces must be a non-empty list of episodes (objects)")
    out = {}
    for k in fields:
        if not all(k in e for e in traces):
            continue
        rows = [list(e[k]) if isinstance(e[k], list) else e[k] for e in traces]
        if not all(isinstance(r, list) for r in rows):
            raise FitError(f"traces field {k!r} must be a list of steps in every episode")
        T = max(len(r) for r in rows)
        out[k] = [r + [-1] * (T - len(r)) for r in rows]
    return out


def prepare(traces, use_labels=False, max_steps=mt.Maintenance.max_steps):
    """Validated arrays for :func:`log_likelihood` from a traces dict (the ``traces``
    of ``airec run --traces --json``): actions, observations [E, T] (-1 padded), and with
    ``use_labels`` the activity; the run JSON's per-episode list (one dict per episode,
    each its own length) is padded first. FitError (naming the field) on bad input."""
    traces = padded_traces(traces)
    if not isinstance(traces, dict):
        raise FitError("traces must be an object with 'actions' and 'observations'")
    need = ["actions", "observations"] + (["activity"] if use_labels else [])
    for k in need:
        if k not in traces:
            extra = " (needed by --labels)" if k == "activity" else ""
            raise FitError(f"traces have no {k!r} field{extra}; record them with "
                           "airec run --traces --json PATH")
    arrs = {}
    for k in need:
        try:
            arrs[k] = np.asarray(traces[k], dtype=np.int64)
        except (TypeError, ValueError):
            raise FitError(f"traces field {k!r} must be a list of equal-length integer "
                           "lists") from None
        if arrs[k].ndim != 2 or arrs[k].shape[0] == 0:
            raise FitError(f"traces field {k!r} must be a non-empty [episodes][steps] array,"
                           f" got shape {arrs[k].shape}")
    shape = arrs["actions"].shape
    for k, v in arrs.items():
        if v.shape != shape:
            raise FitError(f"traces field {k!r} has shape {v.shape}, 'actions' {shape}")
    if shape[1] > max_steps:
        raise FitError(f"traces have {shape[1]} steps, more than maintenance's max_steps "
                       f"{max_steps}")
    A, Z = arrs["actions"], arrs["observations"]
    if A.min() < -1 or A.max() >= mt.Maintenance.num_actions:
        raise FitError("traces field 'actions' must hold maintenance actions 0..6 (-1 pad)")
    if Z.min() < -1 or Z.max() >= mt.Maintenance.num_obs:
        raise FitError("traces field 'observations' must hold maintenance observations "
                       "0..39 (-1 pad)")
    valid = A >= 0
    steps = valid.sum(1)
    if np.any(valid[:, 1:] & ~valid[:, :-1]) or np.any(steps == 0):
        raise FitError("traces field 'actions': each episode must be a non-empty prefix of "
                       "actions followed by -1 padding")
    if np.any((Z >= 0) != valid):
        raise FitError("traces field 'observations' is padded differently from 'actions'")
    if np.any(valid & (A > 0) & (Z != mt.BRING_OBS)):
        raise FitError("traces field 'observations': a bring action must observe "
                       f"{mt.BRING_OBS}; these are not maintenance traces")
    T = int(steps.max())           # drop the all-padding tail
    A, Z, valid = A[:, :T], Z[:, :T], valid[:, :T]
    shape = A.shape
    last = steps - 1
    t_idx = np.arange(T)[None, :]
    terminal_known = (t_idx < last[:, None]) | ((t_idx == last[:, None])
                                                & (last[:, None] < max_steps - 1))
    done = t_idx == last[:, None]
    labels = np.full(shape, -1)
    if use_labels:
        L = arrs["activity"]
        if np.any(L[:, T:] != -1) or np.any((L[:, :T] >= 0) != valid) or L.max() > mt.DONE:
            raise FitError("traces field 'activity' must hold 0..4 on the played steps and "
                           "-1 after them")
        labels = L[:, :T]
    # present[0..2] before each step, from the robot's own deliveries.
    bring3 = valid & (A >= 1) & (A <= 3)
    bit = np.where(bring3, 1 << np.clip(A - 1, 0, 2), 0)
    present = np.zeros(shape, np.int64)
    acc = np.zeros(shape[0], np.int64)
    for t in range(T):
        present[:, t] = acc
        acc = acc | bit[:, t]
    return dict(actions=jnp.asarray(np.maximum(A, 0), jnp.int32),
                obs=jnp.asarray(np.maximum(Z, 0), jnp.int32),
                valid=jnp.asarray(valid), present=jnp.asarray(present, jnp.int32),
                known=jnp.asarray(terminal_known & valid), done=jnp.asarray(done),
                labels=jnp.asarray(labels, jnp.int32), episodes=int(shape[0]),
                steps=int(steps.sum()))


def _loglik_terms(e, a, data):
    """Per-episode log-likelihoods (scaled forward algorithm, time-major scan)."""
    t = chain_tables()
    S = step_matrices(e)                               # [A, 8, N, N]
    Em = emission(a)                                   # [N, 40]
    act = jnp.asarray(t["act"])
    is_done = (act == mt.DONE).astype(Em.dtype)
    E = data["actions"].shape[0]
    alpha0 = jnp.broadcast_to(jnp.asarray(t["init"], Em.dtype), (E, Em.shape[0]))

    def body(carry, x):
        alpha, ll = carry
        a_t, z_t, valid, p_t, known, done, lab = x
        em = jnp.where((a_t == mt.PERCEIVE)[:, None], Em[:, z_t].T, 1.0)
        nxt = jnp.einsum("en,enm->em", alpha * em, S[a_t, p_t])
        ev = jnp.where(known[:, None], jnp.where(done[:, None], is_done, 1.0 - is_done), 1.0)
        ev = ev * jnp.where((lab >= 0)[:, None], (act[None, :] == lab[:, None]), 1.0)
        nxt = nxt * ev
        c = jnp.sum(nxt, axis=1)
        safe = jnp.where(valid, c, 1.0)
        alpha = jnp.where(valid[:, None], nxt / safe[:, None], alpha)
        return (alpha, ll + jnp.log(safe)), None

    xs = tuple(jnp.swapaxes(data[k], 0, 1) for k in
               ("actions", "obs", "valid", "present", "known", "done", "labels"))
    (_, ll), _ = jax.lax.scan(body, (alpha0, jnp.zeros((E,), Em.dtype)), xs)
    return ll


def episode_loglik(e, a, data):
    """float[E]: each episode's exact log-likelihood at expertise e, accuracy a."""
    return _loglik_terms(e, a, data)


def log_likelihood(e, a, data):
    return jnp.sum(_loglik_terms(e, a, data))


def _padded(data, T=mt.Maintenance.max_steps):
    """Pad to [2^k >= 16 episodes, max_steps] with invalid steps (likelihood 1), so data
    sets of similar size share one compiled (and persistently cached) executable."""
    E, T0 = data["valid"].shape
    E2 = max(16, 1 << (E - 1).bit_length())
    pad = lambda x: jnp.pad(x, ((0, E2 - E), (0, T - T0)),
                            constant_values=-1 if x.dtype != jnp.bool_ else False)
    out = {k: pad(v) for k, v in data.items()}
    out["actions"], out["obs"], out["present"] = (jnp.maximum(out[k], 0) for k in
                                                  ("actions", "obs", "present"))
    return out


def _to_nat(theta):
    return jax.nn.sigmoid(theta)


# ---- maximum likelihood --------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _optimizer():
    import optax
    return optax.lbfgs()


def _neg_ll(theta, data, scale):
    e, a = _to_nat(theta)
    return -scale * log_likelihood(e, a, data)


@jax.jit
def _lbfgs_step(x, state, data, scale):
    import optax
    loss = lambda th: _neg_ll(th, data, scale)
    value, grad = optax.value_and_grad_from_state(loss)(x, state=state)
    upd, state = _optimizer().update(grad, state, x, value=value, grad=grad, value_fn=loss)
    return optax.apply_updates(x, upd), state, value, grad


@jax.jit
def _hessian(p, data):
    return jax.hessian(lambda q: log_likelihood(q[0], q[1], data))(p)


_loglik_jit = jax.jit(log_likelihood)
_episode_loglik_jit = jax.jit(episode_loglik)


def fit_data(data, init=(0.7, 0.8), max_iter=100, tol=1e-6):
    """Maximise the log-likelihood with optax L-BFGS in logit space. Returns a dict with
    estimates, standard errors (inverse observed information, natural space), the
    log-likelihood, the covariance, the iterations and the final gradient norm."""
    data = _padded({k: v for k, v in data.items() if not isinstance(v, int)})
    scale = jnp.float32(1.0 / max(1, int(np.asarray(data["valid"]).sum())))
    init = jnp.asarray(init, jnp.float32)
    if not np.isfinite(float(_loglik_jit(init[0], init[1], data))):
        ep = np.asarray(_episode_loglik_jit(init[0], init[1], data))
        bad = int(np.flatnonzero(~np.isfinite(ep))[0])
        raise FitError(f"traces: episode {bad} is impossible under the maintenance model "
                       "(an observation or termination no worker path explains)")
    x = jnp.log(init / (1.0 - init))
    state = _optimizer().init(x)
    gnorm, it = float("inf"), 0
    for it in range(1, max_iter + 1):
        x, state, _, grad = _lbfgs_step(x, state, data, scale)
        gnorm = float(jnp.linalg.norm(grad))
        if gnorm < tol:
            break
    est = _to_nat(x)
    H = np.asarray(_hessian(est, data), np.float64)
    try:
        cov = np.linalg.inv(-H)
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.nan)
    var = np.diag(cov)
    se = np.sqrt(np.where(var > 0, var, np.nan))
    est = np.asarray(est, np.float64)
    return {
        "expertise": {"estimate": float(est[0]), "stderr": float(se[0])},
        "accuracy": {"estimate": float(est[1]), "stderr": float(se[1])},
        "loglik": float(_loglik_jit(jnp.float32(est[0]), jnp.float32(est[1]), data)),
        "covariance": cov.tolist(), "iterations": it, "grad_norm": gnorm,
    }


def fit_traces(traces, use_labels=False, **kw):
    """:func:`fit_data` on a traces dict; adds the episode and step counts."""
    data = prepare(traces, use_labels)
    out = fit_data(data, **kw)
    out.update(episodes=data["episodes"], steps=data["steps"], labels=bool(use_labels))
    return out


# ---- a planning-free simulator for recovery studies ----------------------------------
IMPLIED_TOOL = np.full(mt.Maintenance.num_obs, -1, np.int32)
for _z in range(mt.Maintenance.num_obs):
    _a, _p = _z // 8, (_z // 4) % 2
    IMPLIED_TOOL[_z] = (0 if _a == mt.SCREW else 1 if (_a == mt.INSPECT and _p == mt.BOARD)
                        else 2 if _a == mt.REPLACE else -1)


@functools.partial(jax.jit, static_argnums=(0, 3))
def _simulate(domain, keys, params, eps):
    T = domain.max_steps
    implied = jnp.asarray(IMPLIED_TOOL)

    def episode(key, params):
        k0, k1 = jax.random.split(key)
        s0 = domain.init_state(k0, params)

        def body(c, t):
            s, done, last_a, last_z, present = c
            kt = jax.random.fold_in(k1, t)
            k_pol, k_tool, k_env = jax.random.split(kt, 3)
            j = implied[jnp.maximum(last_z, 0)]
            react = (last_a == mt.PERCEIVE) & (j >= 0) & ~present[jnp.maximum(j, 0)]
            rand_bring = jax.random.uniform(k_pol) < eps
            a = jnp.where(react, j + 1,
                          jnp.where(rand_bring, 1 + jax.random.randint(k_tool, (), 0, 6),
                                    mt.PERCEIVE)).astype(jnp.int32)
            s2, z, r, d = domain.step(k_env, s, a, params)
            live = ~done
            rec = (jnp.where(live, a, -1), jnp.where(live, z, -1), jnp.where(live, r, 0.0),
                   jnp.where(live, domain.worker_activity(s2), -1))
            present2 = present.at[jnp.clip(a - 1, 0, 5)].set(present[jnp.clip(a - 1, 0, 5)]
                                                            | (a > 0))
            new = (jnp.where(live, s2, s), done | d, jnp.where(live, a, last_a),
                   jnp.where(live, z, last_z), jnp.where(live, present2, present))
            return new, rec

        c0 = (s0, jnp.bool_(False), jnp.int32(-1), jnp.int32(-1), jnp.zeros(6, bool))
        _, (A, Z, R, L) = jax.lax.scan(body, c0, jnp.arange(T))
        return A, Z, R, L

    return jax.vmap(episode)(keys, params)


def simulate(episodes, expertise=0.75, accuracy=0.85, seed=0, eps=0.1):
    """Traces (the ``traces`` dict of ``airec run --traces``) of ``episodes`` Maintenance
    episodes under a cheap observation-driven policy: after a perception that implies a
    tool (SCREW: screwdriver, INSPECT at BOARD: multimeter, REPLACE: part) not yet
    delivered, bring it; otherwise bring a uniformly random tool w.p. ``eps``, else
    perceive. The policy reads only the robot's own history, so the fit's likelihood is
    exact for these traces."""
    dom = mt.Maintenance()
    params = dom.make_params(expertise=expertise, accuracy=accuracy)
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (episodes,)), params)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(
        jnp.arange(episodes, dtype=jnp.uint32))
    A, Z, R, L = _simulate(dom, keys, params, float(eps))
    return {"actions": np.asarray(A).tolist(), "observations": np.asarray(Z).tolist(),
            "rewards": np.asarray(R).tolist(), "activity": np.asarray(L).tolist()}


# ---- loading -------------------------------------------------------------------------
def load_traces(path, domain):
    """(traces dict, summary dict) from an ``airec run --traces --json`` file (or a bare
    traces object). FitError naming the problem otherwise."""
    if domain != "maintenance":
        raise FitError(f"--domain {domain!r} has no fittable worker parameters; only "
                       "maintenance (expertise, accuracy) is supported")
    if not os.path.isfile(path):
        raise FitError(f"TRACES file {path!r} not found")
    try:
        with open(path) as f:
            doc = json.load(f)
    except (OSError, ValueError) as e:
        raise FitError(f"TRACES file {path!r} is not readable JSON ({e.__class__.__name__})"
                       ) from None
    if not isinstance(doc, dict):
        raise FitError(f"TRACES file {path!r} must hold a JSON object")
    if "domain" in doc and doc["domain"] != domain:
        raise FitError(f"TRACES file {path!r} records domain {doc['domain']!r}, not "
                       f"--domain {domain!r}")
    traces = doc.get("traces", doc if "actions" in doc else None)
    if traces is None:
        raise FitError(f"TRACES file {path!r} has no 'traces'; record them with "
                       "airec run --traces --json PATH")
    return traces, doc
