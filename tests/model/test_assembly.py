"""Assembly domain against docs/models.md#assembly, its quirks and the cross-checks of
docs/models.md#assembly-reference-values."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model.domain import check_domain
from domains.assembly import (ACT, ASM0, ASSEMBLE, CUR, DONE0, FAIL, GLUE, GLUE_HELD,
                              MODEL_LAYOUT, NO_GLUE, NONE, OK, OUT, PAPER_LAYOUT, POSE,
                              TYPE0, WAIT, Assembly)

MODEL = Assembly(MODEL_LAYOUT)
PAPER = Assembly(PAPER_LAYOUT)
PARAMS = MODEL.make_params()
GAMMA = 0.95
SAMPLES = 50_000   # one batch size for every sampled check, so each batched jit compiles once


def keys(n, seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


@functools.lru_cache(maxsize=None)
def batched_step(domain):
    """jit(vmap(step)) over keys for one fixed state and action: (state, action) shared."""
    return jax.jit(jax.vmap(domain.step, in_axes=(0, None, None, None)))


@functools.lru_cache(maxsize=None)
def jit_step(domain):
    return jax.jit(domain.step)


def one_step(domain, state, action, seed=0):
    s, z, r, d = jit_step(domain)(jax.random.PRNGKey(seed), state, jnp.int32(action), PARAMS)
    return s, int(z), float(r), bool(d)


def start(domain=MODEL, types=(0, 1)):
    return domain.initial_state(jnp.asarray(types, jnp.int32))


# ---- protocol and static layout -------------------------------------------------------
@pytest.mark.parametrize("domain", [MODEL, PAPER], ids=["model", "paper"])
def test_check_domain(domain):
    check_domain(domain)


def test_static_sizes_and_tables():
    assert (MODEL.num_actions, MODEL.num_obs, MODEL.state_size) == (18, 80, 41)
    assert (PAPER.num_actions, PAPER.num_obs, PAPER.state_size) == (16, 72, 37)
    assert MODEL != PAPER and hash(MODEL) != hash(PAPER)
    assert MODEL == Assembly(MODEL_LAYOUT) and hash(MODEL) == hash(Assembly(MODEL_LAYOUT))
    assert MODEL.num_features == 9 and PAPER.num_features == 8
    assert MODEL.entry_action == (9, 10, 2, 11, 3, 12, 4, 13, 5, 14, 6, 15, 7, 16, 8, 17)
    assert MODEL.entry_feature == (0, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8)
    assert len(MODEL.action_names) == 18 and MODEL.action_names[11] == "restock front chassis"
    assert MODEL.default_params() == {"accuracy": 0.85, "expertise": 0.75}
    s = start()
    assert MODEL.stock(s).tolist() == [2, 2, 1, 1, 1, 1, 1]
    assert PAPER.stock(start(PAPER)).tolist() == [1, 2, 2, 0, 2, 1]
    assert int(s[GLUE_HELD]) == NO_GLUE and int(s[OUT]) == OK


def test_initial_distribution_is_the_four_type_combinations():
    s = jax.jit(jax.vmap(MODEL.init_state, in_axes=(0, None)))(keys(4000), PARAMS)
    types = np.asarray(s[:, TYPE0] * 2 + s[:, TYPE0 + 1])
    counts = np.bincount(types, minlength=4) / len(types)
    assert np.all(np.abs(counts - 0.25) < 0.03), counts
    rest = np.delete(np.asarray(s), [TYPE0, TYPE0 + 1], axis=1)
    assert np.all(rest == rest[0])


# ---- cross-checks (docs/models.md#assembly-reference-values) ---------------------------
def scripted(domain, glue_steps, restocks, types, steps=30):
    """Perceive everywhere except: bring glue type[i] at glue_steps[i]; restock {t: k}."""
    g0, g1 = glue_steps
    r_steps = jnp.asarray(list(restocks), jnp.int32)
    r_cont = jnp.asarray([restocks[t] for t in restocks], jnp.int32)

    def run(types):
        s = domain.initial_state(types)

        def body(c, t):
            s, done, disc, undisc = c
            is_r = r_steps == t
            a = jnp.select([t == g0, t == g1, jnp.any(is_r)],
                           [domain.glue_action0 + s[TYPE0], domain.glue_action0 + s[TYPE0 + 1],
                            domain.restock_action0 + jnp.sum(jnp.where(is_r, r_cont, 0))], 0)
            s2, _, r, d = domain.step(jax.random.fold_in(jax.random.PRNGKey(3), t), s, a,
                                      PARAMS)
            live = ~done
            c = (jnp.where(done, s, s2), done | d, disc + jnp.where(live, GAMMA ** t * r, 0.0),
                 undisc + jnp.where(live, r, 0.0))
            return c, live & d

        (s, done, disc, undisc), ends = jax.lax.scan(
            body, (s, jnp.bool_(False), 0.0, 0.0), jnp.arange(steps))
        return disc, undisc, ends
    return jax.jit(jax.vmap(run))(jnp.asarray(types, jnp.int32))


ALL_TYPES = [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_flawless_scripted_policy_model_layout():
    disc, undisc, ends = scripted(MODEL, (10, 22), {16: 2}, ALL_TYPES)
    ends = np.asarray(ends)
    assert np.all(ends.sum(axis=1) == 1) and np.all(ends.argmax(axis=1) == 23)  # 24 steps
    np.testing.assert_allclose(np.asarray(undisc), -6.5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(disc), -4.5124, atol=1e-4)


def test_flawless_scripted_policy_paper_layout():
    # 4 parts per truck: glue ticks 9 and 19, chassis refill before tick 11, container
    # refill before tick 17, terminal tick 20 (step 19): 16 perceives, 2 glues, 2 restocks.
    disc, undisc, ends = scripted(PAPER, (8, 18), {10: 0, 16: 5}, ALL_TYPES)
    ends = np.asarray(ends)
    assert np.all(ends.sum(axis=1) == 1) and np.all(ends.argmax(axis=1) == 19)
    np.testing.assert_allclose(np.asarray(undisc), 16 * -0.5 + 2 * 3.0 - 2 * 2.0, atol=1e-5)


def test_late_glue_costs_a_failed_glue_and_a_wait():
    # Glue one step too late: GLUE(FAIL) -5 at step 10 -> WAIT -2 -> NONE -> GLUE(OK) at 13.
    disc, undisc, ends = scripted(MODEL, (11, 25), {18: 2}, [(0, 1)], steps=40)
    assert int(np.asarray(ends)[0].argmax()) == 26
    # 27 steps: 24 perceives, 2 glues (-2 + 5 each), 1 restock, plus GLUE(FAIL) and WAIT.
    np.testing.assert_allclose(float(undisc[0]), 24 * -0.5 + 2 * 3.0 - 2.0 - 7.0, atol=1e-5)


@pytest.mark.parametrize("domain,poses", [(MODEL, 10), (PAPER, 9)], ids=["model", "paper"])
def test_initial_perceive_probability(domain, poses):
    n = SAMPLES
    _, z, r, _ = batched_step(domain)(keys(n, 7), start(domain), jnp.int32(0), PARAMS)
    p_theory = 0.85 + 0.05 * (1 / 4 + 1 / poses + 1 / 2)     # 0.8925 for the model
    p = float(jnp.mean(z == 1))
    se = np.sqrt(p_theory * (1 - p_theory) / n)
    assert abs(p - p_theory) < 4 * se, (p, p_theory)
    assert np.all(np.asarray(r) == -0.5)
    assert int(jnp.min(z)) >= 0 and int(jnp.max(z)) < domain.num_obs


def random_policy(domain, n, seed):
    def episode(key):
        s = domain.init_state(jax.random.fold_in(key, 1000), PARAMS)

        def body(c, t):
            s, done, ret = c
            k = jax.random.fold_in(key, t)
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, domain.num_actions)
            s2, _, r, d = domain.step(ks, s, a, PARAMS)
            ret = ret + jnp.where(done, 0.0, GAMMA ** t * r)
            return (jnp.where(done, s, s2), done | d, ret), None

        (_, done, ret), _ = jax.lax.scan(body, (s, jnp.bool_(False), 0.0),
                                         jnp.arange(domain.max_steps))
        return ret, done
    return jax.jit(jax.vmap(episode))(keys(n, seed))


def test_uniformly_random_policy_matches_the_model():
    n = 50_000
    ret, done = random_policy(MODEL, n, seed=11)
    ret = np.asarray(ret, np.float64)
    se = np.sqrt(ret.var() / n + 0.03 ** 2)
    assert abs(ret.mean() - (-37.23)) < 4 * se, (ret.mean(), se)
    assert abs(float(np.mean(done)) - 0.941) < 0.015, float(np.mean(done))


# ---- reward terms ----------------------------------------------------------------------
def test_restock_cost_and_capacity():
    k = 3
    a = MODEL.restock_action0 + k
    for before, cost, after in [(1, -2.0, 6), (10, -2.0, 15), (11, -5.0, 15), (15, -5.0, 15)]:
        s = start().at[MODEL.needed0 + k].set(1).at[MODEL.eflag0 + k].set(1)
        s = s.at[11 + k].set(before)
        s2, z, r, d = one_step(MODEL, s, a)
        assert (r, z, d) == (cost, 1, False), before   # first tick: ASSEMBLE(OK) at 0, w = 0
        assert int(MODEL.stock(s2)[k]) == after
        assert int(MODEL.needed(s2)[k]) == 0 and int(MODEL.eflag(s2)[k]) == 0


@pytest.mark.parametrize("g", [0, 1])
def test_bring_glue(g):
    s = start().at[GLUE_HELD].set(1 - g)
    s2, z, r, _ = one_step(MODEL, s, MODEL.glue_action0 + g)
    assert (r, z) == (-2.0, 1) and int(s2[GLUE_HELD]) == g       # overwrites the glue held


def test_inspection_costs_and_container_reading():
    s = start()
    for a in range(0, 2 + MODEL.num_containers):
        assert one_step(MODEL, s, a)[2] == -0.5
    s = s.at[11 + 4].set(0)
    _, z_empty, _, _ = batched_step(MODEL)(keys(SAMPLES), s, jnp.int32(2 + 4), PARAMS)
    _, z_full, _, _ = batched_step(MODEL)(keys(SAMPLES), s, jnp.int32(2 + 3), PARAMS)
    assert abs(float(jnp.mean(z_empty == 0)) - 0.85) < 0.01
    assert abs(float(jnp.mean(z_full == 1)) - 0.85) < 0.01


def test_failed_assembly_wait_and_needed():
    s = start().at[11 + 0].set(0)                          # front chassis empty
    s1, _, r1, _ = one_step(MODEL, s, 0)
    assert (int(s1[ACT]), int(s1[POSE]), int(s1[OUT])) == (ASSEMBLE, 3, FAIL)
    assert r1 == -0.5 - 5.0
    assert MODEL.needed(s1).tolist() == [1, 0, 0, 0, 0, 0, 0]
    s2, _, r2, _ = one_step(MODEL, s1, 0)
    assert int(s2[ACT]) == WAIT and r2 == -0.5 - 2.0
    assert int(MODEL.needed(s2)[0]) == 1                   # sticky until restocked
    s3, _, r3, _ = one_step(MODEL, s2, MODEL.restock_action0 + 0)
    assert int(s3[ACT]) == NONE and r3 == -2.0 and int(MODEL.needed(s3)[0]) == 0
    s4, _, r4, _ = one_step(MODEL, s3, 0)                  # retry succeeds
    assert (int(s4[ACT]), int(s4[OUT])) == (ASSEMBLE, OK) and r4 == -0.5
    assert int(MODEL.stock(s4)[0]) == 4 and int(s4[ASM0]) == 1


def test_glue_outcomes():
    s = start(types=(1, 0)).at[ASM0].set(5)                # truck 0 fully assembled
    s_wrong, _, r, _ = one_step(MODEL, s.at[GLUE_HELD].set(0), 0)
    assert (int(s_wrong[ACT]), int(s_wrong[POSE]), int(s_wrong[OUT])) == (GLUE, 2, FAIL)
    assert r == -5.5 and int(s_wrong[GLUE_HELD]) == 0      # a wrong glue is not consumed
    s_ok, _, r, _ = one_step(MODEL, s.at[GLUE_HELD].set(1), 0)
    assert (int(s_ok[ACT]), int(s_ok[OUT]), int(s_ok[DONE0])) == (GLUE, OK, 1)
    assert r == 4.5 and int(s_ok[GLUE_HELD]) == NO_GLUE
    s_next, _, _, d = one_step(MODEL, s_ok, 0)
    assert (int(s_next[ACT]), int(s_next[POSE]), int(s_next[CUR]), d) == (NONE, 0, 1, False)


def test_q14_defective_empty_flag():
    s1, _, _, _ = one_step(MODEL, start(), 0)
    assert MODEL.eflag(s1).tolist() == [0] * 7
    s = start().at[11 + 4].set(0)                          # only the blue lid is empty
    s1, _, _, _ = one_step(MODEL, s, 0)
    assert MODEL.eflag(s1).tolist() == [1, 0, 0, 0, 0, 0, 0]
    s2, _, _, _ = one_step(MODEL, s1, MODEL.restock_action0 + 0)
    assert MODEL.eflag(s2).tolist() == [1, 0, 0, 0, 0, 0, 0]   # re-set at once


@pytest.mark.parametrize("domain,low,high", [(MODEL, 2, 3), (PAPER, 1, 2)],
                         ids=["model", "paper"])
def test_truck_inspection_accuracy_depends_on_progress(domain, low, high):
    n = SAMPLES
    for asm, acc, informative in [(low, 0.5, False), (high, 0.85, True)]:
        s = start(domain, types=(1, 0)).at[ASM0].set(asm)
        s2, z, r, _ = batched_step(domain)(keys(n, asm), s, jnp.int32(1), PARAMS)
        assert abs(float(jnp.mean(z == 1)) - acc) < 0.01, (asm, float(jnp.mean(z == 1)))
        assert np.all(np.asarray(r) == -0.5)
        d0 = np.asarray(s2[:, domain.evidence0])
        if informative:
            np.testing.assert_array_equal(d0, np.where(np.asarray(z) == 0, 1, -1))
        else:
            assert np.all(d0 == 0)


def test_uncertainty_threshold():
    unc = [bool(MODEL.uncertain(jnp.int32(d), PARAMS)) for d in (-3, -2, -1, 0, 1, 2, 3)]
    assert unc == [False, False, True, True, True, False, False]


# ---- relevance -------------------------------------------------------------------------
def test_pgs_initial_value():
    assert float(MODEL.pgs(start(), PARAMS)) == -1.5
    assert float(PAPER.pgs(start(PAPER), PARAMS)) == -1.5
    s = start().at[DONE0].set(1).at[MODEL.needed0 + 2].set(1).at[MODEL.evidence0].set(2)
    assert float(MODEL.pgs(s, PARAMS)) == 1.0 - 0.5 - 1.0 - 0.0


def test_pgs_delta_glue_step():
    s = start(types=(0, 0)).at[ASM0].set(5).at[GLUE_HELD].set(0)
    s2, _, _, _ = one_step(MODEL, s, 0)
    assert float(MODEL.pgs_delta(s, jnp.int32(0), s2, PARAMS)) == 1.5
    s3, _, _, _ = one_step(MODEL, s, MODEL.glue_action0 + 1)    # wrong glue: FAIL
    assert float(MODEL.pgs_delta(s, jnp.int32(MODEL.glue_action0 + 1), s3, PARAMS)) == 0.0


def test_pgs_delta_restock():
    s = start().at[MODEL.needed0 + 2].set(1)
    for k, expect in [(2, 1.0), (3, 0.0)]:
        a = jnp.int32(MODEL.restock_action0 + k)
        s2, _, _, _ = one_step(MODEL, s, a)
        assert float(MODEL.pgs_delta(s, a, s2, PARAMS)) == expect


def test_pgs_delta_truck_inspection():
    s = start(types=(0, 1)).at[ASM0].set(3).at[MODEL.evidence0].set(1)
    s2, z, _, _ = batched_step(MODEL)(keys(SAMPLES), s, jnp.int32(1), PARAMS)
    delta = jax.vmap(MODEL.pgs_delta, in_axes=(None, None, 0, None))(s, jnp.int32(1), s2,
                                                                      PARAMS)
    # Reading "0" gives d = 2 (certain): +0.5; reading "1" gives d = 0: still uncertain.
    np.testing.assert_array_equal(np.asarray(delta), np.where(np.asarray(z) == 0, 0.5, 0.0))
    assert 0 < int(jnp.sum(z == 0)) < SAMPLES


def arbitrary_states(domain, n=2000):
    """States with every field drawn at random over its range (bounds: [lo, hi))."""
    kc = domain.num_containers
    lo = [0, 0, 0, 0, -1, 0, 0, 0, 0, 0, 0] + [0] * 4 * kc + [-6, -6]
    hi = [4, domain.num_poses, 2, 2, 2, 2, 2, 6, 6, 2, 2] + [16] * kc + [2] * 3 * kc + [7, 7]
    return jax.random.randint(jax.random.PRNGKey(5), (n, domain.state_size),
                              jnp.asarray(lo), jnp.asarray(hi))


@pytest.mark.parametrize("domain", [MODEL, PAPER], ids=["model", "paper"])
def test_pgs_candidates_never_inspect(domain):
    kc = domain.num_containers
    states = arbitrary_states(domain)
    flags = states[:, domain.active0:domain.active0 + kc] == 1
    c = np.asarray(jax.vmap(domain.pgs_candidates, in_axes=(0, None))(states, PARAMS))
    assert c.shape == (states.shape[0], domain.num_actions)
    assert np.all(c[:, 0]) and not np.any(c[:, 1:2 + kc])
    assert np.all(c[:, domain.glue_action0:domain.glue_action0 + 2])
    np.testing.assert_array_equal(c[:, domain.restock_action0:], np.asarray(flags))


@pytest.mark.parametrize("domain", [MODEL, PAPER], ids=["model", "paper"])
def test_apply_features_only_touches_containers_0_to_4(domain):
    kc, a0 = domain.num_containers, domain.active0
    s = start(domain)
    off = np.asarray(domain.apply_features(s, jnp.zeros((domain.num_features,), bool)))
    assert off[a0:a0 + kc].tolist() == [0] * 5 + [1] * (kc - 5)
    np.testing.assert_array_equal(np.delete(off, range(a0, a0 + 5)),
                                  np.delete(np.asarray(s), range(a0, a0 + 5)))
    s0 = s.at[a0:a0 + kc].set(0)
    on = np.asarray(domain.apply_features(s0, jnp.ones((domain.num_features,), bool)))
    assert on[a0:a0 + kc].tolist() == [1] * 5 + [0] * (kc - 5)
    # Feature 2 is container 0 and feature 6 container 4; glue features reach nothing.
    one = jnp.zeros((domain.num_features,), bool).at[jnp.array([0, 1, 2, 6])].set(True)
    got = np.asarray(domain.apply_features(s0, one))
    assert got[a0:a0 + kc].tolist() == [1, 0, 0, 0, 1] + [0] * (kc - 5)


# ---- local move ------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def batched_local_move(domain):
    return jax.jit(jax.vmap(domain.local_move, in_axes=(0, None, None, None, None)))


def test_local_move_after_glue_is_always_accepted():
    s, acc = batched_local_move(MODEL)(keys(SAMPLES), start(), jnp.int32(MODEL.glue_action0),
                                       jnp.int32(1), PARAMS)
    assert bool(jnp.all(acc))
    assert np.all(np.asarray(s[:, GLUE_HELD]) == 0)        # the real action was applied


def test_local_move_q14_rejects_container_0_after_its_restock():
    n = SAMPLES
    a = jnp.int32(MODEL.restock_action0 + 0)
    _, acc = batched_local_move(MODEL)(keys(n), start(), a, jnp.int32(1), PARAMS)
    assert bool(jnp.all(acc))                               # no empty container: no flag
    s = start().at[11 + 4].set(0)                           # the blue lid is empty
    _, acc = batched_local_move(MODEL)(keys(n), s, a, jnp.int32(1), PARAMS)
    p = 1 / 3 * 1 / 7                                       # T0 picking container 0
    assert abs(float(jnp.mean(~acc)) - p) < 4 * np.sqrt(p * (1 - p) / n)


def test_local_move_transforms():
    n = SAMPLES
    s, acc = batched_local_move(MODEL)(keys(n, 1), start(types=(0, 1)),
                                       jnp.int32(MODEL.glue_action0), jnp.int32(1), PARAMS)
    base, _, _, _ = one_step(MODEL, start(types=(0, 1)), MODEL.glue_action0)
    diff = np.asarray(s) != np.asarray(base)[None]
    changed = diff.any(axis=1)
    # Each transform touches one area: stock(+eflag), one triple field, or type[cur].
    stock_cols = list(range(11, 18)) + list(range(MODEL.eflag0, MODEL.eflag0 + 7))
    allowed = [ACT, POSE, OUT, TYPE0] + stock_cols
    assert not np.any(np.delete(diff, allowed, axis=1))
    t0 = diff[:, 11:18].any(axis=1)
    t2 = diff[:, TYPE0]
    assert abs(t0.mean() - 1 / 3) < 0.015                   # T0 always changes a stock
    assert abs(t2.mean() - 1 / 6) < 0.015                   # T2 redraws: changes half the time
    assert changed.mean() < 1.0
