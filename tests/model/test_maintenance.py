"""Maintenance semantics against docs/models.md#maintenance (rewards, noise, terminal rule,
worker)."""
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model.domain import check_domain
from domains import maintenance as M
from tests.helpers import random_policy_returns, within

DOM = M.Maintenance()


def params(e=0.75):
    return DOM.make_params(expertise=e)


def make_state(act=M.NONE, pose=M.BOARD, out=M.OUT_NONE, ok=(0, 0), insp=(0, 0),
               present=(0,) * 6, needed=(0,) * 6):
    s = DOM.init_state(jax.random.PRNGKey(0), params())
    s = s.at[M.ACT].set(act).at[M.POSE].set(pose).at[M.OUT].set(out)
    s = s.at[M.OK0:M.OK0 + 2].set(jnp.asarray(ok))
    s = s.at[M.INSP0:M.INSP0 + 2].set(jnp.asarray(insp))
    s = s.at[M.PRESENT0:M.PRESENT0 + 6].set(jnp.asarray(present))
    return s.at[M.NEEDED0:M.NEEDED0 + 6].set(jnp.asarray(needed))


def step_many(state, action, n=100_000, e=0.75, seed=0):
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    f = jax.jit(jax.vmap(DOM.step, in_axes=(0, None, None, None)))
    return f(keys, state, jnp.int32(action), params(e))


def test_check_domain():
    check_domain(DOM)


def test_initial_perceive_rate():
    _, _, z, r, _ = step_from_initial(0, 200_000, 1)
    p = float(jnp.mean(z == 2))
    se = np.sqrt(0.8975 * 0.1025 / 200_000)
    assert abs(p - 0.8975) < 4 * se, p
    assert bool(jnp.all(r <= -0.5))


def step_from_initial(action, n, seed):
    """n independent initial states, each stepped once with ``action``."""
    s0 = jax.vmap(DOM.init_state, in_axes=(0, None))(
        jax.random.split(jax.random.PRNGKey(seed), n), params())
    keys = jax.random.split(jax.random.PRNGKey(seed + 1), n)
    s1, z, r, d = jax.jit(jax.vmap(DOM.step, in_axes=(0, 0, None, None)))(
        keys, s0, action, params())
    return s0, s1, z, r, d


def test_bring_multimeter_at_step0_distribution():
    s0, s1, z, r, _ = step_from_initial(2, 100_000, 3)
    r = np.asarray(r)
    assert set(np.unique(r)) <= {-18, -16, -14, -12, -10, -5, -1, 1, 3}
    assert abs(np.mean(r == -5) - 0.5) < 0.01
    assert bool(jnp.all(z == M.BRING_OBS))
    # Reference value (docs/models.md#maintenance-reference-values): board first ->
    # -2*5 + 5 and <INSPECT, BOARD, ok0 ? OK : NOT_OK>.
    m = r == -5
    s1 = np.asarray(s1)[m]
    ok0 = np.asarray(s0)[m, M.OK0]
    assert np.all(s1[:, M.ACT] == M.INSPECT) and np.all(s1[:, M.POSE] == M.BOARD)
    assert np.all(s1[:, M.OUT] == np.where(ok0 == 1, M.OK, M.NOT_OK))


def test_bring_hammer_at_step0():
    _, _, _, r, _ = step_from_initial(4, 50_000, 5)
    r = np.asarray(r)
    assert set(np.unique(r)) == {-12.0, -10.0}
    assert abs(np.mean(r == -12) - 0.5) < 0.015


def test_unneeded_and_redelivery_cost_minus_10():
    # Unneeded bring with nothing missing -> -10 (hammer, 1 travel tick;
    # docs/models.md#maintenance-rewards).
    s = make_state(act=M.INSPECT, pose=M.COMPARTMENT, out=M.OK, ok=(1, 1), insp=(0, 1))
    _, _, r, d = step_many(s, 4, n=2000)
    # The worker may finish the compartment; nothing is missing: exactly -10 (no terminal).
    assert set(np.unique(np.asarray(r)[~np.asarray(d)])) == {-10.0}
    present = (0, 0, 0, 1, 0, 0)
    s = make_state(act=M.INSPECT, pose=M.COMPARTMENT, out=M.OK, ok=(1, 1), present=present)
    _, _, r, _ = step_many(s, 4, n=2000)
    assert set(np.unique(np.asarray(r))) == {-10.0}


def test_missing_tool_penalty_per_travel_tick():
    # Multimeter needed and missing; bring the drill (2 travel ticks): -2 per tick, -10.
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.FAIL, needed=(0, 1, 0, 0, 0, 0))
    _, _, r, _ = step_many(s, 5, n=1000)
    assert set(np.unique(np.asarray(r))) == {-2.0 * 2 - 10.0}
    # Bringing the needed multimeter: 5 travel ticks with it missing, then +5.
    s2, _, r, _ = step_many(s, 2, n=1000)
    assert set(np.unique(np.asarray(r))) == {-2.0 * 5 + 5.0}
    assert bool(jnp.all(s2[:, M.PRESENT0 + 1] == 1))


def test_perceived_fail_penalty_depends_on_noise():
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.FAIL, needed=(0, 1, 0, 0, 0, 0))
    _, z, r, _ = step_many(s, 0, n=100_000)
    z, r = np.asarray(z), np.asarray(r)
    perceived_fail = (z % 4) == M.FAIL
    assert np.all(r[perceived_fail] == -2.5) and np.all(r[~perceived_fail] == -0.5)
    # P(outcome field reads FAIL) = 0.85 + 0.15 * (2/3 + 1/3 * 1/4).
    assert abs(perceived_fail.mean() - (0.85 + 0.15 * (2 / 3 + 1 / 12))) < 0.005


def test_terminal_on_tick_after_last_inspection():
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.OK, ok=(1, 1), insp=(1, 1),
                   present=(0, 1, 0, 0, 0, 0))
    s1, _, r, d = step_many(s, 0, n=1000)
    assert bool(jnp.all(d))
    assert bool(jnp.all(s1[:, M.ACT] == M.DONE)) and bool(jnp.all(s1[:, M.OUT] == M.OUT_NONE))
    assert set(np.unique(np.asarray(r))) <= {9.5, 7.5}    # -0.5 + 10 (or a perceived FAIL)
    # One inspection short: not terminal on this tick.
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.OK, ok=(1, 1), insp=(1, 0),
                   present=(0, 1, 0, 0, 0, 0))
    _, _, _, d = step_many(s, 0, n=1000)
    assert not bool(jnp.any(d))


@pytest.mark.parametrize("e", [0.5, 0.9])
def test_expertise_effect(e):
    # After a compartment inspection says NOT_OK, the worker starts screwing w.p. e ...
    s = make_state(act=M.INSPECT, pose=M.COMPARTMENT, out=M.NOT_OK, present=(1, 0, 0, 0, 0, 0))
    s1, _, _, _ = step_many(s, 0, n=100_000, e=e)
    screw = np.asarray(s1[:, M.ACT] == M.SCREW)
    assert abs(screw.mean() - e) < 0.01
    # ... and the screw (screwdriver present) succeeds w.p. e; a failed one is NONE not FAIL.
    out = np.asarray(s1[:, M.OUT])[screw]
    assert abs(np.mean(out == M.OK) - e) < 0.01
    assert set(np.unique(out)) <= {M.OK, M.OUT_NONE}
    # Inspecting OK: move on w.p. e. The board path does not depend on expertise.
    s = make_state(act=M.INSPECT, pose=M.COMPARTMENT, out=M.OK, ok=(0, 1))
    s1, _, _, _ = step_many(s, 0, n=100_000, e=e)
    assert abs(float(jnp.mean(s1[:, M.ACT] == M.NONE)) - e) < 0.01


def test_needed_flag_set_on_failure_never_after_delivery():
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.NOT_OK, present=(0, 1, 0, 0, 0, 0))
    s1, _, _, _ = step_many(s, 0, n=100)       # -> REPLACE without the part: FAIL, needed
    assert bool(jnp.all(s1[:, M.ACT] == M.REPLACE)) and bool(jnp.all(s1[:, M.OUT] == M.FAIL))
    assert bool(jnp.all(s1[:, M.NEEDED0 + 2] == 1))
    s = make_state(act=M.INSPECT, pose=M.BOARD, out=M.NOT_OK, present=(0, 1, 1, 0, 0, 0))
    s1, _, _, _ = step_many(s, 0, n=100)
    assert bool(jnp.all(s1[:, M.NEEDED0 + 2] == 0)) and bool(jnp.all(s1[:, M.OK0] == 1))


def test_random_policy_matches_model():
    ret, done = random_policy_returns(DOM, params(), 40_000, seed=7)
    ok, mean, se = within(ret, -89.84, extra_se=0.12)
    assert ok, (mean, se)
    assert done.mean() > 0.999


def test_local_move_after_bring_always_accepted_and_q10():
    # A completed particle after a bring: stays DONE, non-terminal, forever
    # (docs/models.md#maintenance-differences-and-quirks).
    s = make_state(act=M.DONE, pose=M.BOARD, out=M.OUT_NONE, ok=(1, 1), insp=(1, 1))
    keys = jax.random.split(jax.random.PRNGKey(8), 500)
    # jitted: an eager vmap of the step compiles each of its primitives apart (~8 s)
    s2, ok = jax.jit(jax.vmap(DOM.local_move, in_axes=(0, None, None, None, None)))(
        keys, s, 4, 2, params())
    assert bool(jnp.all(ok)) and bool(jnp.all(s2[:, M.ACT] == M.DONE))
    _, _, _, d = jax.jit(jax.vmap(DOM.step, in_axes=(0, 0, None, None)))(keys, s2, 0, params())
    assert not bool(jnp.any(d))


def test_local_move_perceive_validated():
    s = make_state(act=M.INSPECT, pose=M.COMPARTMENT, out=M.OK, ok=(0, 1), insp=(0, 1))
    keys = jax.random.split(jax.random.PRNGKey(9), 20_000)
    z_real = M.obs_index(M.INSPECT, M.COMPARTMENT, M.OK)
    _, ok = jax.jit(jax.vmap(DOM.local_move, in_axes=(0, None, None, None, None)))(
        keys, s, 0, z_real, params())
    _, ok_bad = jax.jit(jax.vmap(DOM.local_move, in_axes=(0, None, None, None, None)))(
        keys, s, 0, 39, params())
    assert 0.0 < float(ok.mean()) < 1.0
    assert float(ok_bad.mean()) < float(ok.mean())


def test_pgs_and_incremental_delta():
    s = make_state(needed=(1, 0, 0, 0, 0, 0), present=(1, 0, 0, 1, 0, 0))
    assert float(DOM.pgs(s, params())) == 1.0 - 1.0        # needed&present +1, unneeded -1
    s = make_state(needed=(0, 1, 0, 0, 0, 0))
    after = s.at[M.PRESENT0 + 1].set(1)
    assert float(DOM.pgs_delta(s, 2, after, params())) == 1.0    # true diff would be +2
    assert float(DOM.pgs_delta(s, 0, s, params())) == 0.0
    assert float(DOM.pgs_delta(after, 2, after, params())) == -1.0   # re-delivery
    assert float(DOM.pgs_delta(s, 4, s.at[M.PRESENT0 + 3].set(1), params())) == -1.0
    c = DOM.apply_features(s, jnp.array([True, False, True, True, True, True]))
    assert np.asarray(DOM.pgs_candidates(c, params())).tolist() == [
        True, True, False, True, True, True, True]


# ---- the table-driven tick against the rules as written ---------------------------------
def random_states(n, seed):
    """n packed states with every field drawn uniformly over its range."""
    rng = np.random.default_rng(seed)
    s = np.zeros((n, M.STATE_SIZE), np.int32)
    s[:, M.ACT] = rng.integers(0, 5, n)
    s[:, M.POSE] = rng.integers(0, 2, n)
    s[:, M.OUT] = rng.integers(0, 4, n)
    s[:, M.OK0:] = rng.integers(0, 2, (n, M.STATE_SIZE - M.OK0))
    return jnp.asarray(s)


def rules_tick(u, f, e):
    coins = (u[0] < 0.5, u[0] < e, u[1] < e)
    g, done, _ = M.Maintenance._tick_rules(coins, f)
    return g, done


def rules_step(u, s, action, p):
    """docs/models.md#maintenance-initial-state to #maintenance-actions-and-step written
    out with the rules (loops and fields, no table)."""
    f0 = DOM.unpack(s)
    is_bring = action > M.PERCEIVE
    j = jnp.clip(action - 1, 0, 5)
    cost = jnp.asarray(M.FETCH_COST)[j]
    ut = u[:12].reshape(6, 2)
    z_perc, out_perc = DOM._perceive(u[12:], f0, p)
    r = jnp.where(is_bring, 0.0, -0.5 - 2.0 * (out_perc == M.FAIL))

    def travel(t, c):      # a loop: the rules unrolled five times compile for minutes
        f, r = c
        ticked, _ = rules_tick(ut[t], f, p["expertise"])
        on = is_bring & (t < cost)
        f = jax.tree.map(lambda a, b: jnp.where(on, a, b), ticked, f)
        missing = jnp.sum((f["needed"] == 1) & (f["present"] == 0)).astype(jnp.float32)
        return f, r - jnp.where(on, 2.0 * missing, 0.0)

    f, r = jax.lax.fori_loop(0, M.MAX_TRAVEL, travel, (f0, r))
    was_present, needed_j = f["present"][j] == 1, f["needed"][j] == 1
    r = r + jnp.where(is_bring, jnp.where(was_present, -10.0, jnp.where(needed_j, 5.0, -10.0)),
                      0.0)
    f = dict(f, present=jnp.where(is_bring & (jnp.arange(6) == j), 1, f["present"]))
    f, done = rules_tick(ut[6], f, p["expertise"])
    r = r + jnp.where(done, 10.0, 0.0)
    z = jnp.where(is_bring, M.BRING_OBS, z_perc)
    return DOM.pack(f), z, r, done


def test_compact_state_round_trip():
    s = random_states(5000, 0)
    back = jax.vmap(lambda x: DOM.pack(M.expand(M.compact(DOM.unpack(x)),
                                                DOM.unpack(x)["active"])))(s)
    assert np.array_equal(np.asarray(back), np.asarray(s))


@pytest.mark.parametrize("e", [0.5, 0.75, 0.3, 0.95])
def test_table_tick_equals_rules(e):
    # Every (act, pose, out, ok, insp, present[0..2]) with random other fields, each with
    # uniforms covering all three coins' outcomes.
    n = 40_000
    s = random_states(n, 1)
    u = jax.random.uniform(jax.random.PRNGKey(2), (n, 2))
    p = params(e)
    table = jax.jit(jax.vmap(lambda u, s: DOM.worker_tick(u, s, p)))(u, s)
    rules = jax.jit(jax.vmap(lambda u, s: (lambda g, d: (DOM.pack(g), d))(
        *rules_tick(u, DOM.unpack(s), p["expertise"]))))(u, s)
    for a, b in zip(table, rules):
        assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("e", [0.5, 0.9])
def test_step_equals_rules_step(e):
    n = 40_000
    s = random_states(n, 3)
    u = jax.random.uniform(jax.random.PRNGKey(4), (n, DOM.STEP_UNIFORMS))
    a = jnp.asarray(np.random.default_rng(5).integers(0, 7, n), jnp.int32)
    p = params(e)
    ours = jax.jit(jax.vmap(lambda u, s, a: DOM._step(u, s, a, p)))(u, s, a)
    ref = jax.jit(jax.vmap(lambda u, s, a: rules_step(u, s, a, p)))(u, s, a)
    for x, y in zip(ours, ref):
        assert np.array_equal(np.asarray(x), np.asarray(y))


_COUNT_TABLE_COMPILES = """
import jax, jax.monitoring, jax.numpy as jnp
import domains.maintenance as M
compiles = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, secs, **kw: compiles.append(event)
    if event == "/jax/core/compile/backend_compile_duration" else None)
first = jax.jit(lambda x: x + jnp.asarray(M.tick_table())[x])(3)
assert int(first) == 3 + int(M.tick_table()[3])
print(len(compiles))
"""


def test_tick_table_builds_with_one_compile_inside_a_trace():
    """The table is asked for while a planner program is traced; it is built by one
    compiled program run outside that trace, not op by op (about 35 eager kernels, a
    second of every cold process). A fresh interpreter, so that no earlier test's
    kernels are in JAX's memory. (Its entries against the rules: test_table_tick_equals_rules
    and test_step_equals_rules_step.) Under jax.disable_jit it is built op by op, as before."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run([sys.executable, "-c", _COUNT_TABLE_COMPILES], cwd=root,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) == 2, out.stdout   # the table's program, the jit
    M.tick_table.cache_clear()
    with jax.disable_jit():
        plain = M.tick_table()
    M.tick_table.cache_clear()
    np.testing.assert_array_equal(plain, M.tick_table())
