"""The random baseline (``--planner random``): no search, a uniformly random legal action
each real step from the episode's own keys, the rejection belief update; reproducible,
equal on every runner, and refused with one clear message where it cannot apply."""
import os

import numpy as np
import pytest

import airec_jax
from airec_jax.config import ConfigError, PlannerConfig
from airec_jax.play.batch import batch_keys
from airec_jax.play.lockstep import run_batch_lockstep
from airec_jax.play.reference import run_batch_reference
from airec_jax.play.runner import batched_params, build
from tests.chain_domain import CHAIN
from tests.helpers import within

SIMS, EPISODES = 32, 200

# Tiger under the uniform policy (gamma 0.95): V = (1/3)(-1 + gamma V) + (1/3)(10) +
# (1/3)(-100), so V = -91 / (3 - gamma); the 100-step cap changes it by < 1e-15.
TIGER_RANDOM_VALUE = -91.0 / (3.0 - 0.95)


@pytest.fixture(scope="module")
def tiger_random():
    return airec_jax.evaluate("tiger", planner="random", sims=SIMS, episodes=EPISODES,
                              seed=0)


def test_random_on_tiger_has_the_uniform_policys_value(tiger_random):
    ev = tiger_random
    ok, mean, se = within(ev.episode_returns, TIGER_RANDOM_VALUE)
    assert ok, (mean, se, TIGER_RANDOM_VALUE)
    # every action about a third of the time (first steps: 200 draws, 4.5 SE bands)
    first = ev.actions[:, 0]
    for a in range(3):
        assert abs(np.mean(first == a) - 1 / 3) < 4.5 * (2 / 9 / EPISODES) ** 0.5, a
    assert int(ev.records["root_visits"].sum()) == 0          # no search at all
    s = ev.summary()
    assert s["planner"] == "random" and s["config"]["belief_update"] == "rejection"
    assert s["sims_per_second"] == 0.0
    # the belief is still updated: after a listen it holds particles that heard it
    assert (ev.records["belief_size"][ev.episode_steps > 1][:, 1] > 0).all()


def test_random_is_reproducible_and_equal_on_every_runner(tiger_random):
    again = airec_jax.evaluate("tiger", planner="random", sims=SIMS, episodes=EPISODES,
                               seed=0, lanes=3)
    assert np.array_equal(again.episode_returns, tiger_random.episode_returns)
    assert np.array_equal(again.actions, tiger_random.actions)
    other = airec_jax.evaluate("tiger", planner="random", sims=SIMS, episodes=EPISODES,
                               seed=1)
    assert not np.array_equal(other.actions, tiger_random.actions)
    spec, cfg, knobs = build("tiger", None, "random", SIMS)
    n = 24
    keys = batch_keys(0, np.arange(n))
    params = batched_params(spec.domain, spec.params, n)
    for run in (run_batch_reference, run_batch_lockstep):
        res = run(spec.domain, cfg, keys, params, knobs)
        assert np.array_equal(np.asarray(res.actions), tiger_random.actions[:n]), run
        assert np.array_equal(np.asarray(res.discounted_return),
                              tiger_random.episode_returns[:n].astype(np.float32)), run


def test_random_takes_only_legal_actions():
    # Chain: both actions legal at t = 0, only action 0 afterwards; returns 1 or 3 on
    # the first step, then 2 + 0.5 * 4 + 0.25 * 8 discounted by 0.5: 4 or 6.
    ev = airec_jax.evaluate(CHAIN, planner="random", sims=SIMS, episodes=64, seed=0)
    steps = ev.episode_steps
    assert (steps == 4).all()
    assert (ev.actions[:, 1:4] == 0).all()
    assert set(ev.actions[:, 0].tolist()) == {0, 1}
    assert set(ev.episode_returns.tolist()) == {4.0, 6.0}


def test_random_planner_api():
    planner = airec_jax.Planner("tiger", planner="random", sims=SIMS, particles=2048)
    belief = planner.initial_belief(seed=0)
    actions = {planner.plan(belief, seed=s).action for s in range(30)}
    assert actions == {0, 1, 2}
    plan = planner.plan(belief, seed=4)
    assert plan.root_visits == 0 and np.isnan(plan.q_values).all()
    assert plan.action == planner.plan(belief, seed=4).action
    # the rejection update needs no plan: hearing the tiger left makes left likelier
    b = planner.update(belief, 0, 0, seed=2)
    left = (b.particles[:, 0] == 0).mean()
    assert b.count >= 2048 and 0.8 < left < 0.9, (b.count, left)   # 0.85 +- 5 SE


def test_random_bad_input_is_one_clear_error():
    with pytest.raises(ConfigError, match="planner random has no search tree.*"
                                          "belief_update 'rejection'"):
        airec_jax.evaluate("tiger", planner="random", sims=SIMS, episodes=2,
                           belief_update="tree")
    with pytest.raises(ConfigError, match="planner random has no search: shaping"):
        PlannerConfig(planner="random", belief_update="rejection", shaping=True)
    with pytest.raises(ConfigError, match="planner must be one of pomcp, pgs, rage, random"):
        airec_jax.evaluate("tiger", planner="randomly", sims=SIMS, episodes=2)
    # no relevance hooks needed: Tiger has none, and random runs there
    assert not PlannerConfig(planner="random", belief_update="rejection").needs_relevance


def test_random_from_the_cli_and_a_sweep(tiger_random, tmp_path):
    import json

    from airec_jax.experiments import plots
    from tests.helpers import airec_in_process, assert_one_line_cli_error, sweep_args
    out = tmp_path / "r.json"
    res = airec_in_process("run", "--domain", "tiger", "--planner", "random", "--sims",
                           str(SIMS), "--episodes", str(EPISODES), "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "(0 sims/s)" in res.stdout
    rec = json.loads(out.read_text())
    assert rec["planner"] == "random" and rec["git_commit"] and rec["command"]
    assert rec["episode_returns"] == tiger_random.episode_returns.tolist()

    cfg = tmp_path / "s.toml"
    cfg.write_text(f'episodes = {EPISODES}\nseed = 0\n[[problem]]\ndomain = "tiger"\n'
                   f'planners = ["pomcp", "random"]\nsims = [{SIMS}]\n')
    res = airec_in_process(*sweep_args(cfg, tmp_path / "sw"))
    assert res.returncode == 0, res.stderr
    cell = json.loads((tmp_path / "sw" / "cells" / f"tiger-default-random-{SIMS}.json")
                      .read_text())
    assert cell["episode_returns"] == rec["episode_returns"]
    assert (tmp_path / "sw" / "cells" / f"tiger-default-pomcp-{SIMS}.json").is_file()
    written = plots.make_all(str(tmp_path / "sw"), None)
    assert [os.path.basename(p) for p in written] == ["tiger_default.png", "table1.md"]
    assert "| Random |" in (tmp_path / "sw" / "table1.md").read_text()

    res = airec_in_process("run", "--domain", "tiger", "--planner", "random",
                           "--belief-update", "tree", "--sims", "8", "--episodes", "2")
    assert_one_line_cli_error(res, ["planner random has no search tree", "rejection"])


def test_bench_has_no_search_of_random_to_time():
    from tests.helpers import airec_in_process, assert_one_line_cli_error
    res = airec_in_process("bench", "--domain", "tiger", "--planner", "random", "--mode",
                           "search", "--sims", "8", "--episodes", "1")
    assert_one_line_cli_error(res, ["planner 'random' has no search to time",
                                    "--mode episodes"])
