"""Preflight: index limits and memory estimates, checked before any work."""
import pytest

from airec_jax.model import registry
from airec_jax.play import preflight
from airec_jax.config import ConfigError, PlannerConfig
from tests.helpers import REJECTION_BUCKET_GROUP, rejection_bucket_batch


def _domain(name, setting=None):
    return registry.get(name, setting).domain


def test_max_simulations_is_the_key_space_limit():
    dom = _domain("maintenance")
    cap = preflight.max_simulations(dom)
    A, O = dom.num_actions, dom.num_obs
    assert (cap + 1) * A * O < 2 ** 31 <= (cap + 2) * A * O


def test_sims_beyond_the_key_space_are_refused_in_one_line():
    dom = _domain("maintenance")
    cfg = PlannerConfig(num_simulations=preflight.max_simulations(dom) + 1)
    with pytest.raises(ConfigError, match=r"sims must be at most \d+ for domain 'maintenance'"):
        preflight.check_cell(dom, cfg, episodes=1, lanes=1, available=1 << 40)


def test_a_cell_too_big_for_memory_names_the_way_out():
    dom = _domain("maintenance")
    cfg = PlannerConfig(planner="rage", num_simulations=7_000_000)
    with pytest.raises(ConfigError) as e:
        preflight.check_cell(dom, cfg, episodes=8, lanes=8, available=24 << 30)
    msg = str(e.value)
    assert "needs about" in msg and "24.0 GiB" in msg and "--sims, --episodes or --lanes" in msg
    assert "\n" not in msg


def test_huge_episode_counts_are_refused_by_their_result_rows():
    dom = _domain("tiger")
    cfg = PlannerConfig(num_simulations=16)
    with pytest.raises(ConfigError, match="needs about"):
        preflight.check_cell(dom, cfg, episodes=1_000_000_000, lanes=8, available=24 << 30)
    # A normal cell passes and reports its parts.
    need = preflight.check_cell(dom, cfg, episodes=100, lanes=8, available=24 << 30)
    assert 0 < need["device"] < need["total"]


def test_memory_grows_linearly_in_sims_and_lanes():
    dom = _domain("maintenance")
    b = lambda n, lanes: preflight.cell_bytes(dom, PlannerConfig(num_simulations=n), 64,
                                              lanes)["device"]
    assert 3.5 < b(1 << 16, 8) / b(1 << 14, 8) < 4.5
    step = b(1 << 16, 8) - b(1 << 16, 4)           # four more lanes: four more trees
    assert step > 0 and abs((b(1 << 16, 12) - b(1 << 16, 8)) - step) <= 0.01 * step


@pytest.mark.xdist_group(REJECTION_BUCKET_GROUP)     # test_capacity compiles it too
def test_estimate_bounds_the_compiled_runner_from_above(monkeypatch):
    """XLA's own accounting of the compiled streaming runner (arguments, outputs,
    temporaries) is the ground truth: the estimate never falls below it, nor far above."""
    import jax

    from airec_jax.search import capacity
    from airec_jax.play.batch import compile_batch
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    dom, cfg, keys, params, knobs, lanes = rejection_bucket_batch()
    compiled = compile_batch(dom, cfg, keys, params, knobs, lanes=lanes,
                             devices=jax.local_devices()[:1])
    m = compiled._compiled.memory_analysis()
    actual = m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes
    # The executable is that of the budget's capacity bucket (40 sims and 300 particles:
    # 256 and 2048), which is what check_cell estimates.
    est = preflight.cell_bytes(dom, capacity.exec_config(dom, cfg), len(keys), lanes, 1,
                               len(params))["device"]
    assert actual <= est <= 4 * actual
