"""Golden traces: scripted flawless episodes of Maintenance and Assembly, followed robot
step by robot step against states written out by hand from the rules
(docs/models.md#maintenance-worker-policy to #maintenance-termination,
docs/models.md#assembly-worker-policy to #assembly-termination), so a rule change that
leaves the episode's return unchanged (a swap of two parts in a truck's order, a tool's
bookkeeping) still fails (issue #11 item 6).

Perception accuracy 1.0 makes every perceive exact, so the observations are pinned too.
"""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from domains import assembly as asm
from domains import maintenance as mt

GAMMA = 0.95


@functools.lru_cache(maxsize=None)
def _step(domain):
    return jax.jit(domain.step)


def play(domain, params, state, actions, seed):
    """The scripted actions from ``state``; per step (obs, reward, done, state after)."""
    out = []
    for t, a in enumerate(actions):
        state, z, r, d = _step(domain)(jax.random.fold_in(jax.random.PRNGKey(seed), t),
                                       state, jnp.int32(a), params)
        out.append((int(z), float(r), bool(d), state))
    return out


# ---- Maintenance ------------------------------------------------------------------------
# Both elements broken (ok = (0, 0)), expertise 1.0 (every expertise coin succeeds) and
# accuracy 1.0: the only random draws left are the poses of NONE -> INSPECT ticks, at
# steps 0 and 6. The trace below is for the draws BOARD then COMPARTMENT; the robot brings
# each tool in the step after the worker failed for lack of it (a tool is "needed" only
# after a failure, docs/models.md#maintenance-differences-and-quirks, so that is the
# earliest it pays +5).
M = mt.Maintenance()
M_PARAMS = M.make_params(expertise=1.0, accuracy=1.0)
I, S, R, D, N0 = mt.INSPECT, mt.SCREW, mt.REPLACE, mt.DONE, mt.NONE
B, C = mt.BOARD, mt.COMPARTMENT
NOK, OK, ON, F = mt.NOT_OK, mt.OK, mt.OUT_NONE, mt.FAIL
M_ACTIONS = [0, 2, 0, 3, 0, 0, 0, 0, 1, 0]
M_TRACE = [
    # obs = 8 act + 4 pose + out of the pre-tick triple (2 after a bring);
    # (obs, r, act, pose, out, ok0, ok1, insp0, insp1, present[0:3], needed[0:3], done)
    # 0 perceive <NONE,BOARD,NONE> = 2; NONE -> INSPECT at BOARD (drawn), no multimeter:
    #   FAIL, needed[multimeter].
    (2, -0.5, I, B, F, 0, 0, 0, 0, (0, 0, 0), (0, 1, 0), False),
    # 1 bring multimeter: 5 travel ticks INSPECT/FAIL, each -2 for the missing multimeter
    #   (-10), delivered while needed +5; the regular tick inspects the board: NOT_OK.
    (2, -5.0, I, B, NOK, 0, 0, 1, 0, (0, 1, 0), (0, 1, 0), False),
    # 2 perceive <INSPECT,BOARD,NOT_OK> = 8; -> REPLACE, no part: FAIL, needed[part].
    (8, -0.5, R, B, F, 0, 0, 1, 0, (0, 1, 0), (0, 1, 1), False),
    # 3 bring part: travel REPLACE->INSPECT(NOT_OK)->REPLACE(FAIL)->INSPECT->REPLACE->
    #   INSPECT, -2 each for the part (-10), +5; regular tick REPLACE with the part: OK,
    #   ok0 := 1.
    (2, -5.0, R, B, OK, 1, 0, 1, 0, (0, 1, 1), (0, 1, 1), False),
    # 4 perceive <REPLACE,BOARD,OK> = 25; -> INSPECT, the board is OK now.
    (25, -0.5, I, B, OK, 1, 0, 1, 0, (0, 1, 1), (0, 1, 1), False),
    # 5 perceive <INSPECT,BOARD,OK> = 9; not complete (ok1 = 0): -> NONE, out NONE.
    (9, -0.5, N0, B, ON, 1, 0, 1, 0, (0, 1, 1), (0, 1, 1), False),
    # 6 perceive <NONE,BOARD,NONE> = 2; -> INSPECT at COMPARTMENT (drawn): visual, always
    #   correct: NOT_OK, insp1 := 1.
    (2, -0.5, I, C, NOK, 1, 0, 1, 1, (0, 1, 1), (0, 1, 1), False),
    # 7 perceive <INSPECT,COMPARTMENT,NOT_OK> = 12; -> SCREW (expertise 1), no
    #   screwdriver: FAIL, needed[screwdriver].
    (12, -0.5, S, C, F, 1, 0, 1, 1, (0, 1, 1), (1, 1, 1), False),
    # 8 bring screwdriver: travel SCREW->INSPECT->SCREW->INSPECT->SCREW->INSPECT, -2 each
    #   (-10), +5; regular tick SCREW with the screwdriver: OK, ok1 := 1.
    (2, -5.0, S, C, OK, 1, 1, 1, 1, (1, 1, 1), (1, 1, 1), False),
    # 9 perceive <SCREW,COMPARTMENT,OK> = 21; both elements OK and inspected (insp1 from
    #   step 6): DONE, terminal, +10: -0.5 + 10.
    (21, 9.5, D, C, ON, 1, 1, 1, 1, (1, 1, 1), (1, 1, 1), True),
]


def _maintenance_start():
    s = M.init_state(jax.random.PRNGKey(0), M_PARAMS)
    return s.at[mt.OK0].set(0).at[mt.OK0 + 1].set(0)


def test_maintenance_flawless_episode_golden_trace():
    # Find a key whose two pose draws are BOARD then COMPARTMENT (half of all keys draw
    # BOARD first, half of those COMPARTMENT next); given them the rules fix the rest.
    for seed in range(64):
        steps = play(M, M_PARAMS, _maintenance_start(), M_ACTIONS, seed)
        if int(steps[0][3][mt.POSE]) == B and int(steps[6][3][mt.POSE]) == C:
            break
    else:
        pytest.fail("no key in 64 drew the poses BOARD then COMPARTMENT")
    for t, ((z, r, d, s), want) in enumerate(zip(steps, M_TRACE)):
        f = M.unpack(s)
        got = (z, r, int(f["act"]), int(f["pose"]), int(f["out"]), int(f["ok0"]),
               int(f["ok1"]), int(f["insp0"]), int(f["insp1"]),
               tuple(np.asarray(f["present"][:3]).tolist()),
               tuple(np.asarray(f["needed"][:3]).tolist()), d)
        assert got == want, f"step {t}: got {got}, want {want}"
        # Tools 3-5 are never brought and can never be needed
        # (docs/models.md#maintenance-differences-and-quirks).
        assert np.asarray(f["present"][3:]).tolist() == [0, 0, 0]
        assert np.asarray(f["needed"][3:]).tolist() == [0, 0, 0]
    ret = sum(GAMMA ** t * x[1] for t, x in enumerate(M_TRACE))
    # -0.5 - 5 g - 0.5 g^2 - 5 g^3 - 0.5 (g^4 + g^5 + g^6 + g^7) - 5 g^8 + 9.5 g^9
    assert abs(ret - (-8.828716)) < 1e-5


# ---- Assembly ---------------------------------------------------------------------------
# The worker is deterministic (docs/models.md#assembly-worker-policy). Flawless script
# (docs/models.md#assembly-rewards): perceive everywhere, bring glue type[0] at step 10
# and type[1] at step 22, restock the cabin (container 2) at step 16.
# Step t holds tick t + 1. Truck 0 takes containers 0, 1, 2, 5, 6 (pose 3 + k), truck 1
# takes 0, 1, 2, 3, 4. Stock starts (2, 2, 1, 1, 1, 1, 1).
A = asm.Assembly(asm.MODEL_LAYOUT)
A_PARAMS = A.make_params(accuracy=1.0)
NONE_, WAIT_, ASM_, GLUE_ = asm.NONE, asm.WAIT, asm.ASSEMBLE, asm.GLUE


def assembly_trace(t0, t1):
    """Per step: (action, obs, r, act, pose, cur, glue, asm, done, stock, eflag0, end).
    Perceive obs = 20 act + 2 pose + out of the pre-tick triple; glue/restock obs = 1.
    Every outcome is OK (nothing fails in a flawless episode), needed stays 0."""
    g0, g1 = 1 + t0, 1 + t1          # glue poses
    return [
        # tick 1: NONE -> ASSEMBLE truck 0 part 0 (front chassis, pose 3): stock0 2 -> 1
        (0, 1, -0.5, ASM_, 3, 0, -1, (1, 0), (0, 0), (1, 2, 1, 1, 1, 1, 1), 0, False),
        (0, 47, -0.5, NONE_, 3, 0, -1, (1, 0), (0, 0), (1, 2, 1, 1, 1, 1, 1), 0, False),
        # tick 3: part 1 (rear chassis, pose 4): stock1 2 -> 1
        (0, 7, -0.5, ASM_, 4, 0, -1, (2, 0), (0, 0), (1, 1, 1, 1, 1, 1, 1), 0, False),
        (0, 49, -0.5, NONE_, 4, 0, -1, (2, 0), (0, 0), (1, 1, 1, 1, 1, 1, 1), 0, False),
        # tick 5: part 2 (cabin, pose 5): stock2 1 -> 0; an empty container sets the
        # defective flag of container 0 (docs/models.md#assembly-differences-and-quirks),
        # for good (container 0 is never restocked).
        (0, 9, -0.5, ASM_, 5, 0, -1, (3, 0), (0, 0), (1, 1, 0, 1, 1, 1, 1), 1, False),
        (0, 51, -0.5, NONE_, 5, 0, -1, (3, 0), (0, 0), (1, 1, 0, 1, 1, 1, 1), 1, False),
        # tick 7: part 3 (yellow trailer, container 5, pose 8)
        (0, 11, -0.5, ASM_, 8, 0, -1, (4, 0), (0, 0), (1, 1, 0, 1, 1, 0, 1), 1, False),
        (0, 57, -0.5, NONE_, 8, 0, -1, (4, 0), (0, 0), (1, 1, 0, 1, 1, 0, 1), 1, False),
        # tick 9: part 4 (yellow lid, container 6, pose 9)
        (0, 17, -0.5, ASM_, 9, 0, -1, (5, 0), (0, 0), (1, 1, 0, 1, 1, 0, 0), 1, False),
        (0, 59, -0.5, NONE_, 9, 0, -1, (5, 0), (0, 0), (1, 1, 0, 1, 1, 0, 0), 1, False),
        # tick 11 (step 10, bring glue type[0] before it, -2): GLUE at pose 1 + type[0]
        # with the right glue: OK, +5, glue consumed, truck 0 done.
        (9 + t0, 1, 3.0, GLUE_, g0, 0, -1, (5, 0), (1, 0), (1, 1, 0, 1, 1, 0, 0), 1, False),
        # tick 12: GLUE/OK -> NONE, pose 0, truck 0 done so cur := 1.
        (0, 61 + 2 * g0, -0.5, NONE_, 0, 1, -1, (5, 0), (1, 0), (1, 1, 0, 1, 1, 0, 0), 1,
         False),
        # tick 13: truck 1 part 0 (pose 3): stock0 1 -> 0
        (0, 1, -0.5, ASM_, 3, 1, -1, (5, 1), (1, 0), (0, 1, 0, 1, 1, 0, 0), 1, False),
        (0, 47, -0.5, NONE_, 3, 1, -1, (5, 1), (1, 0), (0, 1, 0, 1, 1, 0, 0), 1, False),
        # tick 15: part 1 (pose 4): stock1 1 -> 0
        (0, 7, -0.5, ASM_, 4, 1, -1, (5, 2), (1, 0), (0, 0, 0, 1, 1, 0, 0), 1, False),
        (0, 49, -0.5, NONE_, 4, 1, -1, (5, 2), (1, 0), (0, 0, 0, 1, 1, 0, 0), 1, False),
        # tick 17 (step 16, restock the cabin first: 0 + 5, -2): part 2 (pose 5): 5 -> 4
        (13, 1, -2.0, ASM_, 5, 1, -1, (5, 3), (1, 0), (0, 0, 4, 1, 1, 0, 0), 1, False),
        (0, 51, -0.5, NONE_, 5, 1, -1, (5, 3), (1, 0), (0, 0, 4, 1, 1, 0, 0), 1, False),
        # tick 19: part 3 (blue trailer, container 3, pose 6)
        (0, 11, -0.5, ASM_, 6, 1, -1, (5, 4), (1, 0), (0, 0, 4, 0, 1, 0, 0), 1, False),
        (0, 53, -0.5, NONE_, 6, 1, -1, (5, 4), (1, 0), (0, 0, 4, 0, 1, 0, 0), 1, False),
        # tick 21: part 4 (blue lid, container 4, pose 7)
        (0, 13, -0.5, ASM_, 7, 1, -1, (5, 5), (1, 0), (0, 0, 4, 0, 0, 0, 0), 1, False),
        (0, 55, -0.5, NONE_, 7, 1, -1, (5, 5), (1, 0), (0, 0, 4, 0, 0, 0, 0), 1, False),
        # tick 23 (step 22, bring glue type[1], -2): GLUE OK +5, truck 1 done.
        (9 + t1, 1, 3.0, GLUE_, 1 + t1, 1, -1, (5, 5), (1, 1), (0, 0, 4, 0, 0, 0, 0), 1,
         False),
        # tick 24: both trucks done: NONE, pose 0, terminal (no bonus,
        # docs/models.md#assembly-termination).
        (0, 61 + 2 * g1, -0.5, NONE_, 0, 1, -1, (5, 5), (1, 1), (0, 0, 4, 0, 0, 0, 0), 1,
         True),
    ]


@pytest.mark.parametrize("types", [(0, 1), (1, 0)])
def test_assembly_flawless_episode_golden_trace(types):
    trace = assembly_trace(*types)
    steps = play(A, A_PARAMS, A.initial_state(jnp.asarray(types, jnp.int32)),
                 [row[0] for row in trace], seed=5)
    for t, ((z, r, d, s), want) in enumerate(zip(steps, trace)):
        f = jax.tree.map(np.asarray, A.unpack(s))
        got = (want[0], z, r, int(f["act"]), int(f["pose"]), int(f["cur"]),
               int(f["glue"]), tuple(f["asm"].tolist()), tuple(f["done"].tolist()),
               tuple(f["stock"].tolist()), int(f["eflag"][0]), d)
        assert got == want, f"step {t}: got {got}, want {want}"
        assert int(f["out"]) == asm.OK
        assert f["needed"].tolist() == [0] * 7 and f["eflag"][1:].tolist() == [0] * 6
        assert f["type"].tolist() == list(types) and f["d"].tolist() == [0, 0]
    rewards = [row[2] for row in trace]
    assert sum(rewards) == -6.5                   # docs/models.md#assembly-rewards
    assert abs(sum(GAMMA ** t * x for t, x in enumerate(rewards)) - (-4.5124)) < 1e-4
