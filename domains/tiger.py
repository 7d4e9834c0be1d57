"""Tiger (Kaelbling, Littman & Cassandra 1998), the standard POMDP sanity benchmark.

State (int32[1]): [tiger] with 0 = behind the left door, 1 = behind the right door.
Actions: 0 listen, 1 open left, 2 open right. Observations: 0 hear-left, 1 hear-right.
Listening costs 1 and reports the true side with probability ``accuracy``; opening a
door gives +10 (no tiger) or -100 (tiger) and ends the episode (observation 0).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from airec_jax.model.domain import Domain, coin, randint_from

LEFT, RIGHT = 0, 1
LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2
HEAR_LEFT, HEAR_RIGHT = 0, 1
TIGER = 0
STATE_SIZE = 1


@dataclasses.dataclass(frozen=True, repr=False)
class Tiger(Domain):
    name = "tiger"
    num_actions, num_obs, state_size = 3, 2, STATE_SIZE
    reward_range = 110.0
    action_names = ("listen", "open left", "open right")
    supports_relevance = False

    def default_params(self):
        return {"accuracy": 0.85}

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        tiger = randint_from(jax.random.uniform(key), 2)
        return jnp.zeros((STATE_SIZE,), jnp.int32).at[TIGER].set(tiger)

    def _listen(self, u, tiger, params):
        """Noisy listen from one uniform: the true side with probability accuracy."""
        return jnp.where(coin(u, params["accuracy"]), tiger, 1 - tiger).astype(jnp.int32)

    def step(self, key, state, action, params):
        action = jnp.asarray(action, jnp.int32)
        tiger = state[TIGER]
        is_listen = action == LISTEN
        opened = jnp.where(action == OPEN_LEFT, LEFT, RIGHT)
        z = jnp.where(is_listen, self._listen(jax.random.uniform(key), tiger, params),
                      HEAR_LEFT).astype(jnp.int32)
        r = jnp.where(is_listen, -1.0, jnp.where(opened == tiger, -100.0, 10.0))
        return state, z, r.astype(jnp.float32), ~is_listen

    def local_move(self, key, prev_state, action, obs, params):
        """Step the previous particle and validate a fresh listen against obs.

        The state is one bit that never moves, so there is nothing to perturb: an
        accepted particle is an exact draw from the Bayes posterior (old belief times the
        listen likelihood). Redrawing the tiger instead would discard the belief: every
        transform would carry the one-listen posterior (0.85) whatever had been heard
        before, which after a disagreeing listen makes the belief overconfident."""
        s, _, _, _ = self.step(key, prev_state, action, params)
        z = self._listen(jax.random.uniform(jax.random.fold_in(key, 1)), s[TIGER], params)
        accepted = jnp.where(action == LISTEN, z == obs, True)
        return s, accepted

    def worker_activity(self, state):
        return jnp.int32(-1)

    # ---- intention readout (airec_jax/model/intentions.py) ----------------------------------
    intention_variables = (("tiger", ("left", "right")),)

    def intentions(self, state):
        """int32[1]: where the tiger is (0 left, 1 right)."""
        return state[TIGER:TIGER + 1].astype(jnp.int32)
