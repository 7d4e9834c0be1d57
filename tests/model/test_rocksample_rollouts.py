"""Preferred-action rollouts (the hook, the option) and RockSample's evidence, preferred
actions and PGS (docs/models.md#rocksample), pinned against the authors' C++
(rocksample.cpp: GeneratePreferred, GenerateLegal, PGS, PGS_RO), read by hand."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import airec_jax
from airec_jax.config import ConfigError, PlannerConfig
from airec_jax.model.domain import DomainCheckError, check_domain
from domains.rocksample import (CHECK0, COLLECTED_BAD, COLLECTED_GOOD, COUNT, EAST,
                                LOGODDS_HALF_ENTROPY, MEASURED, OBS_BAD, OBS_GOOD, Q0,
                                SAMPLE, X, Y, RockSample, check_efficiency)
from domains.tiger import Tiger
from tests.helpers import (airec_in_process, assert_lookahead_is_the_default,
                           assert_one_line_cli_error, random_play_states)

RS = RockSample(7, 8)
P = RS.make_params()
K = RS.k
CHECK = lambda i: CHECK0 + i          # noqa: E731


def names(mask):
    return {RS.action_names[i] for i in np.flatnonzero(np.asarray(mask))}


def state(x, y, quality=(0,) * 8, collected=None, count=None, measured=None,
          logodds=None):
    """A hand-built RockSample(7,8) state."""
    s = np.zeros(RS.state_size, np.int32)
    s[X], s[Y] = x, y
    s[Q0:Q0 + K] = quality
    for block, v in ((1, collected), (COUNT, count), (MEASURED, measured)):
        if v is not None:
            s[Q0 + block * K:Q0 + (block + 1) * K] = v
    if logodds is not None:
        s[Q0 + 4 * K:] = np.asarray(logodds, np.float32).view(np.int32)
    return jnp.asarray(s)


def pref(s):
    return names(jax.jit(RS.preferred_actions)(s, P))


# ---- the hook's default -----------------------------------------------------------------
def test_preferred_actions_default_to_the_legal_ones():
    from domains.maintenance import Maintenance
    for dom in (Tiger(), Maintenance()):
        p = dom.make_params()
        s = dom.init_state(jax.random.PRNGKey(0), p)
        np.testing.assert_array_equal(dom.preferred_actions(s, p), dom.legal_actions(s, p))


def test_preferred_rollouts_equal_uniform_ones_where_the_hook_is_the_default():
    """The default set is the legal set, drawn with the same key as uniform: the same
    episodes, bit for bit."""
    kw = dict(sims=32, episodes=2, seed=0)
    a = airec_jax.evaluate("tiger", rollout="preferred", **kw).summary()
    b = airec_jax.evaluate("tiger", **kw).summary()
    assert a["episode_returns"] == b["episode_returns"]
    assert a["config"]["rollout"] == "preferred" and b["config"]["rollout"] == "uniform"


# ---- RockSample's evidence ------------------------------------------------------------------
def test_evidence_counts_after_a_sequence_of_checks():
    """Good and bad readings move count by +-1, measured by 1, logodds by
    +-ln(eta / (1 - eta)) at the robot's distance; the position and qualities as before."""
    s = RS.init_state(jax.random.PRNGKey(0), P)
    seen = {i: [] for i in range(K)}
    step = jax.jit(RS.step)
    for t, a in enumerate([CHECK(0), CHECK(0), CHECK(3), EAST, CHECK(0), CHECK(7)]):
        xy = (int(s[X]), int(s[Y]))
        s2, z, _, _ = step(jax.random.PRNGKey(10 + t), s, a, P)
        if a >= CHECK0:
            i = a - CHECK0
            rx, ry = RS.rocks[i]
            seen[i].append((int(z), math.dist(xy, (rx, ry))))
        s = s2
    ev = RS.evidence(s)
    for i in range(K):
        good = sum(z == OBS_GOOD for z, _ in seen[i])
        bad = sum(z == OBS_BAD for z, _ in seen[i])
        assert int(ev["count"][i]) == good - bad and int(ev["measured"][i]) == good + bad
        lo = sum((1 if z == OBS_GOOD else -1)
                 * math.log(float(check_efficiency(jnp.float32(d)))
                            / (1 - float(check_efficiency(jnp.float32(d)))))
                 for z, d in seen[i])
        assert float(ev["logodds"][i]) == pytest.approx(lo, rel=1e-5, abs=1e-6)
    assert [int(m) for m in ev["measured"]] == [3, 0, 0, 1, 0, 0, 0, 1]
    assert (int(s[X]), int(s[Y])) == (1, 3)
    np.testing.assert_array_equal(s[Q0:Q0 + K], RS.init_state(jax.random.PRNGKey(0), P)[Q0:Q0 + K])


def test_a_perfect_reading_and_sampling():
    """A check standing on the rock is perfect (eta = 1): logodds +-inf. A sample marks
    the rock collected as it was (good: and it turns bad); checks of a collected rock
    change nothing."""
    s = state(2, 0, quality=(1, 0, 0, 0, 0, 0, 0, 0))       # on rock 0, good
    s, z, _, _ = RS.step(jax.random.PRNGKey(0), s, CHECK(0), P)
    assert int(z) == OBS_GOOD and float(RS.evidence(s)["logodds"][0]) == math.inf
    s, _, r, _ = RS.step(jax.random.PRNGKey(1), s, SAMPLE, P)
    ev = RS.evidence(s)
    assert float(r) == 10.0 and int(s[Q0]) == 0 and int(ev["collected"][0]) == COLLECTED_GOOD
    s2, _, _, _ = RS.step(jax.random.PRNGKey(2), s, CHECK(0), P)
    np.testing.assert_array_equal(s2, s)
    s = state(0, 1)                                           # on rock 1, bad
    s, _, r, _ = RS.step(jax.random.PRNGKey(3), s, SAMPLE, P)
    assert float(r) == -10.0 and int(RS.evidence(s)["collected"][1]) == COLLECTED_BAD


def test_local_move_records_the_real_observation():
    """The step inside local_move draws its own reading; the evidence is the real one."""
    s0 = RS.init_state(jax.random.PRNGKey(0), P)
    lm = jax.jit(jax.vmap(RS.local_move, in_axes=(0, None, None, None, None)))
    for obs in (OBS_GOOD, OBS_BAD):
        s, _ = lm(jax.random.split(jax.random.PRNGKey(5), 64), s0, CHECK(2), obs, P)
        ev = jax.vmap(RS.evidence)(s)
        sign = 1 if obs == OBS_GOOD else -1
        assert np.all(ev["count"][:, 2] == sign) and np.all(ev["measured"][:, 2] == 1)
        assert len(set(np.asarray(ev["logodds"][:, 2]).tolist())) == 1


# ---- preferred actions (C++ ROCKSAMPLE::GeneratePreferred, rolloutKnowledge 2) --------
CHECKS = {f"check {i}" for i in range(K)}


@pytest.mark.parametrize("case, s, expected", [
    # The start (0, 3), no readings: north (rocks 4-7 lie north), east, south (rocks 0-2),
    # no west (x = 0), every check.
    ("start", state(0, 3), {"north", "east", "south"} | CHECKS),
    # On rock 1 (0, 1), not collected, one more good than bad reading: sample, alone.
    ("sample", state(0, 1, count=(0, 1, 0, 0, 0, 0, 0, 0), measured=(0, 1, 0, 0, 0, 0, 0, 0),
                     logodds=(0, 1.5, 0, 0, 0, 0, 0, 0)), {"sample"}),
    # Every rock has more bad than good readings: east, alone.
    ("all bad", state(3, 3, count=(-1,) * 8, measured=(1,) * 8, logodds=(-1,) * 8),
     {"east"}),
    # Only rock 7 (1, 6) not bad (count 0): north and east from (0, 3); the checks of
    # every rock with |count| < 2, fewer than 5 readings and P(good) not 0 or 1.
    ("rock 7 left", state(0, 3, count=(-1,) * 7 + (0,), measured=(1,) * 7 + (0,),
                          logodds=(-1,) * 7 + (0,)), {"north", "east"} | CHECKS),
    # As the start, with rock 2 read 5 times, rock 3 at count 2, rock 4 perfectly read
    # good (P = 1) and rock 5 collected (no check of any of them, and rock 5 no longer
    # draws the robot anywhere).
    ("check limits", state(0, 3, collected=(0, 0, 0, 0, 0, COLLECTED_GOOD, 0, 0),
                           count=(0, 0, 1, 2, 1, 0, 0, 0), measured=(0, 0, 5, 2, 1, 0, 0, 0),
                           logodds=(0, 0, 0.5, 3.0, math.inf, 0, 0, 0)),
     {"north", "east", "south"} | (CHECKS - {"check 2", "check 3", "check 4", "check 5"})),
    # North edge (y = 6) with rocks only north-or-level: no north move (y + 1 = 7 is off
    # the grid); rock 7 (1, 6) lies west of (3, 6); rocks 0-6 bad.
    ("edge", state(3, 6, count=(-1,) * 7 + (0,), measured=(1,) * 8, logodds=(-1,) * 8),
     {"west"} | CHECKS),
    # Standing on the only interesting rock (rock 6 at (5, 5), count 0, 5 readings),
    # every other rock at count -2: no sample (count 0 is not > 0), no move (the rock is
    # here), no check (5 readings; |count| = 2): empty, so the C++'s legal set, as its
    # SelectRandom falls back to GenerateLegal.
    ("fallback", state(5, 5, count=(-2,) * 6 + (0, -2), measured=(2,) * 6 + (5, 2),
                       logodds=(-1,) * 6 + (0.2, -1)),
     {"north", "south", "east", "west", "sample"} | CHECKS),
])
def test_preferred_actions_on_hand_built_states(case, s, expected):
    assert pref(s) == expected, case


def test_preferred_checks_of_collected_rocks_and_illegal_moves_never_appear():
    s = state(0, 0, collected=(COLLECTED_BAD,) * 4 + (0,) * 4)
    got = pref(s)
    assert "south" not in got and "west" not in got
    assert not got & {f"check {i}" for i in range(4)}
    assert {f"check {i}" for i in range(4, 8)} <= got


# ---- PGS (C++ ROCKSAMPLE::PGS / PGS_RO) -------------------------------------------------
def test_pgs_points():
    """+1 per collected good rock with count != 0 (even negative), 0 with count 0; -1 per
    collected bad rock; -1 per unsampled measured rock with H(P(good)) > 0.5 bits, i.e.
    |logodds| < 2.0905; unmeasured rocks 0."""
    assert LOGODDS_HALF_ENTROPY == pytest.approx(2.0904565, abs=1e-6)
    s = state(0, 3, collected=(COLLECTED_GOOD, COLLECTED_GOOD, COLLECTED_GOOD, COLLECTED_BAD,
                               0, 0, 0, 0),
              count=(1, -1, 0, 1, 1, 1, 0, 0), measured=(1, 1, 0, 1, 1, 1, 0, 0),
              logodds=(0, 0, 0, 0, 2.0, 2.2, 0, 0))
    # rocks: +1, +1, 0, -1, -1 (|2.0| < 2.09), 0 (2.2), 0, 0 (unmeasured)
    assert float(RS.pgs(s, P)) == 0.0           # +1 +1 +0 -1 -1 +0 +0 +0
    assert names(RS.pgs_candidates(s, P)) == {"north", "south", "east"} | {
        f"check {i}" for i in range(4, 8)}


def test_pgs_delta_of_a_check_and_a_sample():
    # A check of an unmeasured rock at d = 6 (rock 3 at (6, 3) from (0, 3)): eta = 0.906,
    # |logodds| = 2.27 > 2.09 whatever the reading: certain enough, 0. A sample of a good
    # rock with a reading: +1; of a bad one: -1.
    s = state(0, 3)
    s2, _, _, _ = RS.step(jax.random.PRNGKey(0), s, CHECK(3), P)
    assert float(RS.pgs_delta(s, CHECK(3), s2, P)) == 0.0
    s = state(2, 4, quality=(0, 0, 0, 0, 1, 0, 0, 0), count=(0, 0, 0, 0, 1, 0, 0, 0),
              measured=(0, 0, 0, 0, 1, 0, 0, 0), logodds=(0, 0, 0, 0, 2.5, 0, 0, 0))
    s2, _, r, _ = RS.step(jax.random.PRNGKey(0), s, SAMPLE, P)
    assert float(r) == 10.0 and float(RS.pgs_delta(s, SAMPLE, s2, P)) == 1.0
    s = s.at[Q0 + 4].set(0)                                  # the same, a bad rock
    s2, _, r, _ = RS.step(jax.random.PRNGKey(0), s, SAMPLE, P)
    assert float(r) == -10.0 and float(RS.pgs_delta(s, SAMPLE, s2, P)) == -1.0


def test_a_far_check_leaves_the_belief_uncertain():
    """Rock 0 (2, 0) from (6, 6): d = 7.21, eta = 0.8895, |logodds| = 2.086 < 2.0905:
    still uncertain after the reading, -1."""
    s = state(6, 6)
    s2, _, _, _ = RS.step(jax.random.PRNGKey(0), s, CHECK(0), P)
    assert abs(float(RS.evidence(s2)["logodds"][0])) < LOGODDS_HALF_ENTROPY
    assert float(RS.pgs_delta(s, CHECK(0), s2, P)) == -1.0


# ---- check_domain, the planners, the option ----------------------------------------------
def test_rocksample_passes_check_domain():
    check_domain(RockSample(7, 8))
    check_domain(RockSample(11, 11))


def test_check_domain_refuses_preferred_actions_outside_the_legal_set():
    import dataclasses

    @dataclasses.dataclass(frozen=True, repr=False)
    class Bad(Tiger):
        def legal_actions(self, state, params):
            return jnp.array([True, True, False])

        def preferred_actions(self, state, params):
            return jnp.array([False, False, True])

    with pytest.raises(DomainCheckError, match="preferred_actions must be a subset"):
        check_domain(Bad())


def test_pgs_rage_and_preferred_rollouts_run_on_rocksample():
    """One rollout step per lane iteration (``rollout_burst=1``: the same results, a
    smaller program to compile)."""
    kw = dict(sims=16, episodes=2, seed=0, rollout_burst=1)
    pgs = airec_jax.evaluate("rocksample", planner="pgs", **kw).summary()
    rage = airec_jax.evaluate("rocksample", planner="rage", **kw).summary()
    assert all(math.isfinite(x) for x in pgs["episode_returns"])
    # RockSample has no IRE features (nor has the C++): RAGE is PGS's search exactly.
    assert rage["episode_returns"] == pgs["episode_returns"]
    pref = airec_jax.evaluate("rocksample", rollout="preferred", **kw).summary()
    assert pref["config"]["rollout"] == "preferred" and len(pref["episode_returns"]) == 2


def test_rollout_option_errors():
    with pytest.raises(ConfigError, match="rollout must be one of uniform, preferred"):
        PlannerConfig(rollout="smart")
    with pytest.raises(ConfigError, match="no effect with PGS rollouts"):
        PlannerConfig(planner="pgs", rollout="preferred")
    with pytest.raises(ConfigError, match="planner random has no search"):
        PlannerConfig(planner="random", belief_update="rejection", rollout="preferred")
    PlannerConfig(planner="pgs", pgs_rollout=False, rollout="preferred")   # allowed


def test_cli_rollout_bad_value_is_one_line():
    res = airec_in_process("run", "--domain", "rocksample", "--rollout", "smart",
                           "--sims", "8", "--episodes", "1")
    assert_one_line_cli_error(res, ["rollout", "smart", "uniform", "preferred"])


def test_sweep_rollout_key_names_cells_and_keeps_old_names():
    from airec_jax.experiments import sweep_config
    raw = {"episodes": 2, "problem": [{"domain": "rocksample", "planners": ["pomcp", "pgs"],
                                       "sims": [16], "rollout": ["uniform", "preferred"]}]}
    cells, cfg = sweep_config.prepare(raw)
    by = {c.name: c for c in cells}
    assert set(by) == {"rocksample-7x8-pomcp-16", "rocksample-7x8-pomcp-16-preferred",
                       "rocksample-7x8-pgs-16"}
    assert dict(by["rocksample-7x8-pomcp-16-preferred"].options) == {"rollout": "preferred"}
    # the default leaves the identity (and so the cell hash) as it was
    old = {"episodes": 2, "problem": [{"domain": "rocksample", "planners": ["pomcp"],
                                       "sims": [16]}]}
    (c_old,), cfg_old = sweep_config.prepare(old)
    assert c_old.identity() == by["rocksample-7x8-pomcp-16"].identity()
    assert "rollout" not in cfg_old["problem"][0]
    with pytest.raises(ConfigError, match=r"problem\[0\].rollout: every policy"):
        sweep_config.prepare({"problem": [{"domain": "tiger", "planners": ["pomcp"],
                                           "sims": [16], "rollout": ["smart"]}]})
    with pytest.raises(ConfigError, match="problem's own key"):
        sweep_config.prepare({"problem": [{"domain": "tiger", "planners": ["pomcp"],
                                           "sims": [16], "options": {"rollout": "preferred"}}]})


def test_lookahead_is_the_protocol_default_bit_for_bit():
    """RockSample.pgs_lookahead scores every action exactly as the protocol's default (a
    copy stepped per action, the same keys), under both planner generators, on states
    with sampled rocks, uncertain and certain readings and perfect ones (+-inf): the
    committed PGS and RAGE results do not change with it."""
    # every 5th step of 2048 walks: sampled rocks, checks from near and far, some from
    # distance 0 (logodds +-inf)
    states = random_play_states(RS, P, n=2048, steps=60, every=5)
    ev = jax.vmap(RS.evidence)(states)
    assert int(jnp.sum(ev["collected"] == COLLECTED_GOOD)) > 0
    assert int(jnp.sum(ev["collected"] == COLLECTED_BAD)) > 0
    assert int(jnp.sum(jnp.isinf(ev["logodds"]))) > 0
    assert int(jnp.sum((ev["measured"] > 0)
                       & (jnp.abs(ev["logodds"]) < LOGODDS_HALF_ENTROPY))) > 0
    scores = assert_lookahead_is_the_default(RS, P, states)
    assert len(np.unique(scores)) >= 3
