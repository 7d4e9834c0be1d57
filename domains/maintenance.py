"""Maintenance domain, exactly as DOMAINS.md Part A (quirks included).

State (int32[25]): [act, pose, out, ok0, ok1, insp0, insp1, present0..5, needed0..5,
active0..5]. The dead P(needed) variables are dropped (DOMAINS.md A6: nothing reads them).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from airec_jax.domain import Domain, coin, noisy_field_obs, randint_from

# Worker activity, pose, outcome.
NONE, INSPECT, SCREW, REPLACE, DONE = 0, 1, 2, 3, 4
BOARD, COMPARTMENT = 0, 1
NOT_OK, OK, OUT_NONE, FAIL = 0, 1, 2, 3

ACT, POSE, OUT = 0, 1, 2
OK0 = 3          # ok[0..1]
INSP0 = 5        # insp[0..1]
PRESENT0 = 7     # present[0..5]
NEEDED0 = 13     # needed[0..5]
ACTIVE0 = 19     # active[0..5]
STATE_SIZE = 25
NUM_TOOLS = 6
FETCH_COST = (5, 5, 5, 1, 2, 1)
MAX_TRAVEL = max(FETCH_COST)
PERCEIVE = 0
BRING_OBS = 2    # every bring returns index 2 = <NONE, BOARD, NONE> (quirk Q1)

EXPERTISE = {"low": 0.5, "medium": 0.75, "high": 0.9}


def obs_index(act, pose, out):
    return 8 * act + 4 * pose + out


class Maintenance(Domain):
    name = "maintenance"
    num_actions = 7
    num_obs = 40
    state_size = STATE_SIZE
    discount = 0.95
    reward_range = 30.0
    max_steps = 100
    action_names = ("perceive", "bring screwdriver", "bring multimeter", "bring part",
                    "bring hammer", "bring drill", "bring pliers")
    supports_relevance = True
    num_features = NUM_TOOLS
    entry_action = tuple(range(1, 7))     # feature j <-> "bring j" (action j+1)
    entry_feature = tuple(range(6))

    def default_params(self):
        return {"expertise": 0.75, "accuracy": 0.85}

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        ok = jax.random.bernoulli(key, 0.5, (2,)).astype(jnp.int32)
        s = jnp.zeros((STATE_SIZE,), jnp.int32)
        s = s.at[ACT].set(NONE).at[POSE].set(BOARD).at[OUT].set(OUT_NONE)
        s = s.at[OK0:OK0 + 2].set(ok)
        return s.at[ACTIVE0:ACTIVE0 + NUM_TOOLS].set(1)

    def worker_tick(self, u, s, params):
        """One worker tick (DOMAINS.md A2): transition, outcome, needed bookkeeping.

        u: float32[2] uniforms. Returns (state', terminal)."""
        e = params["expertise"]
        act, pose, out = s[ACT], s[POSE], s[OUT]
        ok0, ok1 = s[OK0] == 1, s[OK0 + 1] == 1
        complete = ok0 & (s[INSP0] == 1) & ok1 & (s[INSP0 + 1] == 1)

        # Stage (i): transition, tested on the state before it.
        c_insp = (act == INSPECT) & (pose == COMPARTMENT)
        b_insp = (act == INSPECT) & (pose == BOARD)
        new_act = act
        new_pose = pose
        new_act = jnp.where(act == NONE, INSPECT, new_act)
        new_pose = jnp.where(act == NONE, jnp.where(coin(u[0], 0.5), BOARD, COMPARTMENT),
                             new_pose)
        new_act = jnp.where(c_insp & (out == OK) & coin(u[0], e), NONE, new_act)
        new_act = jnp.where(c_insp & (out == NOT_OK) & coin(u[0], e), SCREW, new_act)
        new_act = jnp.where((act == SCREW) & (pose == COMPARTMENT), INSPECT, new_act)
        new_act = jnp.where(b_insp & (out == OK), NONE, new_act)
        new_act = jnp.where(b_insp & (out == NOT_OK), REPLACE, new_act)
        new_act = jnp.where((act == REPLACE) & (pose == BOARD), INSPECT, new_act)
        new_act = jnp.where(complete, DONE, new_act)
        new_pose = jnp.where(complete, pose, new_pose)

        # Stage (ii): outcome of the new activity.
        present = s[PRESENT0:PRESENT0 + NUM_TOOLS] == 1
        n_out = jnp.int32(OUT_NONE)
        ok = s[OK0:OK0 + 2]
        insp = s[INSP0:INSP0 + 2]
        in_c = (new_act == INSPECT) & (new_pose == COMPARTMENT)
        insp = insp.at[1].set(jnp.where(in_c, 1, insp[1]))
        n_out = jnp.where(in_c, jnp.where(ok1, OK, NOT_OK), n_out)
        sc = (new_act == SCREW) & (new_pose == COMPARTMENT)
        screw_ok = sc & present[0] & coin(u[1], e)
        n_out = jnp.where(screw_ok, OK, n_out)
        ok = ok.at[1].set(jnp.where(screw_ok, 1, ok[1]))
        n_out = jnp.where(sc & ~present[0], FAIL, n_out)
        in_b = (new_act == INSPECT) & (new_pose == BOARD)
        insp = insp.at[0].set(jnp.where(in_b & present[1], 1, insp[0]))
        n_out = jnp.where(in_b, jnp.where(present[1], jnp.where(ok0, OK, NOT_OK), FAIL), n_out)
        rp = (new_act == REPLACE) & (new_pose == BOARD)
        n_out = jnp.where(rp, jnp.where(present[2], OK, FAIL), n_out)
        ok = ok.at[0].set(jnp.where(rp & present[2], 1, ok[0]))

        # Stage (iii): sticky "needed" flag for the tool the new activity requires.
        req = jnp.where(new_act == SCREW, 0,
                        jnp.where(in_b, 1, jnp.where(new_act == REPLACE, 2, -1)))
        needed = s[NEEDED0:NEEDED0 + NUM_TOOLS]
        newly = (jnp.arange(NUM_TOOLS) == req) & ~present
        needed = jnp.where(newly, 1, needed)

        s = s.at[ACT].set(new_act).at[POSE].set(new_pose).at[OUT].set(n_out)
        s = s.at[OK0:OK0 + 2].set(ok).at[INSP0:INSP0 + 2].set(insp)
        s = s.at[NEEDED0:NEEDED0 + NUM_TOOLS].set(needed)
        return s, complete

    def _missing(self, s):
        needed = s[NEEDED0:NEEDED0 + NUM_TOOLS] == 1
        present = s[PRESENT0:PRESENT0 + NUM_TOOLS] == 1
        return jnp.sum(needed & ~present).astype(jnp.float32)

    def _perceive(self, key, s, params):
        fields = noisy_field_obs(key, s[ACT:OUT + 1], (5, 2, 4), params["accuracy"])
        return obs_index(fields[0], fields[1], fields[2]), fields[2]

    def step(self, key, state, action, params):
        k_tick, k_obs = jax.random.split(key)
        u = jax.random.uniform(k_tick, (MAX_TRAVEL + 1, 2))
        action = jnp.asarray(action, jnp.int32)
        is_bring = action > PERCEIVE
        j = jnp.clip(action - 1, 0, NUM_TOOLS - 1)
        cost = jnp.asarray(FETCH_COST, jnp.int32)[j]

        # Perceive: the reading is of the pre-tick worker state.
        z_perc, out_perc = self._perceive(k_obs, state, params)
        r = jnp.where(is_bring, 0.0, -0.5 - 2.0 * (out_perc == FAIL))

        # Bring: travel ticks (terminal flags ignored), penalty after each.
        # A loop, not an unrolled block: this step is inlined in many places (tree,
        # rollouts, PGS look-ahead, local moves) and unrolling multiplies compile time.
        def travel(t, c):
            s, r = c
            ticked, _ = self.worker_tick(u[t], s, params)
            on = is_bring & (t < cost)
            s = jnp.where(on, ticked, s)
            return s, r - jnp.where(on, 2.0 * self._missing(s), 0.0)

        s, r = jax.lax.fori_loop(0, MAX_TRAVEL, travel, (state, r))
        was_present = s[PRESENT0 + j] == 1
        needed_j = s[NEEDED0 + j] == 1
        deliver = jnp.where(was_present, -10.0, jnp.where(needed_j, 5.0, -10.0))
        r = r + jnp.where(is_bring, deliver, 0.0)
        s = jnp.where(is_bring, s.at[PRESENT0 + j].set(1), s)

        # Regular tick: decides termination; no missing-tool penalty.
        s, done = self.worker_tick(u[MAX_TRAVEL], s, params)
        r = r + jnp.where(done, 10.0, 0.0)
        z = jnp.where(is_bring, BRING_OBS, z_perc).astype(jnp.int32)
        return s, z, r.astype(jnp.float32), done

    def local_move(self, key, prev_state, action, obs, params):
        """DOMAINS.md A8: step, flip one element's ok, one extra tick, validate."""
        k_step, k_el, k_tick, k_obs = jax.random.split(key, 4)
        s, _, _, _ = self.step(k_step, prev_state, action, params)
        e = jax.random.randint(k_el, (), 0, 2)
        s = s.at[OK0 + e].set(1 - s[OK0 + e])
        s, _ = self.worker_tick(jax.random.uniform(k_tick, (2,)), s, params)
        z, _ = self._perceive(k_obs, s, params)
        accepted = jnp.where(action == PERCEIVE, z == obs, True)
        return s, accepted

    def worker_activity(self, state):
        return state[ACT]

    # ---- relevance (DOMAINS.md A7) ---------------------------------------------------
    def pgs(self, state, params):
        needed = state[NEEDED0:NEEDED0 + NUM_TOOLS] == 1
        present = state[PRESENT0:PRESENT0 + NUM_TOOLS] == 1
        pts = (jnp.sum(needed & present) - jnp.sum(needed & ~present)
               - jnp.sum(~needed & present))
        return pts.astype(jnp.float32)

    def pgs_delta(self, state, action, next_state, params):
        j = jnp.clip(action - 1, 0, NUM_TOOLS - 1)
        good = (next_state[NEEDED0 + j] == 1) & (state[PRESENT0 + j] == 0)
        return jnp.where(action == PERCEIVE, 0.0, jnp.where(good, 1.0, -1.0)).astype(
            jnp.float32)

    def pgs_candidates(self, state, params):
        active = state[ACTIVE0:ACTIVE0 + NUM_TOOLS] == 1
        return jnp.concatenate([jnp.ones((1,), bool), active])

    def apply_features(self, state, feature_on):
        return state.at[ACTIVE0:ACTIVE0 + NUM_TOOLS].set(feature_on.astype(jnp.int32))
