"""A POMDP given as tables: :class:`TabularDomain` (docs/domains.md#tables-as-a-domain).

    TabularDomain(transition, observation, reward, initial, discount=0.95, max_steps=100,
                  terminal=None, name="tabular", action_names=(), state_names=(),
                  reward_range=None)

with NumPy-like arrays: ``transition`` [S, A, S'] = P(s' | s, a), ``observation``
[A, S', Z] = P(z | a, s'), ``reward`` [S, A] = R(s, a), ``initial`` [S] = P(s_0).

* **State**: ``int32[1]``, the state index. There is no step counter: the tables are
  stationary and the episode cap ``max_steps`` is the runner's.
* **Step**: s' ~ T[s, a], then z ~ O[a, s'], reward R[s, a], done = terminal[s'].
* **Terminal states**: ``terminal`` [S] (bool, default none): an episode ends when it
  *enters* a terminal state. ``initial`` must give them no mass; their rows of the tables
  must still be distributions (they are never used), e.g. self-loops.
* **Draws**: every categorical draw is one uniform u, inverted on the outcomes ordered by
  decreasing probability (ties: by index), so u < p_max gives the likeliest outcome. The
  observation's uniform comes from the step's key, the transition's from
  ``fold_in(key, 2)``; ``init_state`` uses one uniform of its key. That is the layout of
  the hand-written Tiger (``domains/tiger.py``: a listen is right when u < accuracy), so a
  tabular Tiger plays its episodes draw for draw (``examples/tabular_tiger.py``).
* **local_move**: the previous particle stepped with the real action (s' ~ T[s, a]), and
  accepted when a fresh observation z ~ O[a, s'] (from ``fold_in(key, 1)``) equals the
  real one. No perturbation: a table has no hidden freedom a generic move could re-draw
  without biasing the posterior, and an accepted particle is an exact draw from it
  (given particles of the previous belief); the belief's diversity comes from T itself.
* **Equality and hashing**: a domain is a static ``jit`` argument, and arrays are not
  hashable, so the tables are validated, normalised and fingerprinted once: ``digest``
  (SHA-256 of every table's shape and float64 bytes and of every other argument) is the
  dataclass's one field. Equal tables share one compiled planner, any difference gives
  another digest (a collision would need a SHA-256 collision). The tables themselves
  are compiled into the planner as constants: this is for small problems.

Bad input raises :class:`~airec_jax.options.ConfigError` (a ValueError) or TypeError
naming the argument and what it must be, before anything reaches JAX.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import numbers

import numpy as np

from airec_jax.model.domain import Domain
from airec_jax.options import ConfigError

# Rows of a probability table must sum to 1 within this (then they are renormalised).
ROW_TOLERANCE = 1e-6
OBS_KEY, TRANSITION_KEY = 1, 2      # fold_in(key, ...) of local_move's z and step's s'


def _array(value, name, ndim, what):
    """``value`` as a finite float64 array of ``ndim`` dimensions; ConfigError/TypeError
    naming ``name`` otherwise."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be an array {what}, got {type(value).__name__}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name} must be an array of numbers {what}: {e}") from None
    if arr.ndim != ndim:
        raise ConfigError(f"{name} must be an array {what}, got shape {arr.shape}")
    if arr.size == 0:
        raise ConfigError(f"{name} must not be empty: it is {what}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must hold finite numbers (no NaN or inf)")
    return arr


def _distributions(arr, name, index_names):
    """Check that the last axis of ``arr`` holds probability distributions (entries >= 0,
    sums 1 within ROW_TOLERANCE); return them renormalised to sum 1 exactly."""
    if np.any(arr < 0):
        where = tuple(int(i) for i in np.argwhere(arr < 0)[0])
        raise ConfigError(f"{name} must be non-negative (probabilities), got "
                          f"{arr[where]!r} at {_where(index_names, where)}")
    sums = arr.sum(axis=-1)
    bad = np.abs(sums - 1.0) > ROW_TOLERANCE
    if np.any(bad):
        where = tuple(int(i) for i in np.argwhere(bad)[0]) if sums.ndim else ()
        raise ConfigError(f"every row of {name} (over its last axis) must sum to 1 within "
                          f"{ROW_TOLERANCE:g}; the row at {_where(index_names[:-1], where)}"
                          f" sums to {float(sums[where]) if where else float(sums)!r}")
    return arr / sums[..., None]


def _where(names, index):
    return "[" + ", ".join(f"{n}={i}" for n, i in zip(names, index)) + "]" if index else \
        "the only row"


def _sampler(probs):
    """(order int32[..., n], cdf float32[..., n]) of distributions over the last axis:
    outcomes by decreasing probability (stable: ties by index) and the cumulative
    probabilities in that order, exactly 1.0 from the last outcome of positive
    probability on (so a zero-probability outcome is never drawn)."""
    order = np.argsort(-probs, axis=-1, kind="stable")
    p = np.take_along_axis(probs, order, axis=-1)
    cdf = np.cumsum(p, axis=-1)
    last = (p > 0).sum(axis=-1, keepdims=True) - 1
    cdf = np.where(np.arange(p.shape[-1]) >= last, 1.0, cdf)
    return order.astype(np.int32), cdf.astype(np.float32)


def _draw(order, cdf, u):
    """The outcome of uniform ``u`` (jnp scalar in [0, 1)) under one (order, cdf) row."""
    import jax.numpy as jnp
    i = jnp.sum(u >= cdf[:-1]).astype(jnp.int32)
    return order[i]


def _names(value, name, n, what):
    if value is None:
        return ()
    if isinstance(value, str) or not all(isinstance(v, str) for v in value):
        raise TypeError(f"{name} must be a sequence of {n} strings (one per {what}), "
                        f"or empty, got {value!r}")
    value = tuple(value)
    if len(value) not in (0, n):
        raise ConfigError(f"{name} must name all {n} {what}s (or none), got {len(value)}")
    return value


@dataclasses.dataclass(frozen=True, repr=False, init=False)
class TabularDomain(Domain):
    """A POMDP from transition [S, A, S'], observation [A, S', Z], reward [S, A] and
    initial [S] tables (the module docstring states the model, the draws, terminal
    states and local_move). Equality and hash follow :attr:`digest`, its one field."""

    digest: str

    def __init__(self, transition, observation, reward, initial, discount=0.95,
                 max_steps=100, terminal=None, name="tabular", action_names=(),
                 state_names=(), reward_range=None):
        T = _array(transition, "transition", 3, "[S, A, S'] of P(s' | s, a)")
        S, A = T.shape[0], T.shape[1]
        if T.shape[2] != S:
            raise ConfigError(f"transition must have shape [S, A, S'] with S' = S, got "
                              f"{T.shape}")
        O = _array(observation, "observation", 3, "[A, S', Z] of P(z | a, s')")
        if O.shape[:2] != (A, S):
            raise ConfigError(f"observation must have shape [A, S', Z] = [{A}, {S}, Z] "
                              f"(A = {A} actions and S = {S} states, from transition), "
                              f"got {O.shape}")
        R = _array(reward, "reward", 2, "[S, A] of R(s, a)")
        if R.shape != (S, A):
            raise ConfigError(f"reward must have shape [S, A] = [{S}, {A}], got {R.shape}")
        b0 = _array(initial, "initial", 1, "[S] of P(s_0)")
        if b0.shape != (S,):
            raise ConfigError(f"initial must have shape [S] = [{S}], got {b0.shape}")
        T = _distributions(T, "transition", ("s", "a", "s'"))
        O = _distributions(O, "observation", ("a", "s'", "z"))
        b0 = _distributions(b0, "initial", ("s",))
        if terminal is None:
            term = np.zeros((S,), bool)
        else:
            term = np.asarray(terminal)
            if term.shape != (S,) or not (term.dtype == bool or np.isin(term, (0, 1)).all()):
                raise ConfigError(f"terminal must be None or [S] = [{S}] booleans (True: "
                                  f"entering that state ends the episode), got "
                                  f"{np.asarray(terminal).tolist()!r}")
            term = term.astype(bool)
        if np.any(b0[term] > 0):
            raise ConfigError(f"initial must give terminal states no probability; it gives "
                              f"state {int(np.flatnonzero(term & (b0 > 0))[0])} "
                              f"{float(b0[term & (b0 > 0)][0])!r}")
        if isinstance(discount, bool) or not isinstance(discount, numbers.Real) or not (
                0.0 < float(discount) <= 1.0):
            raise ConfigError(f"discount must be a number in (0, 1], got {discount!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, numbers.Integral) or \
                max_steps < 1 or max_steps > 2 ** 31 - 1:
            raise ConfigError(f"max_steps must be a positive integer (real steps per "
                              f"episode), got {max_steps!r}")
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty string, got {name!r}")
        action_names = _names(action_names, "action_names", A, "action")
        state_names = _names(state_names, "state_names", S, "state")
        spread = float(R.max() - R.min())
        if reward_range is None:
            reward_range = spread if spread > 0 else 1.0
        elif isinstance(reward_range, bool) or not isinstance(reward_range, numbers.Real) \
                or not (0.0 < float(reward_range) < math.inf):
            raise ConfigError(f"reward_range must be a positive finite number (the default "
                              f"UCB exploration constant; default max - min reward = "
                              f"{spread:g}), got {reward_range!r}")
        Z = O.shape[2]
        if S > 2 ** 31 - 1 or Z > 2 ** 31 - 1:
            raise ConfigError("transition and observation are too large for int32 indices")

        h = hashlib.sha256()
        for label, arr in (("T", T), ("O", O), ("R", R), ("b0", b0), ("term", term)):
            h.update(f"{label}{arr.shape}".encode())
            h.update(np.ascontiguousarray(arr, np.float64).tobytes())
        h.update(repr((float(discount), int(max_steps), name, action_names, state_names,
                       float(reward_range))).encode())
        object.__setattr__(self, "digest", h.hexdigest())

        t_order, t_cdf = _sampler(T)
        o_order, o_cdf = _sampler(O)
        i_order, i_cdf = _sampler(b0)
        readonly = lambda a: (a.setflags(write=False), a)[1]
        self._derive(
            num_states=S, num_actions=A, num_obs=Z, state_size=1,
            discount=float(discount), max_steps=int(max_steps), name=name,
            action_names=action_names, state_names=state_names,
            reward_range=float(reward_range),
            transition=readonly(T), observation=readonly(O), reward=readonly(R),
            initial=readonly(b0), terminal=readonly(term),
            _tables=tuple(readonly(a) for a in (
                t_order, t_cdf, o_order, o_cdf, i_order, i_cdf, R.astype(np.float32), term)))

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        import jax
        import jax.numpy as jnp
        _, _, _, _, i_order, i_cdf, _, _ = self._tables
        s = _draw(jnp.asarray(i_order), jnp.asarray(i_cdf), jax.random.uniform(key))
        return jnp.reshape(s, (1,)).astype(jnp.int32)

    def _observe(self, u, action, s2):
        import jax.numpy as jnp
        _, _, o_order, o_cdf, _, _, _, _ = self._tables
        return _draw(jnp.asarray(o_order)[action, s2], jnp.asarray(o_cdf)[action, s2], u)

    def step(self, key, state, action, params):
        import jax
        import jax.numpy as jnp
        t_order, t_cdf, _, _, _, _, rew, term = self._tables
        action = jnp.asarray(action, jnp.int32)
        s = state[0]
        s2 = _draw(jnp.asarray(t_order)[s, action], jnp.asarray(t_cdf)[s, action],
                   jax.random.uniform(jax.random.fold_in(key, TRANSITION_KEY)))
        z = self._observe(jax.random.uniform(key), action, s2)
        r = jnp.asarray(rew)[s, action]
        done = jnp.asarray(term)[s2]
        return jnp.reshape(s2, (1,)).astype(jnp.int32), z.astype(jnp.int32), r, done

    def local_move(self, key, prev_state, action, obs, params):
        """The previous particle stepped with the real action, accepted when a fresh
        observation of its new state equals the real one (no perturbation)."""
        import jax
        s2, _, _, _ = self.step(key, prev_state, action, params)
        z = self._observe(jax.random.uniform(jax.random.fold_in(key, OBS_KEY)),
                          jax.numpy.asarray(action, jax.numpy.int32), s2[0])
        return s2, z == obs

    # ---- intention readout: the hidden state, when its states are named ----------------
    @property
    def intention_variables(self):
        return (("state", self.state_names),) if self.state_names else ()

    def intentions(self, state):
        import jax.numpy as jnp
        if not self.state_names:
            return jnp.zeros((0,), jnp.int32)
        return state[:1].astype(jnp.int32)

    def __repr__(self):
        return (f"<TabularDomain {self.name}: {self.num_states} states, "
                f"{self.num_actions} actions, {self.num_obs} observations>")
