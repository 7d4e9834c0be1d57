"""A deterministic toy domain for hand-computed search numbers (tests only).

State int32[1] = [t], a step counter from 0. Two actions, one observation (0).
Rewards: at t = 0 action 0 pays 1 and action 1 pays 3; at t >= 1 only action 0 is legal
and pays 2^t (2, 4, 8); the step from t = 3 is terminal. gamma = 0.5, so every return
below is exact in float32:

  return of a rollout from t = 1: 2 + 0.5*4 + 0.25*8 = 6
  return of a rollout from t = 2: 4 + 0.5*8          = 8
  return of a rollout from t = 3: 8                  (terminal)

Only the first step of an episode has a choice, so every simulation of a search is
deterministic once its root action is fixed. IRE: entry 0 = action 0 (feature 0),
entry 1 = action 1 (feature 1); shaping is zero.
"""
import jax.numpy as jnp

from airec_jax.model.domain import Domain

FIRST_REWARD = (1.0, 3.0)
LAST_T = 3


class Chain(Domain):
    name = "chain-toy"
    num_actions, num_obs, state_size = 2, 1, 1
    discount = 0.5
    reward_range = 10.0
    max_steps = 10
    supports_relevance = True
    num_features = 2
    entry_action = entry_feature = (0, 1)      # entry i: action i, feature i

    def init_state(self, key, params):
        return jnp.zeros((1,), jnp.int32)

    def step(self, key, state, action, params):
        t = state[0]
        r = jnp.where(t == 0, jnp.asarray(FIRST_REWARD, jnp.float32)[action],
                      jnp.exp2(t.astype(jnp.float32)))
        return state + 1, jnp.int32(0), r.astype(jnp.float32), t >= LAST_T

    def legal_actions(self, state, params):
        return jnp.stack([jnp.bool_(True), state[0] == 0])

    def local_move(self, key, prev_state, action, obs, params):
        return prev_state + 1, jnp.bool_(True)

    def pgs(self, state, params):
        return jnp.float32(0.0)

    def pgs_delta(self, state, action, next_state, params):
        return jnp.float32(0.0)

    def pgs_candidates(self, state, params):
        return self.legal_actions(state, params)


CHAIN = Chain()
