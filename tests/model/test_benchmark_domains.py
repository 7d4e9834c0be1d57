"""Tiger and RockSample: the protocol, the model's numbers, layouts and masks."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model.domain import check_domain
from domains.rocksample import (CHECK0, EAST, LAYOUTS, NORTH, OBS_BAD, OBS_GOOD,
                                OBS_NONE, SAMPLE, SOUTH, WEST, RockSample,
                                check_efficiency)
from domains.tiger import LISTEN, OPEN_LEFT, OPEN_RIGHT, Tiger

N_SAMPLES = 20000


def keys(n, seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


def st(*v):
    """A Tiger state [tiger], or a RockSample state [x, y, qualities...] with no evidence
    (all zero) after them."""
    if len(v) < 3:
        return jnp.asarray(v, jnp.int32)
    k = len(v) - 2
    return jnp.concatenate([jnp.asarray(v, jnp.int32), jnp.zeros((4 * k,), jnp.int32)])


def q_of(s, k=8):
    """The qualities of RockSample states (the slots after x, y)."""
    return s[..., 2:2 + k]


@pytest.fixture(scope="module")
def rs78():
    return RockSample(7, 8)


# ---- protocol --------------------------------------------------------------------------
@pytest.mark.parametrize("domain", [Tiger(), RockSample(7, 8), RockSample(11, 11)],
                         ids=repr)
def test_check_domain(domain):
    check_domain(domain)


def test_rocksample_hash_distinguishes_layouts():
    assert RockSample(7, 8) == RockSample(7, 8)
    assert RockSample(7, 8) != RockSample(11, 11)
    assert hash(RockSample(7, 8)) != hash(RockSample(11, 11))
    assert RockSample(11, 11).num_actions == 16 and RockSample(11, 11).state_size == 2 + 5 * 11


# ---- Tiger -----------------------------------------------------------------------------
@pytest.mark.parametrize("accuracy", [0.85, 0.6])
def test_tiger_listen_accuracy(accuracy):
    d = Tiger()
    p = d.make_params(accuracy=accuracy)
    init = jax.vmap(d.init_state, in_axes=(0, None))(keys(N_SAMPLES, 1), p)
    step = jax.jit(jax.vmap(d.step, in_axes=(0, 0, None, None)))
    s2, z, r, done = step(keys(N_SAMPLES, 2), init, jnp.int32(LISTEN), p)
    right = float(jnp.mean(z == init[:, 0]))
    assert abs(right - accuracy) < 0.015
    assert abs(float(jnp.mean(init[:, 0])) - 0.5) < 0.02     # uniform initial tiger
    assert bool(jnp.all(s2 == init)) and bool(jnp.all(r == -1.0)) and not bool(jnp.any(done))


def test_tiger_rewards_and_termination():
    d = Tiger()
    p = d.make_params()
    k = jax.random.PRNGKey(0)
    for tiger in (0, 1):
        s = st(tiger)
        safe, eaten = (OPEN_RIGHT, OPEN_LEFT) if tiger == 0 else (OPEN_LEFT, OPEN_RIGHT)
        _, z, r, done = d.step(k, s, jnp.int32(safe), p)
        assert float(r) == 10.0 and bool(done) and int(z) == 0
        _, z, r, done = d.step(k, s, jnp.int32(eaten), p)
        assert float(r) == -100.0 and bool(done) and int(z) == 0
        _, _, r, done = d.step(k, s, jnp.int32(LISTEN), p)
        assert float(r) == -1.0 and not bool(done)
    assert bool(jnp.all(d.legal_actions(st(0), p)))


def test_tiger_local_move_validates_listen():
    d = Tiger()
    p = d.make_params()
    n = 4000
    prev = jnp.zeros((n, 1), jnp.int32)
    lm = jax.jit(jax.vmap(d.local_move, in_axes=(0, 0, None, None, None)))
    s, acc = lm(keys(n, 3), prev, jnp.int32(LISTEN), jnp.int32(1), p)
    # The tiger never moves, so a particle keeps it, and "hear right" from the left is
    # accepted with the listen's error rate: the accepted set is the exact posterior.
    assert bool(jnp.all(s[:, 0] == 0))
    assert abs(float(jnp.mean(acc)) - 0.15) < 0.02
    # From a 50/50 belief the accepted particles are right 85% of the time (Bayes).
    half = jnp.arange(n)[:, None] % 2
    s, acc = lm(keys(n, 5), half, jnp.int32(LISTEN), jnp.int32(1), p)
    assert abs(float(jnp.mean(s[acc, 0] == 1)) - 0.85) < 0.03
    _, acc = lm(keys(n, 4), prev, jnp.int32(OPEN_LEFT), jnp.int32(0), p)
    assert bool(jnp.all(acc))


# ---- RockSample ------------------------------------------------------------------------
def test_rocksample_initial_position_and_qualities():
    for (n, k), (start, _) in LAYOUTS.items():
        d = RockSample(n, k)
        s = jax.vmap(d.init_state, in_axes=(0, None))(keys(4000, 5), d.make_params())
        assert s.shape == (4000, 2 + 5 * k) and s.dtype == jnp.int32
        assert bool(jnp.all(s[:, :2] == jnp.asarray(start)))
        assert bool(jnp.all(s[:, 2 + k:] == 0))          # no evidence yet
        frac = np.asarray(jnp.mean(q_of(s, k), axis=0))
        assert np.all(np.abs(frac - 0.5) < 0.04)
    assert tuple(RockSample(7, 8).start) == (0, 3)
    assert tuple(RockSample(11, 11).start) == (0, 5)


@pytest.mark.parametrize("nk", [(7, 7), (5, 5), (11, 8)])
def test_rocksample_unknown_layout_raises(nk):
    with pytest.raises(ValueError, match=r"\(7, 8\).*\(11, 11\)"):
        RockSample(*nk)


def test_rocksample_exit_east(rs78):
    p = rs78.make_params()
    q = [1] * 8
    s2, z, r, done = rs78.step(jax.random.PRNGKey(0), st(6, 2, *q), jnp.int32(EAST), p)
    assert float(r) == 10.0 and bool(done) and int(z) == OBS_NONE
    s2, z, r, done = rs78.step(jax.random.PRNGKey(0), st(5, 2, *q), jnp.int32(EAST), p)
    assert float(r) == 0.0 and not bool(done) and s2[:2].tolist() == [6, 2]


def test_rocksample_moves(rs78):
    p = rs78.make_params()
    s = st(3, 3, *([0] * 8))
    k = jax.random.PRNGKey(0)
    for a, xy in ((NORTH, [3, 4]), (SOUTH, [3, 2]), (EAST, [4, 3]), (WEST, [2, 3])):
        s2, z, r, done = rs78.step(k, s, jnp.int32(a), p)
        assert s2[:2].tolist() == xy and float(r) == 0.0 and not bool(done)
        assert int(z) == OBS_NONE and bool(jnp.all(s2[2:] == s[2:]))   # evidence too


def test_rocksample_sample(rs78):
    p = rs78.make_params()
    k = jax.random.PRNGKey(0)
    # Rock 3 sits at (6, 3).
    q = [0, 1, 0, 1, 0, 0, 0, 1]
    s2, z, r, done = rs78.step(k, st(6, 3, *q), jnp.int32(SAMPLE), p)
    assert float(r) == 10.0 and not bool(done) and int(z) == OBS_NONE
    expected = list(q)
    expected[3] = 0
    assert q_of(s2).tolist() == expected and s2[:2].tolist() == [6, 3]
    # Sampling it again: now bad.
    _, _, r, _ = rs78.step(k, s2, jnp.int32(SAMPLE), p)
    assert float(r) == -10.0
    # A bad rock (rock 0 at (2, 0)): -10, nothing changes.
    s2, _, r, _ = rs78.step(k, st(2, 0, *q), jnp.int32(SAMPLE), p)
    assert float(r) == -10.0 and q_of(s2).tolist() == q
    # No rock at (1, 1): -10, and Sample is masked illegal there.
    s2, _, r, _ = rs78.step(k, st(1, 1, *q), jnp.int32(SAMPLE), p)
    assert float(r) == -10.0 and s2.tolist() == st(1, 1, *q).tolist()
    assert not bool(rs78.legal_actions(st(1, 1, *q), p)[SAMPLE])
    assert bool(rs78.legal_actions(st(6, 3, *q), p)[SAMPLE])


def _check_accuracy(d, state, rock, n=N_SAMPLES, seed=7):
    p = d.make_params()
    step = jax.jit(jax.vmap(d.step, in_axes=(0, None, None, None)))
    s2, z, r, done = step(keys(n, seed), state, jnp.int32(CHECK0 + rock), p)
    assert bool(jnp.all(r == 0.0)) and not bool(jnp.any(done))
    assert bool(jnp.all(s2[:, :2 + d.k] == state[:2 + d.k]))   # the evidence moves
    truth = OBS_GOOD if int(state[2 + rock]) == 1 else OBS_BAD
    return float(jnp.mean(z == truth))


def test_rocksample_check_efficiency(rs78):
    q = [1, 0, 1, 0, 1, 0, 1, 0]
    # Distance 0: on rock 4 at (2, 4) (good) and on rock 5 at (3, 4) (bad).
    assert _check_accuracy(rs78, st(2, 4, *q), 4, n=2000) == 1.0
    assert _check_accuracy(rs78, st(3, 4, *q), 5, n=2000) == 1.0
    assert float(check_efficiency(0.0)) == 1.0
    # Robot at (0, 3), rock 7 at (1, 6) (bad) and rock 3 at (6, 3) (bad):
    # d = sqrt(10) and 6.
    for rock, dist in ((7, np.sqrt(10.0)), (3, 6.0)):
        eta = 0.5 * (1.0 + 2.0 ** (-dist / 20.0))
        assert abs(_check_accuracy(rs78, st(0, 3, *q), rock) - eta) < 0.012
    # Far away on the 11x11 map: robot (10, 0), rock 1 at (0, 7), d = sqrt(149).
    d11 = RockSample(11, 11)
    eta = 0.5 * (1.0 + 2.0 ** (-np.sqrt(149.0) / 20.0))
    assert abs(_check_accuracy(d11, st(10, 0, *([1] * 11)), 1) - eta) < 0.012


def test_rocksample_legal_mask_corners(rs78):
    p = rs78.make_params()
    q = [0] * 8
    n = 7

    def mask(x, y):
        return np.asarray(rs78.legal_actions(st(x, y, *q), p)).tolist()

    checks = [True] * 8
    # [N, S, E, W, Sample] + checks
    assert mask(0, 0) == [True, False, True, False, False] + checks
    assert mask(n - 1, 0) == [True, False, True, True, False] + checks
    assert mask(0, n - 1) == [False, True, True, False, False] + checks
    assert mask(n - 1, n - 1) == [False, True, True, True, False] + checks
    assert mask(3, 3) == [True, True, True, True, False] + checks
    assert mask(0, 1) == [True, True, True, False, True] + checks     # rock 1 at (0, 1)
    d11 = RockSample(11, 11)
    m = np.asarray(d11.legal_actions(st(10, 10, *([0] * 11)), d11.make_params()))
    assert m.tolist() == [False, True, True, True, False] + [True] * 11


def test_rocksample_local_move(rs78):
    p = rs78.make_params()
    n = 4000
    prev = jnp.tile(st(0, 3, *([1] * 8)), (n, 1))
    lm = jax.jit(jax.vmap(rs78.local_move, in_axes=(0, 0, None, None, None)))
    # A move: always accepted, exactly one rock flipped, position advanced.
    s, acc = lm(keys(n, 8), prev, jnp.int32(NORTH), jnp.int32(OBS_NONE), p)
    assert bool(jnp.all(acc)) and bool(jnp.all(s[:, :2] == jnp.asarray([0, 4])))
    assert bool(jnp.all(jnp.sum(q_of(s) == 0, axis=1) == 1))
    flipped = np.bincount(np.asarray(jnp.argmin(q_of(s), axis=1)), minlength=8) / n
    assert np.all(np.abs(flipped - 1 / 8) < 0.03)
    # A check of rock 0 saying "good" from (0, 3): every accepted particle is validated.
    s, acc = lm(keys(n, 9), prev, jnp.int32(CHECK0 + 0), jnp.int32(OBS_GOOD), p)
    eta = float(check_efficiency(jnp.sqrt(13.0)))
    # Rock 0 flipped (to bad) w.p. 1/8 -> accepted w.p. 1 - eta; else accepted w.p. eta.
    assert abs(float(jnp.mean(acc)) - (7 / 8 * eta + 1 / 8 * (1 - eta))) < 0.03
