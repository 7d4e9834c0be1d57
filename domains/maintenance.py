"""Maintenance domain, exactly as DOMAINS.md Part A (quirks included).

State (int32[25]): [act, pose, out, ok0, ok1, insp0, insp1, present0..5, needed0..5,
active0..5]. The dead P(needed) variables are dropped (DOMAINS.md A6: nothing reads them).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from airec_jax.domain import Domain, coin, noisy_fields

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

    # The hot path works on unpacked fields and packs once per step: per-field
    # ``.at[].set`` on the packed vector made a tick ~3x slower under vmap.
    @staticmethod
    def unpack(s):
        return dict(act=s[ACT], pose=s[POSE], out=s[OUT], ok0=s[OK0], ok1=s[OK0 + 1],
                    insp0=s[INSP0], insp1=s[INSP0 + 1],
                    present=s[PRESENT0:PRESENT0 + NUM_TOOLS],
                    needed=s[NEEDED0:NEEDED0 + NUM_TOOLS],
                    active=s[ACTIVE0:ACTIVE0 + NUM_TOOLS])

    @staticmethod
    def pack(f):
        head = jnp.stack([f["act"], f["pose"], f["out"], f["ok0"], f["ok1"], f["insp0"],
                          f["insp1"]]).astype(jnp.int32)
        return jnp.concatenate([head, f["present"], f["needed"], f["active"]]).astype(jnp.int32)

    def worker_tick(self, u, s, params):
        """One worker tick on a packed state (see ``_tick``). Returns (state', terminal)."""
        f, done = self._tick(u, self.unpack(s), params)
        return self.pack(f), done

    def _tick(self, u, f, params):
        """One worker tick (DOMAINS.md A2): transition, outcome, needed bookkeeping.

        u: float32[2] uniforms; f: unpacked fields. Returns (fields', terminal)."""
        e = params["expertise"]
        act, pose, out = f["act"], f["pose"], f["out"]
        ok0, ok1 = f["ok0"] == 1, f["ok1"] == 1
        complete = ok0 & (f["insp0"] == 1) & ok1 & (f["insp1"] == 1)

        # Stage (i): transition, tested on the state before it.
        c_insp = (act == INSPECT) & (pose == COMPARTMENT)
        b_insp = (act == INSPECT) & (pose == BOARD)
        new_act = jnp.where(act == NONE, INSPECT, act)
        new_pose = jnp.where(act == NONE, jnp.where(coin(u[0], 0.5), BOARD, COMPARTMENT),
                             pose)
        new_act = jnp.where(c_insp & (out == OK) & coin(u[0], e), NONE, new_act)
        new_act = jnp.where(c_insp & (out == NOT_OK) & coin(u[0], e), SCREW, new_act)
        new_act = jnp.where((act == SCREW) & (pose == COMPARTMENT), INSPECT, new_act)
        new_act = jnp.where(b_insp & (out == OK), NONE, new_act)
        new_act = jnp.where(b_insp & (out == NOT_OK), REPLACE, new_act)
        new_act = jnp.where((act == REPLACE) & (pose == BOARD), INSPECT, new_act)
        new_act = jnp.where(complete, DONE, new_act)
        new_pose = jnp.where(complete, pose, new_pose)

        # Stage (ii): outcome of the new activity.
        present = f["present"] == 1
        in_c = (new_act == INSPECT) & (new_pose == COMPARTMENT)
        sc = (new_act == SCREW) & (new_pose == COMPARTMENT)
        screw_ok = sc & present[0] & coin(u[1], e)
        in_b = (new_act == INSPECT) & (new_pose == BOARD)
        rp = (new_act == REPLACE) & (new_pose == BOARD)
        n_out = jnp.int32(OUT_NONE)
        n_out = jnp.where(in_c, jnp.where(ok1, OK, NOT_OK), n_out)
        n_out = jnp.where(screw_ok, OK, n_out)
        n_out = jnp.where(sc & ~present[0], FAIL, n_out)
        n_out = jnp.where(in_b, jnp.where(present[1], jnp.where(ok0, OK, NOT_OK), FAIL), n_out)
        n_out = jnp.where(rp, jnp.where(present[2], OK, FAIL), n_out)

        # Stage (iii): sticky "needed" flag for the tool the new activity requires.
        req = jnp.where(new_act == SCREW, 0,
                        jnp.where(in_b, 1, jnp.where(new_act == REPLACE, 2, -1)))
        newly = (jnp.arange(NUM_TOOLS) == req) & ~present
        return dict(
            act=new_act, pose=new_pose, out=n_out,
            ok0=jnp.where(rp & present[2], 1, f["ok0"]),
            ok1=jnp.where(screw_ok, 1, f["ok1"]),
            insp0=jnp.where(in_b & present[1], 1, f["insp0"]),
            insp1=jnp.where(in_c, 1, f["insp1"]),
            present=f["present"], needed=jnp.where(newly, 1, f["needed"]),
            active=f["active"]), complete

    @staticmethod
    def _missing(f):
        return jnp.sum((f["needed"] == 1) & (f["present"] == 0)).astype(jnp.float32)

    def _perceive(self, u3, f, params):
        """Noisy reading of the triple from 3 uniforms: (obs index, perceived outcome)."""
        fields = noisy_fields(u3, jnp.stack([f["act"], f["pose"], f["out"]]), (5, 2, 4),
                               params["accuracy"])
        return obs_index(fields[0], fields[1], fields[2]), fields[2]

    STEP_UNIFORMS = 2 * (MAX_TRAVEL + 1) + 3

    def step(self, key, state, action, params):
        u = jax.random.uniform(key, (self.STEP_UNIFORMS,))
        f, z, r, done = self._step(u, self.unpack(state), action, params)
        return self.pack(f), z, r, done

    def _step(self, u, f0, action, params):
        action = jnp.asarray(action, jnp.int32)
        is_bring = action > PERCEIVE
        j = jnp.clip(action - 1, 0, NUM_TOOLS - 1)
        cost = jnp.asarray(FETCH_COST, jnp.int32)[j]
        u_ticks = u[:2 * (MAX_TRAVEL + 1)].reshape(MAX_TRAVEL + 1, 2)

        # Perceive: the reading is of the pre-tick worker state.
        z_perc, out_perc = self._perceive(u[2 * (MAX_TRAVEL + 1):], f0, params)
        r = jnp.where(is_bring, 0.0, -0.5 - 2.0 * (out_perc == FAIL))

        # Bring: travel ticks (terminal flags ignored), penalty after each. A loop, not an
        # unrolled block: this step is inlined in many places (tree, rollouts, PGS
        # look-ahead, local moves) and unrolling multiplies compile time (to many
        # minutes). The carry is the packed state, one array: a dict carry costs a copy
        # per field and iteration, which made the loop as dear as the rest of a search step.
        def travel(t, c):
            s, r = c
            f = self.unpack(s)
            ticked, _ = self._tick(u_ticks[t], f, params)
            on = is_bring & (t < cost)
            f = jax.tree.map(lambda new, old: jnp.where(on, new, old), ticked, f)
            return self.pack(f), r - jnp.where(on, 2.0 * self._missing(f), 0.0)

        s, r = jax.lax.fori_loop(0, MAX_TRAVEL, travel, (self.pack(f0), r))
        f = self.unpack(s)
        onehot = jnp.arange(NUM_TOOLS) == j
        was_present = jnp.sum(jnp.where(onehot, f["present"], 0)) == 1
        needed_j = jnp.sum(jnp.where(onehot, f["needed"], 0)) == 1
        deliver = jnp.where(was_present, -10.0, jnp.where(needed_j, 5.0, -10.0))
        r = r + jnp.where(is_bring, deliver, 0.0)
        f = dict(f, present=jnp.where(is_bring & onehot, 1, f["present"]))

        # Regular tick: decides termination; no missing-tool penalty.
        f, done = self._tick(u_ticks[MAX_TRAVEL], f, params)
        r = r + jnp.where(done, 10.0, 0.0)
        z = jnp.where(is_bring, BRING_OBS, z_perc).astype(jnp.int32)
        return f, z, r.astype(jnp.float32), done

    def local_move(self, key, prev_state, action, obs, params):
        """DOMAINS.md A8: step, flip one element's ok, one extra tick, validate."""
        u = jax.random.uniform(key, (self.STEP_UNIFORMS + 6,))
        f, _, _, _ = self._step(u[:self.STEP_UNIFORMS], self.unpack(prev_state), action,
                                params)
        v = u[self.STEP_UNIFORMS:]
        board = coin(v[0], 0.5)
        f = dict(f, ok0=jnp.where(board, 1 - f["ok0"], f["ok0"]),
                 ok1=jnp.where(board, f["ok1"], 1 - f["ok1"]))
        f, _ = self._tick(v[1:3], f, params)
        z, _ = self._perceive(v[3:6], f, params)
        accepted = jnp.where(action == PERCEIVE, z == obs, True)
        return self.pack(f), accepted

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

    def pgs_lookahead(self, key, state, params):
        """PGS look-ahead scores v_a = p(s) + delta(s, a, s'_a), float32[A], with the same
        distribution as stepping a copy per action (DOMAINS.md A7), but cheaper:
        perceive scores delta = 0; bringing a present tool, or a tool that can never be
        needed (hammer, drill, pliers), scores -1 without simulation; for the useful
        tools only the travel ticks can make them needed (the tool is present from the
        delivery on), so each gets its own independent simulation of those ticks."""
        f = self.unpack(state)
        u = jax.random.uniform(key, (3, MAX_TRAVEL, 2))
        useful = jnp.arange(3)
        cost = jnp.asarray(FETCH_COST, jnp.int32)[:3]

        def becomes_needed(j, uj, c):
            def travel(t, s):          # packed carry, as in _step
                ticked, _ = self._tick(uj[t], self.unpack(s), params)
                return jnp.where(t < c, self.pack(ticked), s)
            g = self.unpack(jax.lax.fori_loop(0, MAX_TRAVEL, travel, state))
            return jnp.sum(jnp.where(jnp.arange(NUM_TOOLS) == j, g["needed"], 0)) == 1

        needed_after = jax.vmap(becomes_needed)(useful, u, cost)
        absent = f["present"][:3] == 0
        delta_useful = jnp.where(needed_after & absent, 1.0, -1.0)
        delta = jnp.concatenate([jnp.zeros((1,)), delta_useful, -jnp.ones((3,))])
        return self.pgs(state, params) + delta.astype(jnp.float32)

    def pgs_candidates(self, state, params):
        active = state[ACTIVE0:ACTIVE0 + NUM_TOOLS] == 1
        return jnp.concatenate([jnp.ones((1,), bool), active])

    def apply_features(self, state, feature_on):
        return state.at[ACTIVE0:ACTIVE0 + NUM_TOOLS].set(feature_on.astype(jnp.int32))
