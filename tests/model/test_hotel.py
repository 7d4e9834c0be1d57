"""The insect hotel (domains/hotel.py) against docs/hotel.md: check_domain, the settings,
the worker's sampled choice probabilities, the certainty rule against the model's
double-precision arithmetic, perception, the local move and the intention readout."""
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.model.domain import check_domain
from domains import hotel as H
from tests.helpers import assert_lookahead_is_the_default, random_play_states

D = H.Hotel()
SAMPLES = 20_000


def test_check_domain_and_tables():
    check_domain(D)
    assert (D.num_actions, D.num_obs, D.state_size) == (8, 32, 47)
    assert D.discount == 0.99 and D.reward_range == 30.0 and D.max_steps == 100
    # IRE: five features, entries only for bring green/purple/orange (docs/hotel.md#ire).
    assert D.num_features == 5
    assert D.entry_action == (3, 4, 5) and D.entry_feature == (2, 3, 4)


def test_settings():
    assert registry.setting_names("hotel") == ["default", "p50", "p55", "p60", "p65", "p70",
                                               "p75", "p80", "p85", "p90", "p95"]
    assert registry.default_setting("hotel") == "default"
    assert registry.get("hotel").params == {"accuracy": 0.95, "expertise": 0.9,
                                            "bring_success": 1.0}
    for name, a in H.ECMR_ACCURACY.items():
        assert registry.get("hotel", name).params == {"accuracy": a, "expertise": 0.9,
                                                      "bring_success": 1.0}
    assert H.ECMR_FILE["p50"] == "insectHotel1.prob" and H.ECMR_FILE["p95"] == "insectHotel10.prob"
    with pytest.raises(ValueError, match="unknown setting 'p51' for domain 'hotel'; allowed: "
                                         "default, p50"):
        registry.get("hotel", "p51")
    with pytest.raises(ValueError, match="unknown parameter 'perceive'; allowed: "
                                         r"\['accuracy', 'bring_success', 'expertise'\]"):
        D.make_params(perceive=0.5)


@functools.lru_cache(maxsize=None)
def _ticks():
    return jax.jit(jax.vmap(lambda u, s, p: D.worker_tick(u, s, p), in_axes=(0, None, None)))


def _tick_sample(state, params, seed=0):
    u = jax.random.uniform(jax.random.PRNGKey(seed), (SAMPLES, 3 + H.PART_DRAWS))
    s, w, d = _ticks()(u, state, params)
    return np.asarray(s)


def _close(freq, p):
    assert abs(freq - p) < 4.5 * math.sqrt(p * (1 - p) / SAMPLES) + 1e-9, (freq, p)


def test_worker_choice_probabilities():
    """From NONE with nothing on a type-A hotel: idle 0.25; else a part of A with
    probability e, of B with 1 - e, uniform over the four (docs/hotel.md#worker-policy)."""
    p = D.make_params(expertise=0.9)
    s = np.asarray(_tick_sample(D.initial_state(0, jnp.ones(5, jnp.int32)), p))
    part = np.where(s[:, H.ACT] == H.ASSEMBLE, s[:, H.OBJ] - 1, -1)
    _close(np.mean(part == -1), 0.25)
    for k, want in enumerate([0.75 * 0.25, 0.75 * 0.9 / 4, 0.75 * 0.25, 0.75 * 0.25,
                              0.75 * 0.1 / 4]):
        _close(np.mean(part == k), want)
    # With B's yellow on the A hotel: removed with probability e; otherwise as above.
    s0 = D.initial_state(0, jnp.ones(5, jnp.int32)).at[H.ASM0 + 4].set(1)
    s = _tick_sample(s0, p, seed=1)
    _close(np.mean(s[:, H.ACT] == H.REMOVE), 0.9)
    removed = s[:, H.ACT] == H.REMOVE
    assert np.all(s[removed, H.OBJ] == 5) and np.all(s[removed, H.ASM0 + 4] == 0)
    assert np.all(s[removed, H.STOCK0 + 4] == 1)


def test_worker_part_draws_give_up():
    """Four of A's parts on but purple, with the A list drawn: five draws find purple with
    probability 1 - (3/4)^5; a B draw (0.1) finds yellow with 1 - (3/4)^5 too."""
    p = D.make_params(expertise=0.9)
    s0 = D.initial_state(0, jnp.ones(5, jnp.int32))
    s0 = s0.at[H.ASM0 + 0].set(1).at[H.ASM0 + 2].set(1).at[H.ASM0 + 3].set(1)
    s = _tick_sample(s0, p, seed=2)
    found = 1 - 0.75 ** 5
    _close(np.mean((s[:, H.ACT] == H.ASSEMBLE) & (s[:, H.OBJ] == 2)), 0.75 * 0.9 * found)
    _close(np.mean((s[:, H.ACT] == H.ASSEMBLE) & (s[:, H.OBJ] == 5)), 0.75 * 0.1 * found)


def _cpp_uncertain(a, d, flips=0):
    """The model's check on P = L1 / (L1 + L2) in doubles, likelihoods multiplied reading
    by reading (|d| readings of one sign) from float(a), then ``flips`` times p := 1 - p."""
    e = float(np.float32(a))
    l1 = l2 = 1.0
    for _ in range(abs(d)):
        if d > 0:
            l1, l2 = l1 * e, l2 * (1 - e)
        else:
            l1, l2 = l1 * (1 - e), l2 * e
    p = (0.5 * l1) / (0.5 * l1 + 0.5 * l2)
    for _ in range(flips):
        p = 1 - p
    with np.errstate(all="ignore"):
        h = -p * np.log2(p) - (1 - p) * np.log2(1 - p)
    return not (h <= 0.5)          # NaN (an exact 0 or 1) fails the check


# Where the evidence count cannot tell what the model's doubles do: within a factor 2 of
# the rounding boundary P = 1 the model's verdict depends on the mantissa of its
# likelihood products (docs/hotel.md#certainty). On the pure reading paths of |d| <= 100
# that happens only here, at counts no 100-step episode of these settings reaches in
# practice.
MANTISSA_CASES = {0.6: [91], 0.65: [60]}


@pytest.mark.parametrize("a", sorted(set(H.ECMR_ACCURACY.values())))
def test_certainty_matches_double_precision(a):
    d = np.arange(-100, 101)
    p = D.make_params(accuracy=a)
    ours = jax.jit(jax.vmap(H.evidence_uncertain, in_axes=(0, None, None)))
    for mode, flips in ((H.PE_EVIDENCE, 0), (H.PE_FLIPPED, 1)):
        got = np.asarray(ours(jnp.asarray(d, jnp.int32), p, mode))
        want = np.array([_cpp_uncertain(a, int(x), flips) for x in d])
        assert d[got != want].tolist() == MANTISSA_CASES.get(a, []), (a, mode)


def test_certainty_extremes():
    """At a = 0.95, P(empty) = 1/(1 + 19^-d) rounds to exactly 1 from d = 13: uncertain
    again; one minus a tiny P rounds to exactly 1 from d = -13 (docs/hotel.md#certainty)."""
    p = D.make_params(accuracy=0.95)
    unc = lambda d, m=H.PE_EVIDENCE: bool(H.evidence_uncertain(jnp.int32(d), p, m))  # noqa
    assert [unc(d) for d in (0, 1, 12, 13, -13, -100)] == [True, False, False, True, False,
                                                          False]
    assert [unc(d, H.PE_FLIPPED) for d in (1, 12, -12, -13)] == [False, False, False, True]
    assert unc(5, H.PE_EXACT)


@functools.lru_cache(maxsize=None)
def _steps():
    return jax.jit(jax.vmap(D.step, in_axes=(0, None, None, None)))


def test_perception_noise():
    """Perceive and inspect containers: exact with probability a + (1 - a) * 0 (a flip
    always changes the reading); a wrong reading differs in exactly one part."""
    p = D.make_params(accuracy=0.75)
    s0 = D.initial_state(1, jnp.asarray([1, 0, 1, 0, 0], jnp.int32)).at[H.ASM0 + 4].set(1)
    keys = jax.random.split(jax.random.PRNGKey(3), SAMPLES)
    for action, truth in ((H.PERCEIVE, 0b00001), (H.INSPECT_CONTAINERS, 0b10100)):
        z = np.asarray(_steps()(keys, s0, jnp.int32(action), p)[1])
        _close(np.mean(z == truth), 0.75)
        wrong = z[z != truth] ^ truth
        assert np.all((wrong & (wrong - 1)) == 0)          # one bit
        for k in range(5):
            _close(np.mean(z == truth ^ (1 << k)), 0.25 / 5)
    # Hotel type: B's unique part only -> informative, true type B reads 2.
    z = np.asarray(_steps()(keys, s0, jnp.int32(H.INSPECT_TYPE), p)[1])
    _close(np.mean(z == 2), 0.75)
    assert set(np.unique(z)) == {1, 2}


def test_local_move_validation():
    """T0 rejects an emptied container right after bringing it; T1 is validated by a fresh
    perception (exact at a = 1). The worker waits, so its tick changes no part."""
    p = D.make_params(accuracy=1.0)
    s0 = D.initial_state(0, jnp.ones(5, jnp.int32)).at[H.ACT].set(H.WAIT)
    keys = jax.random.split(jax.random.PRNGKey(4), 4000)
    move = jax.jit(jax.vmap(D.local_move, in_axes=(0, None, None, None, None)))
    s, ok = map(np.asarray, move(keys, s0, jnp.int32(H.BRING0 + 2), jnp.int32(1), p))
    assert np.all(s[ok, H.STOCK0 + 2] == 1)
    _close(np.mean(~ok), 1 / 15)                 # T0 (1/3) on orange (1/5)
    flipped = (s[:, H.STOCK0:H.STOCK0 + 5] == 0).sum(1)
    _close(np.mean(flipped == 1), 1 / 3)         # T0 always flips one container
    s, ok = map(np.asarray, move(keys, s0, jnp.int32(H.PERCEIVE), jnp.int32(0), p))
    assert np.all(s[ok][:, H.ASM0:H.ASM0 + 5] == 0)
    _close(np.mean(~ok), 1 / 3)                  # every T1 flips a part: rejected


def test_intentions():
    s = D.initial_state(1, jnp.zeros(5, jnp.int32))
    assert np.asarray(D.intentions(s)).tolist() == [1, -1]
    blocked = s.at[H.ACT].set(H.ASSEMBLE).at[H.OBJ].set(3).at[H.RES].set(H.FAIL)
    assert np.asarray(D.intentions(blocked)).tolist() == [1, 2]
    waiting = blocked.at[H.ACT].set(H.WAIT).at[H.RES].set(H.OK)
    assert np.asarray(D.intentions(waiting)).tolist() == [1, 2]
    fine = blocked.at[H.RES].set(H.OK)
    assert np.asarray(D.intentions(fine)).tolist() == [1, -1]


def test_accuracy_half_carries_no_information():
    """At a = 0.5 no container, type or part probability is ever certain, so every bring
    scores -10 (docs/hotel.md#differences-and-quirks); the depth cap at gamma 0.99 is 458."""
    from airec_jax.config import horizon
    p = D.make_params(accuracy=0.5)
    d = jnp.arange(-100, 101, dtype=jnp.int32)
    assert bool(jnp.all(jax.vmap(H.evidence_uncertain, in_axes=(0, None))(d, p)))
    s = D.initial_state(0, jnp.zeros(5, jnp.int32))
    keys = jax.random.split(jax.random.PRNGKey(5), 64)
    for _ in range(6):                 # perceive and inspect: the likelihoods stay equal
        s = D.step(keys[0], s, jnp.int32(H.PERCEIVE), p)[0]
        s = D.step(keys[1], s, jnp.int32(H.INSPECT_CONTAINERS), p)[0]
    f = D.unpack(s)
    assert bool(jnp.all(H.assembled_uncertain(f["la"], f["lna"])))
    s = s.at[H.ACT].set(H.WAIT).at[H.ASM0:H.ASM0 + 5].set(0).at[H.STOCK0:H.STOCK0 + 5].set(0)
    for k in range(5):
        r = np.asarray(_steps()(keys, s, jnp.int32(H.BRING0 + k), p)[2])
        assert np.all(r == -10.0)
    assert horizon(D.discount) == 458


@pytest.mark.parametrize("setting", ["p50", "p85", "default"])
def test_lookahead_is_the_protocol_default_bit_for_bit(setting):
    """Hotel.pgs_lookahead scores every action exactly as the protocol's default (a copy
    stepped per action, the same keys), under both planner generators: committed PGS and
    RAGE results do not change with it."""
    spec = registry.get("hotel", setting)
    p = D.make_params(**spec.params)
    # every 10th step of 4096 walks: evidence counts, completed hotels, needed parts
    states = random_play_states(D, p, n=4096, steps=60, every=10)
    assert int(jnp.sum(states[:, H.COMPLETE])) > 0 and int(jnp.sum(states[:, H.DT] != 0)) > 0
    assert_lookahead_is_the_default(D, p, states)
