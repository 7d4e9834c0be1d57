"""Insect hotel golden trace: one scripted episode with fixed random draws, robot step by
robot step, against values written out by hand from the rules of the authors'
hotel_robot.cpp / hotel_worker.cpp as docs/hotel.md states them (worker policy, outcomes,
rewards, perception, knowledge updates, PGS points and incremental differences).

The draws are given directly: ``Hotel._step`` takes the step's uniforms u[0..9] (u0
robot coin, u1 robot index, u2 removal coin, u3 delay coin, u4 type-swap coin, u5..u9 the
worker's part draws; coin(u, p) is u < p, randint(u, n) = floor(u n)), so every branch
below is pinned, and a change to any rule (a reward, the order of the worker's checks,
the observation encoding, the bring rule) fails a row.
"""
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from domains import hotel as H

D = H.Hotel()
A = 0.85
P = D.make_params(accuracy=A, expertise=0.9, bring_success=1.0)
N, W, AS, RM = H.NONE, H.WAIT, H.ASSEMBLE, H.REMOVE
F, OK, DN = H.FAIL, H.OK, H.DONE
PERC, TYPE, CONT = H.PERCEIVE, H.INSPECT_TYPE, H.INSPECT_CONTAINERS
BRING = {name: H.BRING0 + k for k, name in enumerate(H.PART_NAMES)}

# Default draws: robot reading exact (0.5 < a), no removal (0.95 >= 0.9), no delay
# (0.9 >= 0.25), no type swap (0.5 >= 0.1), part draws index 2.
BASE = (0.5, 0.5, 0.95, 0.9, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5)


def u(**at):
    v = list(BASE)
    for k, x in at.items():
        v[int(k[1:])] = x
    return jnp.asarray(v, jnp.float32)


# Hotel type A (parts green 0, purple 1, orange 2, black 3); containers start with green
# and black only. Per step: (action, draws, obs, reward, done, act, obj, res, asm, stock,
# needed, de, dt, assumed, pgs after, pgs_delta).
TRACE = [
    # 0 perceive: nothing assembled, obs 0. NONE -> draw index 2 = orange, container
    #   empty: FAIL -2, orange needed. pgs -0.5 hotel -1 needed -0.5 type -2.5 containers.
    (PERC, u(), 0, -2.5, False, AS, 3, F, (0, 0, 0, 0, 0), (1, 0, 0, 1, 0),
     (0, 0, 1, 0, 0), (0, 0, 0, 0, 0), 0, 0, -4.5, 0.0),
    # 1 inspect containers: exact reading 10010 = 18; evidence -1 full, +1 empty, still
    #   uncertain at |d| = 1 (P = 0.85, H = 0.61 bit). ASSEMBLE/FAIL -> WAIT.
    (CONT, u(), 18, -0.5, False, W, 3, OK, (0, 0, 0, 0, 0), (1, 0, 0, 1, 0),
     (0, 0, 1, 0, 0), (-1, 1, 1, -1, 1), 0, 0, -4.5, 0.0),
    # 2 again: |d| = 2, every container certain (P = 0.97): +2.5. WAIT -> NONE.
    (CONT, u(), 18, -0.5, False, N, 3, OK, (0, 0, 0, 0, 0), (1, 0, 0, 1, 0),
     (0, 0, 1, 0, 0), (-2, 2, 2, -2, 2), 0, 0, -2.0, 2.5),
    # 3 perceive (obs 0; P(assembled) = 0.0302 now certain). NONE -> draw 0 = green, in
    #   stock: taken, +2.
    (PERC, u(u5=0.1), 0, 1.5, False, AS, 1, OK, (1, 0, 0, 0, 0), (0, 0, 0, 1, 0),
     (0, 0, 1, 0, 0), (-2, 2, 2, -2, 2), 0, 0, -2.0, 0.0),
    # 4 bring orange: reliable, empty, not on the hotel, not unique, needed: +2; its
    #   P(empty) becomes an exact 0 (uncertain), needed cleared (+1 in the delta, the
    #   -0.5 of the new uncertainty ignored). ASSEMBLE/OK -> NONE.
    (BRING["orange"], u(), 1, 2.0, False, N, 1, OK, (1, 0, 0, 0, 0), (0, 0, 1, 1, 0),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 2), 0, 0, -1.5, 1.0),
    # 5 bring yellow: reliable and empty but unique to B while the type is not known:
    #   -10. NONE -> draw 2 = orange, now in stock: +2.
    (BRING["yellow"], u(), 1, -8.0, False, AS, 3, OK, (1, 0, 1, 0, 0), (0, 0, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 0, 0, -2.0, 0.0),
    # 6 inspect type: no unique part on the hotel: obs 0, -1, no evidence.
    (TYPE, u(), 0, -1.0, False, N, 3, OK, (1, 0, 1, 0, 0), (0, 0, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 0, 0, -2.0, 0.0),
    # 7 perceive, inaccurate (u0 = 0.95): orange (index floor(5 * 0.5) = 2) flipped,
    #   10000 = 16. NONE -> idle (delay coin 0.1 < 0.25).
    (PERC, u(u0=0.95, u3=0.1), 16, -0.5, False, N, 0, OK, (1, 0, 1, 0, 0), (0, 0, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 0, 0, -2.0, 0.0),
    # 8 perceive 10100 = 20. NONE -> type swap (0.05 < 1 - 0.9): draw B's index 3 =
    #   yellow, in stock since step 5: the wrong part goes on, +2.
    (PERC, u(u4=0.05, u5=0.9), 20, 1.5, False, AS, 5, OK, (1, 0, 1, 0, 1), (0, 0, 0, 1, 0),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 0, 0, -2.0, 0.0),
    # 9 inspect type: only B's unique part is on, so the reading is informative; it
    #   reports the true type A (obs 1): d = 1, P(A) = 0.85, still uncertain.
    (TYPE, u(), 1, -0.5, False, N, 5, OK, (1, 0, 1, 0, 1), (0, 0, 0, 1, 0),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 1, 0, -2.0, 0.0),
    # 10 again: d = 2, certain: assumed latched, +0.5. NONE with a wrong part on and the
    #   removal coin (0.5 < 0.9): REMOVE yellow, back into its container, reward 0.
    (TYPE, u(u2=0.5), 1, -0.5, False, RM, 5, OK, (1, 0, 1, 0, 0), (0, 0, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 2, 0, -2, 0), 2, 1, -1.5, 0.5),
    # 11 bring purple: reliable, empty, unique to A, type known and P(A) > 0.5, not
    #   needed: -2. REMOVE -> NONE.
    (BRING["purple"], u(), 1, -2.0, False, N, 5, OK, (1, 0, 1, 0, 0), (0, 1, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -2.0, 0.0),
    # 12 perceive 20. NONE -> draws green (on), orange (on), purple: taken, +2.
    (PERC, u(u5=0.1, u6=0.6, u7=0.3), 20, 1.5, False, AS, 2, OK, (1, 1, 1, 0, 0),
     (0, 0, 0, 1, 1), (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -2.0, 0.0),
    # 13 perceive 11100 = 28. ASSEMBLE/OK -> NONE.
    (PERC, u(), 28, -0.5, False, N, 2, OK, (1, 1, 1, 0, 0), (0, 0, 0, 1, 1),
     (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -2.0, 0.0),
    # 14 perceive 28. NONE -> all five draws hit green (on): nothing found, NONE.
    (PERC, u(u5=0.1, u6=0.1, u7=0.1, u8=0.1, u9=0.1), 28, -0.5, False, N, 0, OK,
     (1, 1, 1, 0, 0), (0, 0, 0, 1, 1), (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -2.0, 0.0),
    # 15 perceive 28. NONE -> draw 3 = black, in stock: +2.
    (PERC, u(u5=0.9), 28, 1.5, False, AS, 4, OK, (1, 1, 1, 1, 0), (0, 0, 0, 0, 1),
     (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -2.0, 0.0),
    # 16 perceive 11110 = 30. All of A's parts on, none of the others: complete, NONE,
    #   DONE, +5 (not terminal yet). pgs +1 for the hotel; delta +1.5.
    (PERC, u(), 30, 4.5, False, N, 0, DN, (1, 1, 1, 1, 0), (0, 0, 0, 0, 1),
     (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -0.5, 1.5),
    # 17 perceive 30. The hotel was complete: terminal, and NONE/complete pays +5 and
    #   scores +1.5 again (docs/hotel.md#differences-and-quirks).
    (PERC, u(), 30, 4.5, True, N, 0, DN, (1, 1, 1, 1, 0), (0, 0, 0, 0, 1),
     (0, 0, 0, 0, 0), (-2, 0, 0, -2, 0), 2, 1, -0.5, 1.5),
]


@functools.lru_cache(maxsize=None)
def _fns():
    def one(u, s, a, p):
        f, z, r, d = D._step(u, D.unpack(s), a, p)
        s2 = D.pack(f)
        return s2, z, r, d, D.pgs(s2, p), D.pgs_delta(s, a, s2, p)
    return jax.jit(one)


def test_hotel_golden_trace():
    s = D.initial_state(0, jnp.asarray([1, 0, 0, 1, 0], jnp.int32))
    assert float(D.pgs(s, P)) == -3.5       # -0.5 hotel, -0.5 type, 5 x -0.5 containers
    for t, row in enumerate(TRACE):
        a, draws, want = row[0], row[1], row[2:]
        s, z, r, d, p, dl = _fns()(draws, s, jnp.int32(a), P)
        f = jax.tree.map(np.asarray, D.unpack(s))
        got = (int(z), float(r), bool(d), int(f["act"]), int(f["obj"]), int(f["res"]),
               tuple(f["asm"].tolist()), tuple(f["stock"].tolist()),
               tuple(f["needed"].tolist()), tuple(f["de"].tolist()), int(f["dt"]),
               int(f["assumed"]), round(float(p), 6), round(float(dl), 6))
        assert got == want, f"step {t} ({D.action_names[a]}): got {got}, want {want}"
        assert int(f["type"]) == 0 and int(f["complete"]) == (t >= 16)
    rewards = [row[3] for row in TRACE]
    assert sum(rewards) == 0.0
    ret = sum(0.99 ** t * x for t, x in enumerate(rewards))
    assert abs(ret - (-1.0680161)) < 1e-6


def test_hotel_golden_likelihoods():
    """The part-perception likelihoods after steps 0..8 of the trace: x a or x (1 - a)
    per reading, floored at 0.001. Perceives at steps 0 and 3 read nothing on the hotel,
    step 7 reads green only (orange misread), step 8 green and orange."""
    s = D.initial_state(0, jnp.asarray([1, 0, 0, 1, 0], jnp.int32))
    for a, draws, *_ in TRACE[:9]:
        s = _fns()(draws, s, jnp.int32(a), P)[0]
    f = D.unpack(s)
    b = 1.0 - A
    # purple, black, yellow: b^4 = 0.0005 < 0.001, floored at the fourth reading.
    want_la = [b * b * A * A, 0.001, b ** 3 * A, 0.001, 0.001]
    want_lna = [A * A * b * b, A ** 4, A ** 3 * b, A ** 4, A ** 4]
    np.testing.assert_allclose(np.asarray(f["la"], np.float64), want_la, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(f["lna"], np.float64), want_lna, rtol=1e-5)
    # green: two readings each way, P = 0.5, uncertain; the rest certain.
    assert np.asarray(H.assembled_uncertain(f["la"], f["lna"])).tolist() == [
        True, False, False, False, False]
