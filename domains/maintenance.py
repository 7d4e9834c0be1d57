"""Maintenance domain, exactly as docs/models.md#maintenance (quirks included).

State (int32[25]): [act, pose, out, ok0, ok1, insp0, insp1, present0..5, needed0..5,
active0..5]. The dead P(needed) variables are dropped (nothing reads them;
docs/models.md#maintenance-differences-and-quirks).
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.model.domain import Domain, coin, noisy_fields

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
BRING_OBS = 2    # every bring returns index 2 = <NONE, BOARD, NONE>
                 # (docs/models.md#maintenance-observations)

EXPERTISE = {"low": 0.5, "medium": 0.75, "high": 0.9}


def obs_index(act, pose, out):
    return 8 * act + 4 * pose + out


# ---- the compact state and the tick as a table (see Maintenance._step) ----------------
# Inside a step the state is one int32 of bit fields. A tick reads the 10 head bits and
# present[0..2] (bits 0..12, adjacent on purpose) and three coins, so it is one lookup in a
# 2^16-entry table of the rules' results; the needed bookkeeping and the missing-tool
# penalty are a few shifts and masks. XLA fuses a tick into one or two kernels, against
# about 60 ops for the rules as written (a kernel each, when not fused, on a CPU).
_HEAD = (("act", 0, 3), ("pose", 3, 1), ("out", 4, 2), ("ok0", 6, 1), ("ok1", 7, 1),
         ("insp0", 8, 1), ("insp1", 9, 1))       # (field, first bit, bits)
HEAD_BITS = 10
# present, needed: 6 bits each; the penalty counter, 5 bits, holds the missing-tool
# count summed over a step's travel ticks: at most 5 ticks * 6 tools = 30.
PRESENT_SHIFT, NEEDED_SHIFT, PENALTY_SHIFT = 10, 16, 22
TICK_INDEX_BITS = HEAD_BITS + 3                           # head + present[0..2]


def _bits(x, shift, width):
    return jnp.right_shift(x, shift) & ((1 << width) - 1)


def _mask(flags):
    """int32[6] 0/1 flags -> a 6-bit mask."""
    return jnp.sum(jnp.left_shift(flags, jnp.arange(NUM_TOOLS)))


def _flags(mask):
    """A 6-bit mask -> int32[6] 0/1 flags."""
    return (jnp.right_shift(mask, jnp.arange(NUM_TOOLS)) & 1).astype(jnp.int32)


def compact(f):
    """Unpacked fields -> the compact state (penalty counter 0)."""
    c = _mask(f["present"]) << PRESENT_SHIFT | _mask(f["needed"]) << NEEDED_SHIFT
    for name, shift, _ in _HEAD:
        c = c | jnp.left_shift(f[name], shift)
    return c


def expand(c, active):
    """The compact state (and the untouched active flags) -> unpacked fields."""
    f = {name: _bits(c, shift, width) for name, shift, width in _HEAD}
    return dict(f, present=_flags(_bits(c, PRESENT_SHIFT, NUM_TOOLS)),
                needed=_flags(_bits(c, NEEDED_SHIFT, NUM_TOOLS)), active=active)


@functools.lru_cache(maxsize=None)
def tick_table():
    """int32[2^16]: entry ``(c & (2^13 - 1)) << 3 | coin bits`` holds the result of
    :meth:`Maintenance._tick_rules` on compact state c: the new head bits, req + 1 at bit
    10 (the tool the new activity requires, -1 none) and the terminal flag at bit 12.
    Built once, by running the rules themselves on every input, outside any trace
    (indices with an invalid act, 5..7, are never read). One compiled program, run
    outside the trace that asks for the table (an executable called with no traced
    arguments runs at once): built op by op under ``ensure_compile_time_eval`` it
    compiled some 35 eager kernels, about a second of every cold process."""
    if jax.config.jax_disable_jit:       # no ahead-of-time path then; op by op, as jit is off
        with jax.ensure_compile_time_eval():
            return np.asarray(_tick_codes(), np.int32)
    return np.asarray(jax.jit(_tick_codes).lower().compile()(), np.int32)


def _tick_codes():
    i = jnp.arange(1 << (TICK_INDEX_BITS + 3), dtype=jnp.int32)
    c, bits = jnp.right_shift(i, 3), i & 7
    f = jax.vmap(expand, in_axes=(0, None))(c, jnp.zeros((NUM_TOOLS,), jnp.int32))
    coins = (bits & 1 > 0, bits & 2 > 0, bits & 4 > 0)
    g, complete, req = jax.vmap(Maintenance._tick_rules)(coins, f)
    code = (req + 1) << HEAD_BITS | complete.astype(jnp.int32) << (HEAD_BITS + 2)
    for name, shift, _ in _HEAD:
        code = code | jnp.left_shift(g[name], shift)
    return code


def compact_tick(c, coins, penalise):
    """One worker tick of compact state c from its coin bits (int32 0..7), through the
    table. With ``penalise`` the missing-tool count after the tick is added to the
    penalty counter. Returns (c', terminal)."""
    code = jnp.asarray(tick_table())[(c & ((1 << TICK_INDEX_BITS) - 1)) << 3 | coins]
    req = _bits(code, HEAD_BITS, 2) - 1
    tool = jnp.maximum(req, 0)
    newly = (req >= 0) & (_bits(c, PRESENT_SHIFT + tool, 1) == 0)
    c = (c & ~((1 << HEAD_BITS) - 1)) | (code & ((1 << HEAD_BITS) - 1))
    c = jnp.where(newly, c | jnp.left_shift(1, NEEDED_SHIFT + tool), c)
    missing = jax.lax.population_count(
        _bits(c, NEEDED_SHIFT, NUM_TOOLS) & ~_bits(c, PRESENT_SHIFT, NUM_TOOLS))
    c = jnp.where(penalise, c + jnp.left_shift(missing, PENALTY_SHIFT), c)
    return c, _bits(code, HEAD_BITS + 2, 1) == 1


@dataclasses.dataclass(frozen=True, repr=False)
class Maintenance(Domain):
    name = "maintenance"
    num_actions, num_obs, state_size = 7, 40, STATE_SIZE
    reward_range = 30.0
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

    # Fields by name, for the readable rules and the perception; the step itself runs on
    # the compact int32 state (see compact_tick) and packs once at its end.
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

    @staticmethod
    def _coins(u, params):
        """The tick's three Bernoulli draws from its two uniforms, as bits of an int32:
        u[0] < 0.5 (the new pose), u[0] < e (the compartment inspection's conclusion),
        u[1] < e (the screw)."""
        e = params["expertise"]
        return (coin(u[0], 0.5).astype(jnp.int32) | coin(u[0], e).astype(jnp.int32) << 1
                | coin(u[1], e).astype(jnp.int32) << 2)

    def _tick(self, u, f, params):
        """One worker tick (docs/models.md#maintenance-worker-policy) on unpacked fields:
        the rules of :meth:`_tick_rules`, evaluated through their table
        (:func:`compact_tick`). u: float32[2] uniforms. Returns (fields', terminal)."""
        c, done = compact_tick(compact(f), self._coins(u, params), False)
        return expand(c, f["active"]), done

    @staticmethod
    def _tick_rules(coins, f):
        """One worker tick (docs/models.md#maintenance-worker-policy), as written in the
        model: transition, outcome, needed bookkeeping. coins: the three draws (u[0] < 0.5,
        u[0] < e, u[1] < e) as bools; f: unpacked fields. Returns (fields', terminal, req)
        with req the tool the new activity requires (-1: none). The planner runs it through
        its table (:func:`tick_table`); tests check the two agree."""
        c_half, c_e0, c_e1 = coins
        act, pose, out = f["act"], f["pose"], f["out"]
        ok0, ok1 = f["ok0"] == 1, f["ok1"] == 1
        complete = ok0 & (f["insp0"] == 1) & ok1 & (f["insp1"] == 1)

        # Stage (i): transition, tested on the state before it.
        c_insp = (act == INSPECT) & (pose == COMPARTMENT)
        b_insp = (act == INSPECT) & (pose == BOARD)
        new_act = jnp.where(act == NONE, INSPECT, act)
        new_pose = jnp.where(act == NONE, jnp.where(c_half, BOARD, COMPARTMENT), pose)
        new_act = jnp.where(c_insp & (out == OK) & c_e0, NONE, new_act)
        new_act = jnp.where(c_insp & (out == NOT_OK) & c_e0, SCREW, new_act)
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
        screw_ok = sc & present[0] & c_e1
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
            active=f["active"]), complete, req

    def _perceive(self, u3, f, params):
        """Noisy reading of the triple from 3 uniforms: (obs index, perceived outcome)."""
        fields = noisy_fields(u3, jnp.stack([f["act"], f["pose"], f["out"]]), (5, 2, 4),
                               params["accuracy"])
        return obs_index(fields[0], fields[1], fields[2]), fields[2]

    STEP_UNIFORMS = 2 * (MAX_TRAVEL + 1) + 3

    def step(self, key, state, action, params):
        u = jax.random.uniform(key, (self.STEP_UNIFORMS,))
        return self._step(u, state, action, params)

    def _step(self, u, state, action, params):
        """One step of a packed state from its uniforms u (float32[STEP_UNIFORMS]), on the
        compact state (see :func:`compact_tick`); unrolled, as the ticks are cheap."""
        action = jnp.asarray(action, jnp.int32)
        is_bring = action > PERCEIVE
        j = jnp.clip(action - 1, 0, NUM_TOOLS - 1)
        cost = jnp.asarray(FETCH_COST, jnp.int32)[j]
        u_ticks = u[:2 * (MAX_TRAVEL + 1)].reshape(MAX_TRAVEL + 1, 2)
        f0 = self.unpack(state)

        # Perceive: the reading is of the pre-tick worker state.
        z_perc, out_perc = self._perceive(u[2 * (MAX_TRAVEL + 1):], f0, params)
        r = jnp.where(is_bring, 0.0, -0.5 - 2.0 * (out_perc == FAIL))

        # Bring: travel ticks (terminal flags ignored), a missing-tool penalty after each
        # (counted in the compact state, so the chain stays one int32 per lane).
        c = compact(f0)
        for t in range(MAX_TRAVEL):
            c2, _ = compact_tick(c, self._coins(u_ticks[t], params), True)
            c = jnp.where(is_bring & (t < cost), c2, c)
        missing = _bits(c, PENALTY_SHIFT, 5).astype(jnp.float32)
        was_present = _bits(c, PRESENT_SHIFT + j, 1) == 1
        needed_j = _bits(c, NEEDED_SHIFT + j, 1) == 1
        deliver = jnp.where(was_present, -10.0, jnp.where(needed_j, 5.0, -10.0))
        r = r - 2.0 * missing + jnp.where(is_bring, deliver, 0.0)
        c = jnp.where(is_bring, c | jnp.left_shift(1, PRESENT_SHIFT + j), c)

        # Regular tick: decides termination; no missing-tool penalty.
        c, done = compact_tick(c, self._coins(u_ticks[MAX_TRAVEL], params), False)
        r = r + jnp.where(done, 10.0, 0.0)
        z = jnp.where(is_bring, BRING_OBS, z_perc).astype(jnp.int32)
        return self.pack(expand(c, f0["active"])), z, r.astype(jnp.float32), done

    def local_move(self, key, prev_state, action, obs, params):
        """Step, flip one element's ok, one extra tick, validate
        (docs/models.md#maintenance-local-move)."""
        u = jax.random.uniform(key, (self.STEP_UNIFORMS + 6,))
        s, _, _, _ = self._step(u[:self.STEP_UNIFORMS], prev_state, action, params)
        f = self.unpack(s)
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

    # ---- relevance (docs/models.md#maintenance-pgs, docs/models.md#maintenance-ire) --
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
        distribution as stepping a copy per action (docs/models.md#maintenance-pgs), but
        cheaper: perceive scores delta = 0; bringing a present tool, or a tool that can
        never be needed (hammer, drill, pliers), scores -1 without simulation; for the
        useful tools only the travel ticks can make them needed (the tool is present from
        the delivery on), so each gets its own independent simulation of those ticks."""
        f = self.unpack(state)
        u = jax.random.uniform(key, (3, MAX_TRAVEL, 2))
        useful = jnp.arange(3)
        cost = jnp.asarray(FETCH_COST, jnp.int32)[:3]

        c0 = compact(f)

        def becomes_needed(j, uj, cost_j):
            c = c0
            for t in range(MAX_TRAVEL):    # unrolled, as in _step
                c2, _ = compact_tick(c, self._coins(uj[t], params), False)
                c = jnp.where(t < cost_j, c2, c)
            return _bits(c, NEEDED_SHIFT + j, 1) == 1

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

    # ---- intention readout (airec_jax/model/intentions.py) ----------------------------------
    # "faulty": which elements are not OK now, (1 - ok0) + 2 (1 - ok1) (a repair moves it
    # towards "neither"). "tool": the tool the worker's current activity requires while it
    # is absent (what the worker lacks right now; the tick that enters such an activity is
    # the one that marks it needed, stage iii of docs/models.md#maintenance-worker-policy),
    # -1 when it lacks none.
    intention_variables = (("faulty", ("neither", "board", "compartment", "both")),
                           ("tool", ("screwdriver", "multimeter", "part")))
    intention_needs = ("tool",)

    def intentions(self, state):
        act, pose = state[ACT], state[POSE]
        faulty = (1 - state[OK0]) + 2 * (1 - state[OK0 + 1])
        req = jnp.where((act == SCREW) & (pose == COMPARTMENT), 0,
                        jnp.where((act == INSPECT) & (pose == BOARD), 1,
                                  jnp.where((act == REPLACE) & (pose == BOARD), 2, -1)))
        present = state[PRESENT0 + jnp.maximum(req, 0)] == 1
        tool = jnp.where((req >= 0) & ~present, req, -1)
        return jnp.stack([faulty, tool]).astype(jnp.int32)
