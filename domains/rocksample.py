"""RockSample(n, k) (Smith & Simmons 2004), as used by POMCP (Silver & Veness 2010).

State (int32[2 + k]): [x, y, quality_0..k-1] with quality 1 = good, 0 = bad.
Actions: 0 North (y+1), 1 South (y-1), 2 East (x+1), 3 West (x-1), 4 Sample,
5 + i Check rock i. Observations: 0 none, 1 good, 2 bad.

Moving east from x = n-1 exits the grid (+10, done; the position is left unchanged).
Sampling a good rock gives +10 and makes it bad; a bad rock or an empty cell gives -10.
Check i reports the true quality with efficiency eta = (1 + 2^(-d/20)) / 2, d the
Euclidean distance from the robot to rock i. A move that would leave the grid on the
north, south or west side (masked illegal) leaves the robot in place.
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

# (n, k) -> (start (x, y), rock positions ((x, y), ...)).
LAYOUTS = {
    (7, 8): ((0, 3), ((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6))),
    (11, 11): ((0, 5), ((0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8),
                        (6, 1), (9, 3), (9, 9))),
}


def check_efficiency(distance):
    """Probability that a check at this Euclidean distance reports the true quality."""
    return 0.5 * (1.0 + jnp.exp2(-distance / HALF_EFFICIENCY_DISTANCE))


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

    def __post_init__(self):
        n, k = self.n, self.k
        if (n, k) not in LAYOUTS:
            raise ValueError(
                f"rocksample: no layout for (n, k) = ({n}, {k}); allowed: "
                f"{sorted(LAYOUTS)}")
        start, rocks = LAYOUTS[(n, k)]
        self._derive(start=start, rocks=rocks, num_actions=CHECK0 + k, state_size=Q0 + k,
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

    def _check(self, u, state, i):
        """Noisy check of rock i from one uniform: OBS_GOOD / OBS_BAD."""
        d = jnp.linalg.norm((self._rock_xy()[i] - state[X:Y + 1]).astype(jnp.float32))
        good = state[Q0 + i] == 1
        seen_good = jnp.where(coin(u, check_efficiency(d)), good, ~good)
        return jnp.where(seen_good, OBS_GOOD, OBS_BAD).astype(jnp.int32)

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        q = jax.random.bernoulli(key, 0.5, (self.k,)).astype(jnp.int32)
        xy = jnp.asarray(self.start, jnp.int32)
        return jnp.concatenate([xy, q])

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
        q = state[Q0:]
        q = jnp.where(is_sample & jnp.stack(good), 0, q)

        # Check.
        is_check = action >= CHECK0
        i = jnp.clip(action - CHECK0, 0, self.k - 1)
        z_check = self._check(jax.random.uniform(key), state, i)

        s = jnp.concatenate([jnp.stack([nx, ny]), q]).astype(jnp.int32)
        z = jnp.where(is_check, z_check, OBS_NONE).astype(jnp.int32)
        r = jnp.where(exits, 10.0, jnp.where(is_sample, r_sample, 0.0))
        return s, z, r.astype(jnp.float32), exits

    def local_move(self, key, prev_state, action, obs, params):
        """Step, flip one uniformly chosen rock, validate a fresh check against obs."""
        k_step, k_u = jax.random.split(key)
        s, _, _, _ = self.step(k_step, prev_state, action, params)
        u = jax.random.uniform(k_u, (2,))
        j = randint_from(u[0], self.k)
        s = s.at[Q0 + j].set(1 - s[Q0 + j])
        i = jnp.clip(action - CHECK0, 0, self.k - 1)
        z = self._check(u[1], s, i)
        accepted = jnp.where(action >= CHECK0, z == obs, True)
        return s, accepted

    def worker_activity(self, state):
        return jnp.int32(-1)
