"""Exact finite-horizon values of a small TabularDomain, by dynamic programming over its
reachable beliefs (tests only).

V_H(b) = 0 and V_t(b) = max_a [ b . R[:, a] + gamma * sum_z P(z, s' not terminal | b, a)
V_{t+1}(b_az) ] (or the mean over actions for the uniform policy), with b_az the Bayes
posterior over non-terminal states. H = max_steps: the runner's episode cap, so this is
the exact value of what ``evaluate`` plays. The reachable beliefs are memoised (keyed by
the belief rounded to 12 digits: a cache key only, each value is computed from the exact
belief), which keeps Tiger's 100-step tree to a few thousand nodes (the belief depends
only on the step and the net count of left minus right listens).
"""
import numpy as np


def belief_value(domain, policy="optimal", horizon=None, belief=None):
    """The exact value of ``domain`` (a TabularDomain) from ``belief`` (default: its
    initial distribution) over ``horizon`` real steps (default: its max_steps), under the
    optimal policy or, with ``policy="uniform"``, the uniformly random one."""
    T, O, R = domain.transition, domain.observation, domain.reward
    term, gamma = domain.terminal, domain.discount
    H = domain.max_steps if horizon is None else horizon
    A = domain.num_actions
    # joint[a, s, s', z] = T[s, a, s'] O[a, s', z], non-terminal s' only
    joint = np.einsum("sat,atz->astz", T, O) * (~term)[None, None, :, None]
    memo = {}

    def value(t, b):
        if t == H:
            return 0.0
        key = (t, tuple(np.round(b, 12)))
        if key in memo:
            return memo[key]
        q = np.empty(A)
        for a in range(A):
            nxt = np.einsum("s,stz->tz", b, joint[a])      # P(s', z), unnormalised
            pz = nxt.sum(axis=0)
            cont = sum(pz[z] * value(t + 1, nxt[:, z] / pz[z])
                       for z in range(pz.shape[0]) if pz[z] > 1e-15)
            q[a] = b @ R[:, a] + gamma * cont
        v = float(q.max() if policy == "optimal" else q.mean())
        memo[key] = v
        return v

    b0 = domain.initial if belief is None else np.asarray(belief, np.float64)
    return value(0, b0)
