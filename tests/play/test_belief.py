"""Particle beliefs: tree particles, the rejection filter, local moves, the fallback."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import registry
from airec_jax.play import belief as belief_lib
from airec_jax.search import relevance, search
from airec_jax.config import PlannerConfig, make_knobs
from airec_jax.play.batch import batch_keys, run_batch

TIGER = registry.get("tiger").domain
MAINT = registry.get("maintenance").domain


def test_tree_particles_match_the_real_edge():
    cfg = PlannerConfig(num_simulations=256)
    p, knobs = TIGER.make_params(), make_knobs(TIGER)
    bel, n = belief_lib.initial_belief(TIGER, cfg, jax.random.PRNGKey(0), p)
    out = search.search(TIGER, cfg, knobs, p, jax.random.PRNGKey(1), bel, n,
                        relevance.empty_table(TIGER))
    buf, count = belief_lib.tree_particles(cfg, out, jnp.int32(0), jnp.int32(0),
                                           TIGER.state_size)
    want = int(jnp.sum(out.d1_valid & (out.d1_action == 0) & (out.d1_obs == 0)))
    assert int(count) == want > 0
    # Heard "left": the stored particles are the Bayes posterior (85 % tiger left).
    frac = float(jnp.mean(buf[:count, 0] == 0))
    assert abs(frac - 0.85) < 4 * np.sqrt(0.85 * 0.15 / want)


def test_rejection_filter_is_bayes_posterior():
    cfg = PlannerConfig(num_simulations=4000, belief_update="rejection")
    p = TIGER.make_params()
    bel, n = belief_lib.initial_belief(TIGER, cfg, jax.random.PRNGKey(2), p)
    buf, count = belief_lib.rejection_particles(TIGER, cfg, jax.random.PRNGKey(3), bel, n,
                                                jnp.int32(0), jnp.int32(1), p)
    assert int(count) == cfg.particles                     # filled within the rounds
    frac_right = float(jnp.mean(buf[:count, 0] == 1))
    assert abs(frac_right - 0.85) < 0.03


def test_transforms_respect_k_and_the_attempt_budget():
    cfg = PlannerConfig(num_simulations=64, transform_attempts=3)
    p = MAINT.make_params()
    bel, n = belief_lib.initial_belief(MAINT, cfg, jax.random.PRNGKey(4), p)
    empty = jnp.zeros_like(bel)
    # A bring is accepted unconditionally: exactly K transforms.
    _, c = belief_lib.add_transforms(MAINT, cfg, jax.random.PRNGKey(5), bel, n, empty,
                                     jnp.int32(0), jnp.int32(2), jnp.int32(2), p)
    assert int(c) == cfg.num_transforms
    # An impossible perception (DONE at the start) is never accepted: count stays 0.
    _, c = belief_lib.add_transforms(MAINT, cfg, jax.random.PRNGKey(6), bel, n, empty,
                                     jnp.int32(0), jnp.int32(0), jnp.int32(39), p)
    assert int(c) == 0
    # Disabled (a finished episode): nothing is attempted.
    _, c = belief_lib.add_transforms(MAINT, cfg, jax.random.PRNGKey(5), bel, n, empty,
                                     jnp.int32(0), jnp.int32(2), jnp.int32(2), p,
                                     enabled=False)
    assert int(c) == 0


# 4 sims share the bucket of test_search.py's 16-sim batches of 8 (one executable).
@pytest.mark.xdist_group("maintenance-16")
def test_empty_belief_fallback_is_counted_and_played_out():
    cfg = PlannerConfig(num_simulations=4)
    B = 8
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,)), MAINT.make_params())
    res = run_batch(MAINT, cfg, batch_keys(0, np.arange(B)), params, make_knobs(MAINT))
    empty = np.asarray(res.belief_empty)
    assert empty.sum() > 0, "4 simulations per step must sometimes lose the belief"
    steps = np.asarray(res.steps)
    done = np.asarray(res.terminal)
    # Fallback episodes keep playing until the end or the step limit.
    assert np.all(done[empty == 1] | (steps[empty == 1] == MAINT.max_steps))


# Slow (CI runs it): a program of its own for one assertion; whole episodes with the
# rejection update also play by default in test_capacity (Maintenance, with the top-up).
@pytest.mark.slow
def test_rejection_mode_runs_episodes():
    cfg = PlannerConfig(num_simulations=64, belief_update="rejection")
    B = 8
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,)), TIGER.make_params())
    res = run_batch(TIGER, cfg, batch_keys(0, np.arange(B)), params, make_knobs(TIGER))
    assert np.all(np.asarray(res.steps) >= 1)
    # Tiger never moves, so the filter always finds matching particles.
    assert np.asarray(res.belief_empty).sum() == 0
