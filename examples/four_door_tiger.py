"""Four-door Tiger: a user domain written against airec_jax's domain protocol.

The tiger hides behind one of four doors. The robot may listen (cost 1; it hears the
right door with probability ``accuracy``, otherwise one of the three others, uniformly)
or open a door: +10 if the tiger is not behind it, -100 if it is; either ends the episode.

    python3 -c "import airec_jax, examples.four_door_tiger as m; \\
        airec_jax.check_domain(m.FourDoorTiger())"
    airec run --domain examples.four_door_tiger:FourDoorTiger --sims 64 --episodes 10

docs/domains.md walks through this file.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from airec_jax.model.domain import Domain, coin, randint_from

DOORS = 4
LISTEN = 0                      # actions: 0 listen, 1 + d open door d
TIGER, LISTENS = 0, 1           # state slots
MAX_LISTENS = 3                 # the listen counter saturates here


@dataclasses.dataclass(frozen=True, repr=False)
class FourDoorTiger(Domain):
    # ---- static sizes and constants (class attributes: not configuration) ----------
    name = "four_door_tiger"
    num_actions = 1 + DOORS                 # A
    num_obs = DOORS                         # O: the door heard (0 after opening)
    state_size = 2                          # S: [tiger door, listens so far]
    discount = 0.95
    reward_range = 110.0                    # max - min reward: the UCB constant
    max_steps = 50
    action_names = ("listen",) + tuple(f"open {d}" for d in range(DOORS))

    # ---- parameters and settings --------------------------------------------------
    def default_params(self):
        return {"accuracy": 0.85}

    def settings(self):
        """Named settings for --setting (the first is the default)."""
        return {"default": {}, "noisy": {"accuracy": 0.6}}

    # ---- the model (pure JAX functions over int32[S] states) ----------------------
    def init_state(self, key, params):
        tiger = randint_from(jax.random.uniform(key), DOORS)
        return jnp.array([0, 0], jnp.int32).at[TIGER].set(tiger)

    def _hear(self, key, tiger, params):
        """The door heard: the tiger's with probability accuracy, else another one."""
        u = jax.random.uniform(key, (2,))
        other = (tiger + 1 + randint_from(u[1], DOORS - 1)) % DOORS
        return jnp.where(coin(u[0], params["accuracy"]), tiger, other).astype(jnp.int32)

    def step(self, key, state, action, params):
        action = jnp.asarray(action, jnp.int32)
        tiger = state[TIGER]
        listen = action == LISTEN
        z = jnp.where(listen, self._hear(key, tiger, params), 0).astype(jnp.int32)
        r = jnp.where(listen, -1.0, jnp.where(action - 1 == tiger, -100.0, 10.0))
        listens = jnp.minimum(state[LISTENS] + listen, MAX_LISTENS)
        s2 = state.at[LISTENS].set(listens.astype(jnp.int32))
        return s2, z, r.astype(jnp.float32), ~listen

    def local_move(self, key, prev_state, action, obs, params):
        """Particle reinvigoration: advance a particle of the previous belief with the
        real action and accept it if a fresh observation of it matches the real one.
        The tiger never moves, so there is nothing to perturb (an accepted particle is
        an exact posterior draw); a domain with hidden dynamics would perturb it here."""
        k_step, k_obs = jax.random.split(key)
        s, _, _, _ = self.step(k_step, prev_state, action, params)
        z = self._hear(k_obs, s[TIGER], params)
        return s, jnp.where(action == LISTEN, z == obs, True)

    # ---- optional: relevance hooks (PGS shaping and rollouts, IRE) ----------------
    supports_relevance = True
    num_features = DOORS                    # one IRE feature per door
    entry_action = tuple(1 + d for d in range(DOORS))   # the "open d" actions ...
    entry_feature = tuple(range(DOORS))                 # ... belong to feature d

    def pgs(self, state, params):
        """Progress score p(s): knowledge that about two listens settle the door."""
        return jnp.minimum(state[LISTENS], 2).astype(jnp.float32)

    def pgs_delta(self, state, action, next_state, params):
        """p_hat(s, a, s') - p(s): here exactly p(s') - p(s)."""
        return self.pgs(next_state, params) - self.pgs(state, params)

    def pgs_candidates(self, state, params):
        """Rollout candidates: listen until two listens, then only the doors."""
        is_listen = jnp.arange(self.num_actions) == LISTEN
        return jnp.where(state[LISTENS] >= 2, ~is_listen, is_listen)

    # pgs_lookahead (the PGS rollout's scores, one stepped copy per action), and
    # apply_features (write IRE's feature flags into a particle; this state has none)
    # keep the defaults of airec_jax.model.domain.Domain.

    # ---- optional: intention hooks (what the robot believed, airec view) -----------
    # The hidden variable the robot must infer: the tiger's door. Every run then reads
    # its posterior from the particle belief after each real step (accuracy, log-loss,
    # Brier in the run JSON's "intentions"; a heat map per variable in `airec view`).
    intention_variables = (("tiger", tuple(f"door {d}" for d in range(DOORS))),)
    intention_needs = ()                    # no "needed next" variable: no lead times

    def intentions(self, state):
        """The value index of each intention variable in ``state`` (-1: none now)."""
        return jnp.array([state[TIGER]], jnp.int32)
