"""Tree invariants, return backups, hash table, determinism and planner sanity."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.play import belief as belief_lib
from airec_jax.search import capacity, relevance, search, tree as tree_lib
from airec_jax.config import PlannerConfig, make_knobs
from airec_jax.play.batch import batch_keys, run_batch
from airec_jax.play.episode import EpisodeResult
from airec_jax.play.lockstep import run_batch_lockstep
from airec_jax.play.reference import run_batch_reference
from airec_jax.play.runner import batched_params

MAINT = registry.get("maintenance").domain
TIGER = registry.get("tiger").domain
ROCK = registry.get("rocksample", "7x8").domain


def run_search(domain, sims, seed=0, **cfg_kw):
    """One search from the initial belief, compiled as the planner compiles it: at the
    capacity bucket of ``sims``, the budget traced, so budgets of one bucket share one
    program (found in the compilation cache by the next test)."""
    cfg = PlannerConfig(num_simulations=sims, **cfg_kw)
    p = domain.make_params()
    exec_cfg, knobs = capacity.shared(domain, cfg, make_knobs(domain))

    def one(k, kn):
        bel, n = belief_lib.initial_belief(domain, exec_cfg, jax.random.PRNGKey(seed), p, kn)
        return search.search(domain, exec_cfg, kn, p, k, bel, n, relevance.empty_table(domain))
    return cfg, jax.jit(one)(jax.random.PRNGKey(seed + 1), knobs)


def test_hash_insert_and_lookup():
    t = tree_lib.empty_tree(10, 3)
    keys = [5, 77, 5 + 64, 12345, 0]
    for k in keys:
        child, slot = tree_lib.lookup(t, jnp.int32(k))
        assert int(child) == tree_lib.EMPTY
        t = tree_lib.insert(t, jnp.bool_(True), slot, jnp.int32(k))
    for i, k in enumerate(keys):
        assert int(tree_lib.lookup(t, jnp.int32(k))[0]) == i + 1
    assert int(tree_lib.lookup(t, jnp.int32(999))[0]) == tree_lib.EMPTY
    assert int(t.num_nodes) == len(keys) + 1


# Each capacity bucket compiles its own search (Maintenance ~15 s, Tiger ~5 s; with the
# tests' factor 8: 1-32, 33-256, 257-2048 sims): Tiger at all five budgets by default,
# Maintenance at 1, 7 and 300, and at 2 and 64 with -m slow (CI runs both). The
# Maintenance searches share one worker, so its 1-32 bucket compiles once for them and
# test_first_visit_creates_no_child.
_maint_search = pytest.mark.xdist_group("maintenance-search")


@pytest.mark.parametrize("domain,sims", [
    *[pytest.param(TIGER, n, id=f"{n}-tiger") for n in (1, 2, 7, 64, 300)],
    *[pytest.param(MAINT, n, id=f"{n}-maintenance",
                   marks=[_maint_search] + ([pytest.mark.slow] if n in (2, 64) else []))
      for n in (1, 2, 7, 64, 300)]])
def test_tree_invariants(domain, sims):
    cfg, out = run_search(domain, sims)
    t = out.tree
    assert int(t.node_visits[0]) == sims
    assert int(t.child_visits[0].sum()) == sims
    assert 1 <= int(t.num_nodes) <= sims + 1
    # Every created node is reachable from exactly one hash entry.
    used = np.asarray(t.hash_vals)[np.asarray(t.hash_keys) != tree_lib.EMPTY]
    assert sorted(used.tolist()) == list(range(1, int(t.num_nodes)))
    # A node's visits equal the visits of the edges below it, except for simulations that
    # ended at the node (depth cap) -- never more.
    nv = np.asarray(t.node_visits)
    cv = np.asarray(t.child_visits).sum(1)
    assert np.all(cv <= nv)
    assert int(out.d1_valid.sum()) <= sims


@_maint_search
def test_first_visit_creates_no_child():
    # With 7 actions and 7 simulations every root action is tried once: no child
    # (docs/models.md#search-and-statistics).
    _, out = run_search(MAINT, 7)
    assert int(out.tree.num_nodes) == 1
    assert not bool(out.d1_valid.any())
    _, out = run_search(MAINT, 7, expand_after=0)
    assert int(out.tree.num_nodes) > 1


def test_path_returns_match_reference():
    rng = np.random.default_rng(0)
    r = rng.normal(size=20).astype(np.float32)
    # Realistic settings: the depth cap keeps gamma^D >= 0.01 (89 steps at 0.95).
    r = rng.normal(size=89).astype(np.float32) * 10
    for length, tail, gamma in [(1, 3.0, 0.95), (7, -2.0, 0.95), (89, 5.0, 0.95),
                                (40, 0.0, 0.95), (5, 1.0, 1.0)]:
        g = search.power_table(gamma, 89)
        F = np.asarray(search.discounted_suffix(jnp.asarray(r), jnp.int32(length), g))
        prefix, acc = np.zeros(89, np.float32), np.float32(0)
        for t in range(length):          # what the descent accumulates
            prefix[t] = acc
            acc = acc + g[t] * r[t]
        got = np.asarray(search.path_returns(jnp.asarray(prefix), acc, jnp.int32(length),
                                             jnp.float32(tail), g))
        want, want_f = np.zeros(89), np.zeros(89)
        ret, f = tail, 0.0
        for t in reversed(range(length)):
            ret = r[t] + gamma * ret
            f = r[t] + gamma * f
            want[t], want_f[t] = ret, f
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=2e-3)
        np.testing.assert_allclose(F, want_f, rtol=1e-4, atol=2e-3)
    # IRE's feature discount 0.5 over a deep path: the stable suffix stays exact.
    g = search.power_table(0.5, 89)
    F = np.asarray(search.discounted_suffix(jnp.asarray(r), jnp.int32(60), g))
    f, want_f = 0.0, np.zeros(89)
    for t in reversed(range(60)):
        f = r[t] + 0.5 * f
        want_f[t] = f
    np.testing.assert_allclose(F, want_f, rtol=1e-4, atol=1e-4)


def _run(domain, cfg, seed, idx):
    p = domain.make_params()
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (len(idx),)), p)
    return run_batch(domain, cfg, batch_keys(seed, idx), params, make_knobs(domain))


# The tests below play Maintenance POMCP at 16 sims in batches of 8 (one executable, on
# one worker) wherever their point allows.
_maint16 = pytest.mark.xdist_group("maintenance-16")


@_maint16
def test_episode_determinism_in_any_batch():
    # 8 episodes fill the 8 default lanes, so none waits in the queue here; episodes drawn
    # from the queue by a busy lane are checked against the reference by
    # test_lane_search_equals_reference (3 lanes, 7 episodes, in the default run), and
    # an episode alone against the same episode in a larger batch by
    # test_batch_cells.py. Here episode 5 plays in another lane beside other episodes,
    # in the same executable (a batch of one would compile another program for 30 s).
    cfg = PlannerConfig(num_simulations=16)
    batch = _run(MAINT, cfg, 3, np.arange(8))
    again = _run(MAINT, cfg, 3, np.arange(8))
    moved = _run(MAINT, cfg, 3, np.array([5, 40, 41, 42, 43, 44, 45, 46]))
    for field in ("discounted_return", "actions", "observations", "rewards", "activity",
                  "steps"):
        a, b = np.asarray(getattr(batch, field)), np.asarray(getattr(again, field))
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a[5], np.asarray(getattr(moved, field))[0])
    # Different seeds give different episodes.
    other = _run(MAINT, cfg, 4, np.arange(8))
    assert not np.array_equal(np.asarray(other.actions), np.asarray(batch.actions))


# Every field of the episode result, the per-step records (root visits, Q, belief sizes,
# intention readout) included; the reference plays a fallback step without a search, as
# the fast runners do.
_EQ_FIELDS = tuple(EpisodeResult.__dataclass_fields__)
_slow = pytest.mark.slow


@functools.lru_cache(maxsize=None)
def _reference_run(planner):
    cfg = PlannerConfig(planner=planner, num_simulations=24)
    p = jax.tree.map(lambda x: jnp.broadcast_to(x, (7,)), MAINT.make_params())
    keys, knobs = batch_keys(11, np.arange(7)), make_knobs(MAINT)
    return cfg, keys, p, knobs, run_batch_reference(MAINT, cfg, keys, p, knobs)


# The fast runners (lock step, and streaming with any lane count and group size) must be
# bit-identical to the sequential reference. The lock-step baseline once (RAGE has every
# code path); the streaming runner with several lanes in groups, with more lanes than
# episodes, and with one lane; rollout_burst only reschedules rollout steps, so it must
# not change a bit either. One case runs by default, the rest with -m slow (CI runs both).
_pomcp, _rage = pytest.mark.xdist_group("eq-pomcp"), pytest.mark.xdist_group("eq-rage")


@pytest.mark.parametrize("planner,runner", [       # one worker per planner: one reference
    pytest.param("pomcp", (3, 2, 3), marks=_pomcp),
    pytest.param("pomcp", (9, 1, 8), marks=[_slow, _pomcp]),
    pytest.param("pomcp", (1, 1, 1), marks=[_slow, _pomcp]),
    pytest.param("rage", "lockstep", marks=[_slow, _rage]),
    pytest.param("rage", (3, 2, 3), marks=[_slow, _rage]),
    pytest.param("rage", (9, 1, 8), marks=[_slow, _rage]),
    # PGS plays on RAGE's program with IRE switched off (airec_jax.search.switches)
    pytest.param("pgs", (3, 2, 3), marks=[_slow, _rage]),
], ids=lambda v: v if isinstance(v, str) else "L={}-K={}-burst={}".format(*v))
def test_lane_search_equals_reference(planner, runner):
    cfg, keys, p, knobs, ref = _reference_run(planner)
    if runner == "lockstep":
        fast = run_batch_lockstep(MAINT, cfg, keys, p, knobs)
    else:
        lanes, group, burst = runner
        fast = run_batch(MAINT, dataclasses.replace(cfg, rollout_burst=burst), keys, p,
                         knobs, lanes, group)
    for field in _EQ_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(fast, field)),
                                      np.asarray(getattr(ref, field)), err_msg=field)


@_slow
def test_rollout_burst_equals_reference_on_long_rollouts():
    # RockSample's uniform rollouts run for dozens of steps, so bursts end mid-burst,
    # at the depth cap and on the exit; the episodes must still equal the reference.
    cfg = PlannerConfig(num_simulations=12, max_depth=30)
    p = batched_params(ROCK, {}, 3)
    keys, knobs = batch_keys(5, np.arange(3)), make_knobs(ROCK)
    ref = run_batch_reference(ROCK, cfg, keys, p, knobs)
    for burst in (1, 7):
        fast = run_batch(ROCK, dataclasses.replace(cfg, rollout_burst=burst), keys, p,
                         knobs, 2, 1)
        for field in ("discounted_return", "actions", "observations", "steps"):
            np.testing.assert_array_equal(np.asarray(getattr(fast, field)),
                                          np.asarray(getattr(ref, field)),
                                          err_msg=f"burst={burst}")


@_slow
def test_preferred_rollouts_equal_reference():
    # The POMCP lane step draws UCB's tie-break and the preferred rollout action from one
    # set of uniforms (lane_step._act); the reference draws them apart. RockSample's
    # preferred set differs from its legal one, so this checks the shared draw there.
    cfg = PlannerConfig(num_simulations=12, max_depth=30, rollout="preferred")
    p = batched_params(ROCK, {}, 3)
    keys, knobs = batch_keys(5, np.arange(3)), make_knobs(ROCK)
    ref = run_batch_reference(ROCK, cfg, keys, p, knobs)
    fast = run_batch(ROCK, cfg, keys, p, knobs, 2, 1)
    for field in _EQ_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(fast, field)),
                                      np.asarray(getattr(ref, field)), err_msg=field)


@_maint16
def test_trace_is_consistent_with_returns():
    cfg = PlannerConfig(num_simulations=16)
    res = _run(MAINT, cfg, 0, np.arange(8))
    rew, steps = np.asarray(res.rewards, np.float64), np.asarray(res.steps)
    disc = (rew * 0.95 ** np.arange(rew.shape[1])).sum(1)
    np.testing.assert_allclose(disc, np.asarray(res.discounted_return), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(rew.sum(1), np.asarray(res.undiscounted_return), atol=1e-4)
    for i, n in enumerate(steps):
        acts = np.asarray(res.actions[i])
        assert np.all(acts[:n] >= 0) and np.all(acts[n:] == -1)
        assert np.all(np.asarray(res.activity[i])[:n] >= 0)


@_maint16
def test_pgs_with_everything_off_equals_pomcp():
    a = _run(MAINT, PlannerConfig(planner="pomcp", num_simulations=16), 0, np.arange(8))
    b = _run(MAINT, PlannerConfig(planner="pgs", num_simulations=16, shaping=False,
                                  pgs_rollout=False), 0, np.arange(8))
    np.testing.assert_array_equal(np.asarray(a.actions), np.asarray(b.actions))
    np.testing.assert_array_equal(np.asarray(a.discounted_return),
                                  np.asarray(b.discounted_return))


@_slow
def test_tiger_listens_first_and_wins_on_average():
    # At 1024 sims a fresh tree per step (no subtree reuse,
    # docs/models.md#search-and-statistics) with c = reward range (110) and the mean-Q
    # final action opens after a single listen too often (return ~ 0). pomdp_py's POMCP
    # does the same once its subtree reuse is off (scripts/peer_pomdp_py.py --peer-tiger
    # terminal --peer-tree-reuse off); from 4096 sims ours listens until confident. See
    # the issue #2 note.
    cfg = PlannerConfig(num_simulations=4096)
    res = _run(TIGER, cfg, 0, np.arange(200))
    acts = np.asarray(res.actions)
    assert np.all(acts[:, 0] == 0), "the first action must be listen"
    ret = np.asarray(res.discounted_return, np.float64)
    assert ret.mean() > 0, (ret.mean(), ret.std() / np.sqrt(len(ret)))


@_slow
def test_assembly_8192_equals_reference():
    """Long Assembly searches, where one ulp in a backed-up return changes a later UCB
    choice: a backup that computed G_t entry by entry (the same expression, rounded
    differently once XLA contracted a multiply-add) changed episode 0's return from
    -9.83 to -11.82 here; the lane engine must back up the reference's own returns.
    The batch `airec run --domain assembly --sims 8192 --episodes 2` plays."""
    from airec_jax.cli.args import Parser, add_cell_args, bucket_batch
    from airec_jax.play import stream
    ap = Parser(prog="t")
    add_cell_args(ap)
    dom, cfg, knobs, keys, p, lanes, group = bucket_batch(ap.parse_args(
        ["--domain", "assembly", "--sims", "8192", "--episodes", "2"]))
    fast = stream.run_stream(dom, cfg, keys, p, knobs, lanes, group)
    ref = run_batch_reference(dom, cfg, keys, p, knobs)
    for field in _EQ_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(fast, field)),
                                      np.asarray(getattr(ref, field)), err_msg=field)
