"""PGS shaping, the PGS rollout policy and IRE (issue #3)."""
import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.model import registry
from airec_jax.play import belief as belief_lib
from airec_jax.search import relevance, search
from airec_jax.config import ConfigError, PlannerConfig, make_knobs
from airec_jax.model.domain import Domain, check_domain

MAINT = registry.get("maintenance").domain
ASM = registry.get("assembly").domain


class CostlyAndPaying(Domain):
    """Synthetic IRE domain: action 1 (feature 0) always costs, action 2 (feature 1) pays,
    action 0 (no feature) is neutral. State: [active0, active1]."""
    name = "ire-toy"
    num_actions, num_obs, state_size = 3, 1, 2
    reward_range = 11.0
    max_steps = 5
    supports_relevance = True
    num_features = 2
    entry_action = (1, 2)
    entry_feature = (0, 1)

    def init_state(self, key, params):
        return jnp.ones((2,), jnp.int32)

    def step(self, key, state, action, params):
        r = jnp.asarray([-0.5, -10.0, 1.0], jnp.float32)[action]
        return state, jnp.int32(0), r, jnp.bool_(False)

    def local_move(self, key, prev_state, action, obs, params):
        return prev_state, jnp.bool_(True)

    def pgs(self, state, params):
        return jnp.float32(0.0)

    def pgs_delta(self, state, action, next_state, params):
        return jnp.float32(0.0)

    def pgs_candidates(self, state, params):
        return jnp.concatenate([jnp.ones((1,), bool), state == 1])

    def apply_features(self, state, feature_on):
        return feature_on.astype(jnp.int32)


TOY = CostlyAndPaying()


def trajectory(domain, actions, seed=0):
    p = domain.make_params()
    s = domain.init_state(jax.random.PRNGKey(seed), p)
    states = [s]
    for i, a in enumerate(actions):
        s, _, _, done = domain.step(jax.random.PRNGKey(100 + i), s, jnp.int32(a), p)
        states.append(s)
        if bool(done):
            break
    return p, states


def test_incremental_bonuses_sum_to_the_models_deltas():
    cfg = PlannerConfig(planner="pgs")
    knobs = make_knobs(MAINT)
    acts = [2, 0, 3, 3, 1, 0, 0, 2, 0, 0]
    p, states = trajectory(MAINT, acts)
    bonus = sum(float(relevance.shaping_bonus(MAINT, cfg, knobs, p, s, jnp.int32(a), s2))
                for s, a, s2 in zip(states, acts, states[1:]))
    deltas = sum(float(MAINT.pgs_delta(s, a, s2, p))
                 for s, a, s2 in zip(states, acts, states[1:]))
    assert bonus == 10.0 * deltas
    # The incremental potential is not a true potential: it differs from p(s_T) - p(s_0)
    # (here: delivering a needed tool is +1, not +2; a re-delivery is -1, not 0).
    true_diff = float(MAINT.pgs(states[-1], p) - MAINT.pgs(states[0], p))
    assert deltas != true_diff


def test_exact_shaping_telescopes():
    cfg = PlannerConfig(planner="pgs", shaping_mode="exact")
    knobs = make_knobs(ASM)
    acts = [0] * 10 + [9] + [0] * 5 + [13, 1, 1]
    p, states = trajectory(ASM, acts)
    bonus = sum(float(relevance.shaping_bonus(ASM, cfg, knobs, p, s, jnp.int32(a), s2))
                for s, a, s2 in zip(states, acts, states[1:]))
    want = 10.0 * float(ASM.pgs(states[-1], p) - ASM.pgs(states[0], p))
    np.testing.assert_allclose(bonus, want, rtol=1e-6)
    # With gamma_phi < 1 the sum no longer telescopes to the end-points.
    knobs2 = make_knobs(ASM, shaping_discount=0.95)
    b2 = sum(float(relevance.shaping_bonus(ASM, cfg, knobs2, p, s, jnp.int32(a), s2))
             for s, a, s2 in zip(states, acts, states[1:]))
    assert abs(b2 - want) > 1e-3


def _maint_steps(p):
    """The batch of states after one Maintenance step with a fixed action, jitted (an
    un-jitted vmap dispatches the step's primitives one by one, each compiling apart)."""
    return jax.jit(jax.vmap(lambda k, s, a: MAINT.step(k, s, a, p)[0], in_axes=(0, 0, None)))


def test_pgs_rollout_picks_an_argmax_candidate():
    p = MAINT.make_params()
    keys = jax.random.split(jax.random.PRNGKey(3), 2000)
    s0 = jax.jit(jax.vmap(MAINT.init_state, in_axes=(0, None)))(keys, p)
    step = _maint_steps(p)
    # Walk a few steps so that some tools become needed.
    for t in range(4):
        s0 = step(jax.random.split(jax.random.PRNGKey(10 + t), 2000), s0, jnp.int32(0))
    ks = jax.random.split(jax.random.PRNGKey(4), 2000)

    @jax.jit
    def policy_and_scores(s):
        a = jax.vmap(lambda k, x: relevance.pgs_rollout_action(MAINT, k, x, p))(ks, s)
        # Recompute the look-ahead scores with the same key split as the policy.
        look = jax.vmap(lambda k: jax.random.split(k)[0])(ks)
        scores = jax.vmap(lambda k, x: relevance.pgs_scores(MAINT, k, x, p))(look, s)
        return a, scores, jax.vmap(lambda x: MAINT.pgs_candidates(x, p))(s)
    a, scores, cand = policy_and_scores(s0)
    best = jnp.max(jnp.where(cand, scores, -jnp.inf), axis=1)
    chosen = jnp.take_along_axis(scores, a[:, None], 1)[:, 0]
    assert bool(jnp.all(chosen == best))
    assert bool(jnp.any(a != 0)), "some look-ahead must find a tool worth bringing"
    # Inactive features are never rolled out.
    s_off = jax.vmap(lambda s: MAINT.apply_features(s, jnp.zeros((6,), bool)))(s0)
    a_off = policy_and_scores(s_off)[0]
    assert bool(jnp.all(a_off == 0))


def test_ire_switches_off_costly_feature_keeps_paying_one():
    check_domain(TOY)
    cfg = PlannerConfig(planner="rage", num_simulations=200)
    p, knobs = TOY.make_params(), make_knobs(TOY)
    bel, n = belief_lib.initial_belief(TOY, cfg, jax.random.PRNGKey(0), p)
    out = search.search(TOY, cfg, knobs, p, jax.random.PRNGKey(1), bel, n,
                        relevance.empty_table(TOY))
    on, (n2, s2) = relevance.revise_features(TOY, knobs, jax.random.PRNGKey(2), out.table)
    assert np.asarray(on).tolist() == [False, True]
    assert np.all(np.asarray(n2) == 1.0)                # table reset to n = 1, S = mean
    # The final choice excludes the inactive action; candidates lose it too.
    mask = relevance.final_action_mask(TOY, on)
    assert np.asarray(mask).tolist() == [True, False, True]
    s = TOY.apply_features(bel[0], on)
    assert np.asarray(TOY.pgs_candidates(s, p)).tolist() == [True, False, True]


def test_all_inactive_fallback_switches_exactly_one_on():
    knobs = make_knobs(MAINT)
    E = len(MAINT.entry_action)
    table = (jnp.ones((E,)), jnp.full((E,), -50.0))
    seen = set()
    for k in range(40):
        on, _ = relevance.revise_features(MAINT, knobs, jax.random.PRNGKey(k), table)
        on = np.asarray(on)
        assert on.sum() == 1
        seen.add(int(on.argmax()))
    assert len(seen) > 1, "the re-activated feature is drawn at random"


def test_never_tried_and_power_scaling():
    knobs = make_knobs(MAINT)
    # n = 0 -> kappa (-8) < tau (-6): off. Positive mean 0.5 -> 0.25 (squared down): on.
    n = jnp.asarray([0, 1, 1, 1, 1, 1], jnp.float32)
    s = jnp.asarray([0, 0.5, -7.0, -5.0, 3.0, -6.0], jnp.float32)
    on, _ = relevance.revise_features(MAINT, knobs, jax.random.PRNGKey(0), (n, s))
    assert np.asarray(on).tolist() == [False, True, False, True, True, True]


def test_ire_n_power_decides_the_outcome():
    # Maintenance: one table entry per feature, so a feature's value is its entry's v:
    # v = (S/n) ** n_power if S/n > 0, S/n if S/n <= 0 (never powered), kappa (-8) if n = 0;
    # on iff v >= tau. With tau = 0.3 (a traced knob) the power moves entries across tau:
    #   entry  n  S     S/n    n_power=2 (default)   n_power=1      n_power=3
    #   e0     1  0.5   0.5    0.25   off            0.5  on        0.125  off
    #   e1     2  1.2   0.6    0.36   on             0.6  on        0.216  off
    #   e2     4  8.0   2.0    4.0    on             2.0  on        8.0    on
    #   e3     1  -0.6  -0.6   -0.6   off (0.36 if powered)  off    -0.6   off
    #   e4     0  0     -      -8     off            -8   off       -8     off
    #   e5     1  1.0   1.0    1.0    on             1.0  on        1.0    on
    # (Ignoring n_power gives the n_power=1 column, so the default's e0 turns on.)
    n = jnp.asarray([1, 2, 4, 1, 0, 1], jnp.float32)
    s = jnp.asarray([0.5, 1.2, 8.0, -0.6, 0.0, 1.0], jnp.float32)
    revise = jax.jit(lambda k: relevance.revise_features(MAINT, k, jax.random.PRNGKey(0),
                                                         (n, s))[0])
    expect = {None: [False, True, True, False, False, True],
              1.0: [True, True, True, False, False, True],
              3.0: [False, False, True, False, False, True]}
    for power, on in expect.items():
        knobs = make_knobs(MAINT, tau=0.3, **({} if power is None else {"n_power": power}))
        assert np.asarray(revise(knobs)).tolist() == on, f"n_power {power or '2 (default)'}"


def test_merge_walk_quirk_q18():
    # Assembly table order 9, 10, 2, 11, ...: inactive {9, 2, 11} removes 9 and 11 only.
    on = np.ones(ASM.num_features, bool)
    on[0] = False            # glue 0 -> action 9
    on[2] = False            # container 0 -> actions 2 and 11
    mask = np.asarray(relevance.final_action_mask(ASM, jnp.asarray(on)))
    assert not mask[9] and not mask[11] and mask[2] and mask[10]
    # Maintenance is sorted: every inactive action is removed.
    on = jnp.asarray([True, False, True, False, True, True])
    mask = np.asarray(relevance.final_action_mask(MAINT, on))
    assert mask.tolist() == [True, True, False, True, False, True, True]


def test_invalid_knobs_rejected():
    import pytest
    for bad in ({"gamma_f": 0.0}, {"gamma_f": 1.5}, {"n_power": 0}, {"exploration": -1},
                {"alpha": float("nan")}, {"bogus": 1.0}, {"shaping_discount": 2.0}):
        with pytest.raises(ConfigError):
            make_knobs(MAINT, **bad)


def test_maintenance_fast_lookahead_has_the_generic_distribution():
    # The domain's cheaper look-ahead must score every action like stepping a copy
    # (Domain's default pgs_lookahead).
    p = MAINT.make_params()
    n = 20000
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    s = jax.jit(jax.vmap(MAINT.init_state, in_axes=(0, None)))(keys, p)
    step = _maint_steps(p)
    for t in range(3):       # some variety: a few perceive steps, then bring the drill
        s = step(jax.random.split(jax.random.PRNGKey(20 + t), n), s, jnp.int32(0))
    s = step(jax.random.split(jax.random.PRNGKey(30), n), s, jnp.int32(5))
    ks = jax.random.split(jax.random.PRNGKey(4), n)
    fast = jax.jit(jax.vmap(lambda k, x: MAINT.pgs_lookahead(k, x, p)))(ks, s)
    slow = jax.jit(jax.vmap(lambda k, x: Domain.pgs_lookahead(MAINT, k, x, p)))(ks, s)
    for a in range(MAINT.num_actions):
        for v in np.unique(np.asarray(slow[:, a])):
            pf, ps = float(jnp.mean(fast[:, a] == v)), float(jnp.mean(slow[:, a] == v))
            assert abs(pf - ps) < 4 * np.sqrt(max(ps * (1 - ps), 1e-4) / n) + 1e-3, (a, v)
    assert not bool(jnp.all(fast == slow)), "independent draws, not the same stream"
