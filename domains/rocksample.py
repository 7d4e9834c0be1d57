"""RockSample(n, k) (Smith & Simmons 2004), as used by POMCP (Silver & Veness 2010).

State (int32[2 + 5k]): [x, y, quality_0..k-1, collected_0..k-1, count_0..k-1,
measured_0..k-1, logodds_0..k-1] (docs/models.md#rocksample). quality 1 = good, 0 = bad.
The rest is the evidence of the check readings, per rock: collected (0: not sampled yet,
1: sampled while good, 2: sampled while bad), count (good minus bad readings), measured
(readings) and the log-likelihood ratio ln P(readings | good) / P(readings | bad) as
float32 bits (+-inf after a perfect reading, taken standing on the rock), as the
authors' C++ ROCKSAMPLE_STATE keeps Collected, Count, Measured and LikelihoodValuable /
LikelihoodWorthless / ProbValuable. A check of a not yet sampled rock updates them from
its own reading; a check of a sampled rock updates nothing (the C++ never checks one:
such checks are illegal there).

The evidence is a function of the history (the actions and observations since the
episode began) alone, never of the hidden qualities: collected is set by a sample at the
rock's position (the position follows from the actions), count, measured and logodds by
each check's observation and the robot's position. ``step`` updates them from the
observation it returns, ``local_move`` from the real observation, and every initial
particle starts from zero evidence. So every particle of a belief, and every particle that
reaches a search node (the same action-observation path from the root), holds the same
evidence, the one that history gives: the preferred actions and the PGS score
read it from any one particle exactly, as the C++ reads it from the history (its
GeneratePreferred sums the readings in HISTORY) or from the state's fields.

Actions: 0 North (y+1), 1 South (y-1), 2 East (x+1), 3 West (x-1), 4 Sample,
5 + i Check rock i. Observations: 0 none, 1 good, 2 bad.

Moving east from x = n-1 exits the grid (+10, done; the position is left unchanged).
Sampling a good rock gives +10 and makes it bad; a bad rock or an empty cell gives -10.
Check i reports the true quality with efficiency eta = (1 + 2^(-d/20)) / 2, d the
Euclidean distance from the robot to rock i. A move that would leave the grid on the
north, south or west side (masked illegal) leaves the robot in place.

``preferred_actions`` are Silver and Veness's (the C++ ROCKSAMPLE::GeneratePreferred at
--rolloutKnowledge 2); ``pgs``, ``pgs_delta`` and ``pgs_candidates`` the authors' PGS
(ROCKSAMPLE::PGS, PGS_RO, GeneratePGS); no IRE features (the C++ defines no F-table for
RockSample). docs/models.md#rocksample states every rule.
"""
from __future__ import annotations

import dataclasses
import functools
import operator

import jax
import jax.numpy as jnp

from airec_jax.model.domain import Domain, coin, randint_from

NORTH, SOUTH, EAST, WEST, SAMPLE, CHECK0 = 0, 1, 2, 3, 4, 5
OBS_NONE, OBS_GOOD, OBS_BAD = 0, 1, 2
X, Y, Q0 = 0, 1, 2
HALF_EFFICIENCY_DISTANCE = 20.0
NOT_COLLECTED, COLLECTED_GOOD, COLLECTED_BAD = 0, 1, 2
# The evidence blocks after the qualities, each k long: (first slot) = Q0 + block * k.
COLLECTED, COUNT, MEASURED, LOGODDS = 1, 2, 3, 4
# Preferred actions (Silver & Veness; the C++ GeneratePreferred): check a rock only while
# it has fewer than this many readings and |good - bad| < CHECK_COUNT_LIMIT.
CHECK_MEASURED_LIMIT, CHECK_COUNT_LIMIT = 5, 2
# PGS (the C++ ROCKSAMPLE::PGS): an unsampled, measured rock whose belief has binary
# entropy H(P(good)) > 0.5 bits scores -1. H(p) = 0.5 at p = P_HALF_ENTROPY; with
# P = 1 / (1 + e^-L), H(P) > 0.5 <=> |L| < LOGODDS_HALF_ENTROPY (no NaN at P = 0 or 1,
# where the C++'s 0 * log2(0) is NaN, NaN > 0.5 false: the same verdict).
ENTROPY_LIMIT = 0.5


def _half_entropy_p():
    """p in (0, 1/2) with binary entropy ENTROPY_LIMIT bits (bisection, float64)."""
    import math
    lo, hi = 1e-12, 0.5
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        h = -mid * math.log2(mid) - (1 - mid) * math.log2(1 - mid)
        lo, hi = (mid, hi) if h < ENTROPY_LIMIT else (lo, mid)
    return 0.5 * (lo + hi)


P_HALF_ENTROPY = _half_entropy_p()                      # 0.110028
LOGODDS_HALF_ENTROPY = float(__import__("math").log((1 - P_HALF_ENTROPY) / P_HALF_ENTROPY))

# (n, k) -> (start (x, y), rock positions ((x, y), ...)).
LAYOUTS = {
    (7, 8): ((0, 3), ((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6))),
    (11, 11): ((0, 5), ((0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8),
                        (6, 1), (9, 3), (9, 9))),
}


def check_efficiency(distance):
    """Probability that a check at this Euclidean distance reports the true quality."""
    return 0.5 * (1.0 + jnp.exp2(-distance / HALF_EFFICIENCY_DISTANCE))


def _points_of(collected, count, measured, logodds):
    """float32[k]: each rock's PGS points from its evidence (RockSample._points)."""
    uncertain = (measured > 0) & (jnp.abs(logodds) < LOGODDS_HALF_ENTROPY)
    pts = jnp.where(collected == COLLECTED_GOOD, jnp.where(count != 0, 1.0, 0.0),
                    jnp.where(collected == COLLECTED_BAD, -1.0,
                              jnp.where(uncertain, -1.0, 0.0)))
    return pts.astype(jnp.float32)


@dataclasses.dataclass(frozen=True, repr=False)
class RockSample(Domain):
    name = "rocksample"
    reward_range = 20.0
    num_obs = 3
    # Long uniform rollouts: 4 rollout steps per lane iteration (x1.9 sims/s, measured
    # by scripts/benchmark.py Part 4); results do not depend on it.
    rollout_burst = 4

    n: int = 7
    k: int = 8

    # PGS (docs/models.md#rocksample-pgs); no IRE features: the C++ has no F-table here.
    supports_relevance = True
    num_features = 0
    entry_action = ()
    entry_feature = ()

    def __post_init__(self):
        n, k = self.n, self.k
        if (n, k) not in LAYOUTS:
            raise ValueError(
                f"rocksample: no layout for (n, k) = ({n}, {k}); allowed: "
                f"{sorted(LAYOUTS)}")
        start, rocks = LAYOUTS[(n, k)]
        self._derive(start=start, rocks=rocks, num_actions=CHECK0 + k,
                     state_size=Q0 + (LOGODDS + 1) * k,
                     action_names=(("north", "south", "east", "west", "sample")
                                   + tuple(f"check {i}" for i in range(k))))

    def __repr__(self):
        return f"<{type(self).__name__} {self.name}({self.n},{self.k})>"

    # ---- helpers ----------------------------------------------------------------------
    def _rock_xy(self):
        return jnp.asarray(self.rocks, jnp.int32)          # int32[k, 2]

    def _on_rock(self, state):
        """bool per rock (a Python list): the robot stands on it. Scalar compares against
        the constant positions, unrolled: they fuse into whatever reads them, where a
        table lookup or a reduction over rocks is a kernel of its own on every step."""
        x, y = state[X], state[Y]
        return [(x == rx) & (y == ry) for rx, ry in self.rocks]

    def _on_any_rock(self, state):
        """bool: the robot stands on some rock."""
        return functools.reduce(operator.or_, self._on_rock(state))

    def _distance(self, state, i):
        return jnp.linalg.norm((self._rock_xy()[i] - state[X:Y + 1]).astype(jnp.float32))

    def _check(self, u, state, i):
        """Noisy check of rock i from one uniform: OBS_GOOD / OBS_BAD."""
        d = self._distance(state, i)
        good = state[Q0 + i] == 1
        seen_good = jnp.where(coin(u, check_efficiency(d)), good, ~good)
        return jnp.where(seen_good, OBS_GOOD, OBS_BAD).astype(jnp.int32)

    # ---- evidence (module docstring; docs/models.md#rocksample-evidence) --------------
    def _block(self, state, block):
        """int32[k]: one evidence block of ``state``."""
        first = Q0 + block * self.k
        return state[first:first + self.k]

    def evidence(self, state):
        """The evidence as a dict of [k] arrays: collected, count, measured (int32) and
        logodds (float32, the log-likelihood ratio good : bad of the readings)."""
        return {"collected": self._block(state, COLLECTED),
                "count": self._block(state, COUNT),
                "measured": self._block(state, MEASURED),
                "logodds": jax.lax.bitcast_convert_type(self._block(state, LOGODDS),
                                                        jnp.float32)}

    def _with_evidence(self, state, collected, count, measured, logodds):
        bits = jax.lax.bitcast_convert_type(logodds.astype(jnp.float32), jnp.int32)
        return jnp.concatenate([state[:Q0 + self.k], collected, count, measured,
                                bits]).astype(jnp.int32)

    def _record(self, prev_state, s, action, obs):
        """``s`` (the state after ``action`` from ``prev_state``) with the evidence of
        ``prev_state`` advanced by ``action`` and its observation ``obs``: a sample
        marks the rock under the robot collected (good or bad as it was before the
        sample), a check of a not yet collected rock adds its reading."""
        ev = self.evidence(prev_state)
        rock = jnp.arange(self.k)
        on = jnp.stack(self._on_rock(prev_state))
        q_before = prev_state[Q0:Q0 + self.k]
        fresh = ev["collected"] == NOT_COLLECTED
        sampled = (action == SAMPLE) & on & fresh
        collected = jnp.where(sampled, jnp.where(q_before == 1, COLLECTED_GOOD,
                                                 COLLECTED_BAD), ev["collected"])
        i = jnp.clip(action - CHECK0, 0, self.k - 1)
        checked = (action >= CHECK0) & (rock == i) & fresh
        good = obs == OBS_GOOD
        eff = check_efficiency(self._distance(prev_state, i))
        # ln eta - ln(1 - eta): +inf for a perfect reading (eta = 1, distance 0)
        step = jnp.log(eff) - jnp.log(1.0 - eff)
        count = ev["count"] + jnp.where(checked, jnp.where(good, 1, -1), 0)
        measured = ev["measured"] + checked.astype(jnp.int32)
        logodds = jnp.where(checked, ev["logodds"] + jnp.where(good, step, -step),
                            ev["logodds"])
        return self._with_evidence(s, collected, count, measured, logodds)

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        q = jax.random.bernoulli(key, 0.5, (self.k,)).astype(jnp.int32)
        xy = jnp.asarray(self.start, jnp.int32)
        # no readings yet: every evidence slot 0 (logodds 0.0 is the int32 bits 0)
        return jnp.concatenate([xy, q, jnp.zeros((LOGODDS * self.k,), jnp.int32)])

    def legal_actions(self, state, params):
        x, y = state[X], state[Y]
        on_rock = self._on_any_rock(state)
        moves = jnp.stack([y < self.n - 1, y > 0, jnp.bool_(True), x > 0, on_rock])
        return jnp.concatenate([moves, jnp.ones((self.k,), bool)])

    def step(self, key, state, action, params):
        action = jnp.asarray(action, jnp.int32)
        x, y = state[X], state[Y]
        n = self.n

        # Moves (north/south/west clamp at the border; east past n-1 exits).
        nx = jnp.where(action == EAST, jnp.minimum(x + 1, n - 1),
                       jnp.where(action == WEST, jnp.maximum(x - 1, 0), x))
        ny = jnp.where(action == NORTH, jnp.minimum(y + 1, n - 1),
                       jnp.where(action == SOUTH, jnp.maximum(y - 1, 0), y))
        exits = (action == EAST) & (x == n - 1)

        # Sample.
        on = self._on_rock(state)
        is_sample = action == SAMPLE
        good = [m & (state[Q0 + i] == 1) for i, m in enumerate(on)]
        good_here = functools.reduce(operator.or_, good)
        r_sample = jnp.where(good_here, 10.0, -10.0)
        q = state[Q0:Q0 + self.k]
        q = jnp.where(is_sample & jnp.stack(good), 0, q)

        # Check.
        is_check = action >= CHECK0
        i = jnp.clip(action - CHECK0, 0, self.k - 1)
        z_check = self._check(jax.random.uniform(key), state, i)

        z = jnp.where(is_check, z_check, OBS_NONE).astype(jnp.int32)
        s = jnp.concatenate([jnp.stack([nx, ny]), q, state[Q0 + self.k:]]).astype(jnp.int32)
        s = self._record(state, s, action, z)
        r = jnp.where(exits, 10.0, jnp.where(is_sample, r_sample, 0.0))
        return s, z, r.astype(jnp.float32), exits

    def local_move(self, key, prev_state, action, obs, params):
        """Step, flip one uniformly chosen rock, validate a fresh check against obs.

        The evidence is advanced with the real observation ``obs``, not the step's own
        draw, so a transformed particle carries the history's evidence like every other
        particle (the C++ LocalMove corrects Count by 2 where the two readings differ but
        leaves Measured's likelihoods with the step's draw; docs/models.md#rocksample-
        differences-and-quirks)."""
        k_step, k_u = jax.random.split(key)
        s, _, _, _ = self.step(k_step, prev_state, action, params)
        s = self._record(prev_state, s, action, obs)
        u = jax.random.uniform(k_u, (2,))
        j = randint_from(u[0], self.k)
        s = s.at[Q0 + j].set(1 - s[Q0 + j])
        i = jnp.clip(action - CHECK0, 0, self.k - 1)
        z = self._check(u[1], s, i)
        accepted = jnp.where(action >= CHECK0, z == obs, True)
        return s, accepted

    def worker_activity(self, state):
        return jnp.int32(-1)

    # ---- the C++'s legal set, preferred actions, PGS --------------------------------------
    def cpp_legal(self, state, params=None):
        """bool[A]: the C++ ROCKSAMPLE::GenerateLegal: north/south/west inside the grid,
        east always, sample on a rock not yet collected, check a rock not yet
        collected (ours also allows sampling and checking collected rocks)."""
        x, y = state[X], state[Y]
        fresh = self.evidence(state)["collected"] == NOT_COLLECTED
        on = jnp.stack(self._on_rock(state))
        moves = jnp.stack([y < self.n - 1, y > 0, jnp.bool_(True), x > 0,
                           jnp.any(on & fresh)])
        return jnp.concatenate([moves, fresh])

    def preferred_actions(self, state, params):
        """Silver and Veness's preferred actions, as the C++ ROCKSAMPLE::GeneratePreferred
        (--rolloutKnowledge 2) computes them, from the evidence in the state:

        1. on a rock not yet collected with more good than bad readings: sample, alone;
        2. no rock left that is not collected with good >= bad readings: east, alone;
        3. else a move towards such a rock (north if one lies north, y + 1 inside the
           grid; east if one lies east; south, west likewise), and a check of every
           rock not collected, with fewer than 5 readings, |good - bad| < 2 and a belief
           that is not certain (no perfect reading: P(good) is not 0 or 1);
        4. an empty set (the only such rock under the robot and not worth a check): the
           C++ legal set (``cpp_legal``), as the C++'s SelectRandom falls back to it.
        bool[A]."""
        x, y = state[X], state[Y]
        ev = self.evidence(state)
        fresh = ev["collected"] == NOT_COLLECTED
        count = ev["count"]
        on = jnp.stack(self._on_rock(state))
        rx, ry = self._rock_xy()[:, 0], self._rock_xy()[:, 1]
        sample_now = jnp.any(on & fresh & (count > 0))
        interesting = fresh & (count >= 0)
        all_bad = ~jnp.any(interesting)
        north = (y + 1 < self.n) & jnp.any(interesting & (ry > y))
        east = jnp.any(interesting & (rx > x))
        south = (y - 1 >= 0) & jnp.any(interesting & (ry < y))
        west = (x - 1 >= 0) & jnp.any(interesting & (rx < x))
        checks = (fresh & ~jnp.isinf(ev["logodds"]) & (ev["measured"] < CHECK_MEASURED_LIMIT)
                  & (jnp.abs(count) < CHECK_COUNT_LIMIT))
        general = jnp.concatenate([jnp.stack([north, south, east, west, jnp.bool_(False)]),
                                   checks])
        general = jnp.where(jnp.any(general), general, self.cpp_legal(state))
        only = lambda a: jnp.arange(self.num_actions) == a
        return jnp.where(sample_now, only(SAMPLE), jnp.where(all_bad, only(EAST), general))

    def _points(self, state):
        """float32[k]: each rock's PGS points (the C++ ROCKSAMPLE::PGS, per rock):
        collected good with a reading count good - bad != 0: +1; collected bad: -1; not
        collected, measured, with binary entropy H(P(good)) > 0.5: -1; else 0."""
        return _points_of(**self.evidence(state))

    def pgs(self, state, params):
        """The PGS point function p(s): the sum of every rock's points."""
        return jnp.sum(self._points(state))

    def pgs_delta(self, state, action, next_state, params):
        """p(s') - p(s): the C++ PGS_RO's difference on the rock the action touches (the
        sampled or checked one; a move touches none), which is every rock whose points
        can change in one step."""
        return self.pgs(next_state, params) - self.pgs(state, params)

    def pgs_lookahead(self, key, state, params):
        """The protocol's default look-ahead (every action stepped once on a copy, with
        the keys ``split(key, A)``, scored by ``pgs_delta``), bit for bit, without the
        steps (docs/models.md#rocksample-pgs). Only the touched rock's points can change:
        none for a move; for a sample the rock under the robot, if not yet collected,
        becomes collected good or bad; for check i a reading drawn as the step draws
        it (the one uniform of ``keys[5 + i]``) advances rock i's evidence if it is not
        collected. The points are integers, so p(s) - points_i(s) + points_i(s') is
        exactly the default's p(s) + (p(s') - p(s))."""
        k = self.k
        ev = self.evidence(state)
        pts = _points_of(**ev)
        base = jnp.sum(pts)
        fresh = ev["collected"] == NOT_COLLECTED
        q = state[Q0:Q0 + k]

        on = jnp.stack(self._on_rock(state))
        sampled = jnp.where(on & fresh, jnp.where(q == 1, COLLECTED_GOOD, COLLECTED_BAD),
                            ev["collected"])
        v_sample = base + jnp.sum(_points_of(sampled, ev["count"], ev["measured"],
                                             ev["logodds"]) - pts)

        rocks = jnp.arange(k)
        # keys[5 + i] of split(key, A), computed alone: child j of a split is the
        # fold-in of j (rng.split2), so the 5 move and sample keys are never drawn
        u = jnp.stack([jax.random.uniform(jax.random.fold_in(key, CHECK0 + i))
                       for i in range(k)])
        z = jax.vmap(lambda ui, i: self._check(ui, state, i))(u, rocks)
        good = z == OBS_GOOD
        eff = jax.vmap(lambda i: check_efficiency(self._distance(state, i)))(rocks)
        step = jnp.log(eff) - jnp.log(1.0 - eff)
        count = ev["count"] + jnp.where(fresh, jnp.where(good, 1, -1), 0)
        measured = ev["measured"] + fresh.astype(jnp.int32)
        logodds = jnp.where(fresh, ev["logodds"] + jnp.where(good, step, -step),
                            ev["logodds"])
        v_check = base + (_points_of(ev["collected"], count, measured, logodds) - pts)
        return jnp.concatenate([jnp.full((SAMPLE,), base), v_sample[None],
                                v_check]).astype(jnp.float32)

    def pgs_candidates(self, state, params):
        """The C++ GeneratePGS scores its legal set (``cpp_legal``)."""
        return self.cpp_legal(state)
