"""A lone episode plays beside a dropped copy of itself on two lanes
(``stream.played_per_device``: on one lane XLA copies the tree every iteration), and is
the same episode as in any other batch; ``--lanes 1`` still plays one lane."""
from airec_jax.play.runner import run_cell
from airec_jax.play.stream import played_per_device

PER_EPISODE = ("episode_returns", "episode_undiscounted_returns", "episode_steps")


def test_a_lone_episode_plays_on_two_lanes_and_is_the_same_episode():
    one = run_cell("tiger", "default", "pomcp", 8, 1, 0)
    three = run_cell("tiger", "default", "pomcp", 8, 3, 0)
    alone = run_cell("tiger", "default", "pomcp", 8, 1, 0, lanes=1)
    assert one["lanes_per_device"] == 2 and alone["lanes_per_device"] == 1
    assert one["episodes"] == 1 and len(one["episode_returns"]) == 1
    for k in PER_EPISODE:
        assert one[k] == three[k][:1] == alone[k], k
    assert one["discounted_return_mean"] == alone["discounted_return_mean"]


def test_played_per_device():
    assert [played_per_device(n) for n in (1, 2, 5)] == [2, 2, 5]
    assert played_per_device(1, lanes=1) == 1 and played_per_device(1, lanes=4) == 2
