"""TabularDomain (airec_jax/model/tabular.py): validation with one clear message per
mistake, equality and hashing by digest, sampling that follows the tables, the tabular
Tiger (examples/tabular_tiger.py) equal to the hand-written one draw for draw, and planners
against the exact values of value iteration over its beliefs (tests/model/exact_pomdp.py)."""
import pickle

import jax
import numpy as np
import pytest

import airec_jax
from airec_jax.options import ConfigError
from domains.tiger import Tiger
from examples.tabular_tiger import TIGER, tables, tabular_tiger
from tests.helpers import within
from tests.model.exact_pomdp import belief_value

# The exact values of the tabular Tiger (gamma 0.95, 100 real steps), by value iteration
# over its reachable beliefs: the uniform policy's equals the closed form -91 / (3 - gamma)
# (V = (1/3)(-1 + gamma V) + (1/3)(10) + (1/3)(-100)), which checks the solver.
V_UNIFORM = belief_value(TIGER, "uniform")
V_OPTIMAL = belief_value(TIGER)


def small(**over):
    """A 2-state, 2-action, 3-observation problem with stochastic tables."""
    args = dict(
        transition=[[[0.7, 0.3], [0.2, 0.8]], [[0.5, 0.5], [0.0, 1.0]]],
        observation=[[[0.6, 0.3, 0.1], [0.1, 0.2, 0.7]], [[1.0, 0.0, 0.0], [0.25, 0.5, 0.25]]],
        reward=[[1.0, -2.0], [0.5, 3.0]], initial=[0.4, 0.6])
    args.update(over)
    return airec_jax.TabularDomain(**args)


def test_the_exact_values():
    assert V_UNIFORM == pytest.approx(-91.0 / 2.05, abs=1e-9)
    # Optimal: listen until the net count of agreeing listens reaches 2, then open; the
    # value rises with the horizon to its 100-step value.
    assert belief_value(TIGER, horizon=1) == -1.0                # listen
    assert belief_value(TIGER, horizon=2) == pytest.approx(-1.95)
    assert V_OPTIMAL == pytest.approx(3.7701893, abs=1e-6)
    assert belief_value(TIGER, horizon=50) <= V_OPTIMAL


def test_check_domain_sizes_and_attributes():
    airec_jax.check_domain(TIGER)
    airec_jax.check_domain(small())
    assert (TIGER.num_states, TIGER.num_actions, TIGER.num_obs, TIGER.state_size) == \
        (3, 3, 2, 1)
    assert TIGER.reward_range == 110.0 == Tiger().reward_range        # max - min reward
    assert TIGER.discount == Tiger().discount and TIGER.max_steps == Tiger().max_steps
    assert small().name == "tabular" and small().reward_range == 5.0
    assert TIGER.intention_variables == (("state", ("tiger left", "tiger right", "done")),)
    assert small().intention_variables == ()


def test_equal_tables_share_one_planner_and_different_ones_do_not():
    a, b = tabular_tiger(), tabular_tiger()
    assert a == b and hash(a) == hash(b) and a.digest == b.digest
    T, O, R, b0, term = tables()
    same = airec_jax.TabularDomain(T.tolist(), O, R, b0, terminal=term.astype(int),
                                   name="tabular_tiger",
                                   action_names=("listen", "open left", "open right"),
                                   state_names=("tiger left", "tiger right", "done"))
    assert same == a                    # lists, ints: the same tables
    for other in (tabular_tiger(accuracy=0.8), tabular_tiger(discount=0.9),
                  tabular_tiger(max_steps=50),
                  airec_jax.TabularDomain(T, O, R + 1e-9, b0, terminal=term,
                                          name="tabular_tiger",
                                          action_names=TIGER.action_names,
                                          state_names=TIGER.state_names)):
        assert other != a and other.digest != a.digest
    assert len({a, b, tabular_tiger(accuracy=0.8)}) == 2
    again = pickle.loads(pickle.dumps(a))        # e.g. to a Ray worker
    assert again == a and np.array_equal(again.transition, a.transition)
    with pytest.raises(ValueError):
        a.transition[0, 0, 0] = 0.5              # the tables are read-only
    # One compiled planner serves equal tables: the executable cache key is equal.
    from airec_jax.play.runner import executable_key
    assert executable_key(a, sims=8, episodes=2) == executable_key(b, sims=8, episodes=2)


@pytest.mark.parametrize("over, words", [
    (dict(transition=[[0.5, 0.5]]), ["transition must be an array [S, A, S']", "(1, 2)"]),
    (dict(transition=[[[0.5, 0.3, 0.2]] * 2] * 2), ["transition", "S' = S", "(2, 2, 3)"]),
    (dict(transition=[[[0.7, 0.4], [0.2, 0.8]], [[0.5, 0.5], [0.0, 1.0]]]),
     ["every row of transition", "sum to 1", "[s=0, a=0]", "1.1"]),
    (dict(transition=[[[1.2, -0.2], [0.2, 0.8]], [[0.5, 0.5], [0.0, 1.0]]]),
     ["transition must be non-negative", "[s=0, a=0, s'=1]"]),
    (dict(transition=[[[np.nan, 1.0], [0.2, 0.8]], [[0.5, 0.5], [0.0, 1.0]]]),
     ["transition must hold finite numbers"]),
    (dict(observation=[[[0.6, 0.4], [0.1, 0.9]]]), ["observation must have shape [A, S', Z]",
                                                    "[2, 2, Z]", "(1, 2, 2)"]),
    (dict(observation=[[[0.6, 0.3, 0.2], [0.1, 0.2, 0.7]], [[1, 0, 0], [0.25, 0.5, 0.25]]]),
     ["every row of observation", "[a=0, s'=0]"]),
    (dict(reward=[1.0, 2.0]), ["reward must be an array [S, A]", "(2,)"]),
    (dict(reward=[[1.0, 2.0, 3.0], [0, 0, 0]]), ["reward must have shape [S, A] = [2, 2]"]),
    (dict(initial=[0.5, 0.6]), ["every row of initial", "the only row", "1.1"]),
    (dict(initial=[1.0]), ["initial must have shape [S] = [2]"]),
    (dict(discount=0.0), ["discount must be a number in (0, 1]", "0.0"]),
    (dict(discount=1.5), ["discount must be a number in (0, 1]"]),
    (dict(max_steps=0), ["max_steps must be a positive integer"]),
    (dict(max_steps=2.5), ["max_steps must be a positive integer"]),
    (dict(terminal=[True]), ["terminal must be None or [S] = [2] booleans"]),
    (dict(terminal=[False, True]), ["initial must give terminal states no probability",
                                     "state 1"]),
    (dict(action_names=("a",)), ["action_names must name all 2 actions"]),
    (dict(reward_range=-1.0), ["reward_range must be a positive finite number"]),
])
def test_bad_tables_are_one_clear_error(over, words):
    with pytest.raises(ConfigError) as e:
        small(**over)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_wrong_types_are_type_errors():
    with pytest.raises(TypeError, match="transition must be an array of numbers"):
        small(transition=[[["a", "b"]]])
    with pytest.raises(TypeError, match="reward must be an array"):
        small(reward="none")
    with pytest.raises(TypeError, match="state_names must be a sequence of 2 strings"):
        small(state_names="ab")


def test_rows_within_tolerance_are_renormalised():
    d = small(initial=[0.4, 0.6 + 5e-7])
    assert d.initial.sum() == pytest.approx(1.0, abs=1e-15)
    assert d.initial[0] == pytest.approx(0.4 / (1 + 5e-7), abs=1e-15)
    with pytest.raises(ConfigError, match=r"sums to 1\.0000"):
        small(initial=[0.4, 0.6 + 2e-6])


def test_draws_follow_the_tables():
    """init_state, step and local_move's empirical frequencies against the tables
    (100k draws: every frequency within 5 standard errors)."""
    d = small()
    n = 100_000
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    p = d.make_params()

    def close(freq, prob):
        se = np.sqrt(prob * (1 - prob) / n) + 1e-12
        assert np.all(np.abs(freq - prob) <= 5 * se + 1e-9), (freq, prob)

    s0 = np.asarray(jax.jit(jax.vmap(lambda k: d.init_state(k, p)))(keys))[:, 0]
    close(np.bincount(s0, minlength=2) / n, d.initial)
    for s in range(2):
        for a in range(2):
            st = np.full((n, 1), s, np.int32)
            s2, z, r, done = jax.jit(jax.vmap(lambda k, x: d.step(k, x, a, p)))(keys, st)
            s2, z = np.asarray(s2)[:, 0], np.asarray(z)
            close(np.bincount(s2, minlength=2) / n, d.transition[s, a])
            joint = np.bincount(s2 * 3 + z, minlength=6).reshape(2, 3) / n
            close(joint, d.transition[s, a][:, None] * d.observation[a])
            assert np.all(np.asarray(r) == np.float32(d.reward[s, a]))
            assert not np.asarray(done).any()
    # local_move from s = 0 with action 1 and observation 2: accepted particles are
    # distributed as P(s' | s, a, z), and accepted as often as P(z | s, a).
    st = np.zeros((n, 1), np.int32)
    s2, ok = jax.jit(jax.vmap(lambda k, x: d.local_move(k, x, 1, 2, p)))(keys, st)
    s2, ok = np.asarray(s2)[:, 0], np.asarray(ok)
    post = d.transition[0, 1] * d.observation[1][:, 2]
    close(np.array([ok.mean()]), np.array([post.sum()]))
    acc = ok.sum()
    freq = np.bincount(s2[ok], minlength=2) / acc
    se = np.sqrt(post / post.sum() * (1 - post / post.sum()) / acc)
    assert np.all(np.abs(freq - post / post.sum()) <= 5 * se), (freq, post / post.sum())


def test_a_zero_probability_outcome_is_never_drawn():
    d = small(observation=[[[0.6, 0.4, 0.0], [0.0, 0.2, 0.8]],
                           [[1.0, 0.0, 0.0], [0.25, 0.5, 0.25]]])
    keys = jax.random.split(jax.random.PRNGKey(0), 20_000)
    st = np.ones((20_000, 1), np.int32)
    _, z, _, _ = jax.vmap(lambda k, x: d.step(k, x, 0, {}))(keys, st)
    s2 = np.asarray(jax.vmap(lambda k, x: d.step(k, x, 0, {})[0])(keys, st))[:, 0]
    assert not np.any((np.asarray(z) == 0) & (s2 == 1))      # O[0, 1, 0] = 0


def test_tabular_tiger_steps_as_the_hand_written_one():
    """Every state, action and key: the same next tiger side, observation, reward and
    end; the local move accepts the same particles."""
    tiger, p_t, p_tab = Tiger(), Tiger().make_params(), TIGER.make_params()
    keys = jax.random.split(jax.random.PRNGKey(1), 4096)
    for side in (0, 1):
        st = np.full((4096, 1), side, np.int32)
        for a in range(3):
            x = jax.vmap(lambda k, s: tiger.step(k, s, a, p_t))(keys, st)
            y = jax.vmap(lambda k, s: TIGER.step(k, s, a, p_tab))(keys, st)
            assert np.array_equal(x[1], y[1]) and np.array_equal(x[2], y[2])
            assert np.array_equal(x[3], y[3])
            if a == 0:                       # the tiger stays (opening: state "done")
                assert np.array_equal(x[0], y[0])
            for z in (0, 1):
                lx = jax.vmap(lambda k, s: tiger.local_move(k, s, a, z, p_t))(keys, st)
                ly = jax.vmap(lambda k, s: TIGER.local_move(k, s, a, z, p_tab))(keys, st)
                if a == 0:
                    assert np.array_equal(lx[0], ly[0]) and np.array_equal(lx[1], ly[1])
                else:   # opening ends the episode: no local move follows; z = 0 only
                    assert np.array_equal(np.asarray(ly[1]), np.full(4096, z == 0))
        s0 = jax.vmap(lambda k: tiger.init_state(k, p_t))(keys)
        assert np.array_equal(s0, jax.vmap(lambda k: TIGER.init_state(k, p_tab))(keys))


def test_tabular_tiger_plays_the_hand_written_tigers_episodes():
    hand = airec_jax.evaluate("tiger", sims=64, episodes=16, seed=0)
    tab = airec_jax.evaluate(TIGER, sims=64, episodes=16, seed=0)
    for k in ("actions", "observations", "rewards", "root_visits", "q_values",
              "belief_size", "reinvigorated", "discounted_return", "steps", "terminal",
              "belief_empty"):
        assert np.array_equal(hand.records[k], tab.records[k]), k
    assert tab.episode_returns.std() > 0


def test_random_on_the_tables_has_the_exact_uniform_value():
    ev = airec_jax.evaluate(TIGER, planner="random", sims=32, episodes=400, seed=5)
    ok, mean, se = within(ev.episode_returns, V_UNIFORM)
    assert ok, (mean, se, V_UNIFORM)


@pytest.mark.slow
def test_pomcp_on_the_tables_reaches_the_exact_optimal_value():
    """POMCP at 4096 sims over 400 episodes against the exact optimum of the 100-step
    tabular Tiger (3.770), within 3 SE (about 2.2). Measured: 3.97 +- 0.72 at 4096 sims
    (seed 0); at 1024 sims it is -1.39 +- 1.45, 3.6 SE below, which this test refuses:
    the budget is large enough and the tolerance tight enough to tell."""
    ev = airec_jax.evaluate(TIGER, sims=4096, episodes=400, seed=0)
    ok, mean, se = within(ev.episode_returns, V_OPTIMAL, k=3.0)
    assert ok, (mean, se, V_OPTIMAL)


def test_tables_from_the_cli_and_a_sweep_by_factory_and_by_instance(tmp_path):
    import json

    from tests.helpers import airec_in_process, assert_one_line_cli_error, sweep_args
    want = airec_jax.evaluate(TIGER, sims=16, episodes=4, seed=0).episode_returns.tolist()
    for ref in ("examples.tabular_tiger:tabular_tiger", "examples.tabular_tiger:TIGER"):
        out = tmp_path / (ref.rsplit(":", 1)[1] + ".json")
        res = airec_in_process("run", "--domain", ref, "--sims", "16", "--episodes", "4",
                               "--json", str(out))
        assert res.returncode == 0, res.stderr
        rec = json.loads(out.read_text())
        assert rec["domain"] == ref and rec["episode_returns"] == want
    cfg = tmp_path / "s.toml"
    cfg.write_text('episodes = 4\nseed = 0\n[[problem]]\n'
                   'domain = "examples.tabular_tiger:tabular_tiger"\n'
                   'planners = ["pomcp"]\nsims = [16]\n')
    res = airec_in_process(*sweep_args(cfg, tmp_path / "sw"))
    assert res.returncode == 0, res.stderr
    (cell,) = (tmp_path / "sw" / "cells").glob("*.json")
    # The file name holds no ':' (not allowed on every file system); the record keeps
    # the reference, and a second sweep finds the cell done.
    assert cell.name == "examples.tabular_tiger_tabular_tiger-default-pomcp-16.json"
    assert json.loads(cell.read_text())["episode_returns"] == want
    assert json.loads(cell.read_text())["domain"] == "examples.tabular_tiger:tabular_tiger"
    before = cell.read_bytes()
    res = airec_in_process(*sweep_args(cfg, tmp_path / "sw"))
    assert res.returncode == 0 and "already finished" in res.stdout + res.stderr, res.stderr
    assert cell.read_bytes() == before
    # a factory that fails, or returns something else: one line naming the domain
    mod = tmp_path / "badtables.py"
    mod.write_text("import airec_jax\n"
                   "def broken():\n"
                   "    return airec_jax.TabularDomain([[[1.0]]], [[[1.0]]], [[0.0]], [2.0])\n"
                   "def not_a_domain():\n    return 3\n")
    import sys
    sys.path.insert(0, str(tmp_path))
    try:
        res = airec_in_process("run", "--domain", "badtables:broken", "--episodes", "2")
        assert_one_line_cli_error(res, ["badtables:broken", "factory",
                                        "every row of initial"])
        res = airec_in_process("run", "--domain", "badtables:not_a_domain")
        assert_one_line_cli_error(res, ["not_a_domain()", "must return a Domain", "int"])
    finally:
        sys.path.remove(str(tmp_path))
