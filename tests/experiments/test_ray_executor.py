"""``airec sweep --executor ray``: cells as Ray tasks on a local instance started here.

Skipped when Ray (the optional ``ray`` extra) is not installed. Tiny tiger cells (POMCP,
8 and 16 sims, 4 episodes), so the module takes well under a minute.
"""
import json
import os
import sys

import pytest

from tests.helpers import airec_in_process, assert_one_line_cli_error, sweep_args

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray")     # one local Ray instance, one worker

from airec_jax.experiments import sweep  # noqa: E402
from airec_jax.config import ConfigError  # noqa: E402
from airec_jax.experiments.ray_executor import INSTALL_HINT, RayExecutor  # noqa: E402

EPISODES = 4
CELLS = [sweep.Cell("tiger", "default", "pomcp", s, EPISODES) for s in (8, 16)]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        yield
    finally:
        ray.shutdown()


def quiet(*_args, **_kwargs):
    pass


def cell_record(out, cell):
    with open(sweep.cell_path(str(out), cell)) as f:
        return json.load(f)


@pytest.mark.slow
def test_ray_sweep_matches_local(local_ray, tmp_path):
    local_out, ray_out = tmp_path / "local", tmp_path / "ray"
    sweep.run_sweep(CELLS, str(local_out), progress=False, log=quiet)
    res = sweep.run_sweep(CELLS, str(ray_out), executor=RayExecutor(), progress=False,
                          log=quiet)
    assert sorted(res) == sorted(c.name for c in CELLS)
    assert ray.is_initialized(), "the executor shut down a Ray instance it did not start"
    for c in CELLS:
        a, b = cell_record(local_out, c), cell_record(ray_out, c)
        assert len(b["episode_returns"]) == EPISODES
        assert a["episode_returns"] == b["episode_returns"], c.name
        assert a["cell_hash"] == b["cell_hash"]
        assert a["discounted_return_mean"] == b["discounted_return_mean"]
    rows = sweep.read_summary_csv(os.path.join(ray_out, "summary.csv"))
    assert sorted(r["sims"] for r in rows) == [8, 16]
    # a rerun through Ray resumes: nothing pending, nothing submitted
    again = sweep.run_sweep(CELLS, str(ray_out), executor=RayExecutor(), progress=False,
                            log=quiet)
    assert sorted(again) == sorted(res)


@pytest.mark.slow
def test_one_cell_plays_a_chunk_on_every_core(local_ray, tmp_path):
    """One cell on a 2-CPU instance: each round plays two of its chunks at once (one may
    come back first and wait: sweep_parts); the cell equals the local sweep's in every
    field but how and when its parts ran."""
    from tests.experiments.test_sweep_chunks import assert_same_cell
    cell = sweep.Cell("tiger", "default", "pomcp", 8, 8)
    ex = RayExecutor()
    assert ex.slots() == 2                      # the fixture's 2 CPUs, 1 per task
    local_out, ray_out = tmp_path / "local", tmp_path / "ray"
    sweep.run_sweep([cell], str(local_out), progress=False, log=quiet, chunk_episodes=8)
    rounds = []
    imap = ex.imap
    ex.imap = lambda cells: (rounds.append([(c.first_episode, c.episodes) for c in cells])
                             or imap(cells))
    sweep.run_sweep([cell], str(ray_out), executor=ex, progress=False, log=quiet,
                    chunk_episodes=2)
    assert rounds == [[(0, 2), (2, 4)], [(4, 6), (6, 8)]]
    rec = cell_record(ray_out, cell)
    assert_same_cell(rec, cell_record(local_out, cell))
    assert [p["first_episode"] for p in rec["parts"]] == [0, 2, 4, 6]
    assert not [f for f in os.listdir(ray_out / "cells") if ".part-" in f]


@pytest.mark.slow
def test_failed_cell_is_reported_and_the_rest_finishes(local_ray, tmp_path):
    good = CELLS[0]
    bad = sweep.Cell("tiger", "default", "pomcp", 16, EPISODES,
                     options=(("belief_update", "bogus"),))
    out = tmp_path / "out"
    lines = []
    with pytest.raises(sweep.SweepFailed) as e:
        sweep.run_sweep([good, bad], str(out), executor=RayExecutor(), progress=False,
                        log=lines.append)
    assert e.value.names == [bad.name]
    assert len(cell_record(out, good)["episode_returns"]) == EPISODES
    assert not os.path.exists(sweep.cell_path(str(out), bad))
    assert ray.is_initialized()


def test_failed_task_yields_the_cells_own_exception(local_ray):
    bad = sweep.Cell("tiger", "default", "pomcp", 8, EPISODES,
                     options=(("belief_update", "bogus"),))
    [(cell, summary)] = list(RayExecutor().imap([bad]))
    assert cell == bad
    assert isinstance(summary, ConfigError), type(summary)
    assert "belief_update" in str(summary) and "\n" not in str(summary)


def test_missing_ray_is_a_config_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)      # `import ray` now fails
    with pytest.raises(ConfigError) as e:
        RayExecutor()
    assert str(e.value) == INSTALL_HINT
    assert "pip install 'airec-jax[ray]'" in str(e.value)


@pytest.mark.parametrize("bad", [0, -1, "two", True])
def test_bad_num_cpus_per_task(bad):
    with pytest.raises(ConfigError, match="num_cpus_per_task"):
        RayExecutor(num_cpus_per_task=bad)


@pytest.mark.parametrize("extra, words", [
    (["--executor", "bogus"], ["--executor", "'bogus'", "allowed: local, ray"]),
    (["--ray-address", "auto"], ["--ray-address", "--executor ray"]),
    (["--executor", "ray", "--no-batch-cells"], ["--no-batch-cells", "--executor local"]),
])
def test_cli_rejects_bad_executor_args(tmp_path, extra, words):
    config = tmp_path / "tiger.toml"
    config.write_text(f'episodes = {EPISODES}\n[[problem]]\ndomain = "tiger"\n'
                      f'planners = ["pomcp"]\nsims = [8]\n')
    out = tmp_path / "out"
    # In this process: the checks fail before any work (test_sweep runs the entry point).
    res = airec_in_process(*sweep_args(config, out, *extra))
    assert_one_line_cli_error(res, words, out)
