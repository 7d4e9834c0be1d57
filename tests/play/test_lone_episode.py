"""A lone episode plays on one lane, is the same episode as in any other batch, and its
compiled runner copies no tree array inside the lane loop: with one lane XLA used to copy
child_visits [1, M, A] every iteration (9x slower per step; ``airec_jax.search.lane_step._rows``).
"""
from airec_jax.play.runner import run_cell
from tests.helpers import load_script

PER_EPISODE = ("episode_returns", "episode_undiscounted_returns", "episode_steps")


def test_a_lone_episode_plays_on_one_lane_and_is_the_same_episode():
    one = run_cell("tiger", "default", "pomcp", 8, 1, 0)
    three = run_cell("tiger", "default", "pomcp", 8, 3, 0)
    assert one["lanes_per_device"] == 1 and three["lanes_per_device"] == 3
    assert one["episodes"] == 1 and len(one["episode_returns"]) == 1
    for k in PER_EPISODE:
        assert one[k] == three[k][:1], k


def test_a_one_lane_runner_copies_no_tree_array():
    mod = load_script("hlo_copies")
    for domain in ("tiger", "maintenance"):
        args = mod.parser().parse_args(["--domain", domain, "--sims", "8", "--episodes", "1"])
        text, lanes, M = mod.runner_hlo(args)
        assert lanes == 1
        tree_copies = [c for c in mod.copies(text, 1) if c[3][:2] == (1, M)]
        assert tree_copies == [], (domain, tree_copies)


def test_planner_plan_copies_no_tree_array():
    """Planner.plan searches one tree (the Python API): its executable holds no copy of a
    [1, M, ...] tree array either (it ran 11x slower per plan with them)."""
    from airec_jax import Planner
    from airec_jax.api import _key
    from airec_jax.search.search_core import SearchSetup
    mod = load_script("hlo_copies")
    p = Planner("maintenance", sims=8)
    b = p.initial_belief(seed=0)
    k_search, k_final = p._split(_key(1))
    text = p._plan.lower(p.params, p.knobs, k_search, k_final, b.buffer, b.count_array,
                         b.table, b.feature_on_array).compile().as_text()
    M = SearchSetup(p.domain, p.config, p.knobs).capacity
    tree_copies = [c for c in mod.copies(text, 1) if c[3][:2] == (1, M)]
    assert tree_copies == []
