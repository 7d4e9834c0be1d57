"""Cross-cell batching: cells that differ only in setting, seed or episode range play as
one batch (runner.evaluate_cells; the sweep's default executor), each cell bit-identical
to its own run. Tiger with two listening accuracies as settings keeps it to two small
executables (4 episodes together, 2 alone)."""
import dataclasses

import numpy as np
import pytest

from airec_jax.experiments import sweep
from airec_jax.options import ConfigError
from airec_jax.play.runner import batch_signature, evaluate, evaluate_cells
from domains.tiger import Tiger


@dataclasses.dataclass(frozen=True, repr=False)
class TwoEarTiger(Tiger):
    name = "tiger-two-ears"

    def settings(self):
        return {"sharp": {"accuracy": 0.95}, "dull": {"accuracy": 0.6}}


pytestmark = pytest.mark.xdist_group("batch-cells")      # one worker: shared executables
TT = TwoEarTiger()
CELLS = [dict(domain=TT, setting="sharp", planner="pomcp", sims=16, episodes=2, seed=0),
         dict(domain=TT, setting="dull", planner="pomcp", sims=16, episodes=2, seed=3,
              first_episode=5)]


def test_batched_cells_equal_their_own_runs():
    batched = evaluate_cells(CELLS)
    for req, ev in zip(CELLS, batched):
        alone = evaluate(**req)
        assert ev.setting == req["setting"] and ev.seed == req["seed"]
        assert ev.first_episode == req.get("first_episode", 0) and ev.batch_cells == 2
        assert ev.params == alone.params
        for k in alone.records:
            np.testing.assert_array_equal(ev.records[k], alone.records[k], err_msg=k)
        s = ev.summary()
        assert s["batch_cells"] == 2 and s["episode_returns"] == alone.summary()[
            "episode_returns"]
    # The settings are different models: their episodes differ.
    assert batched[0].params["accuracy"] != batched[1].params["accuracy"]


def test_batch_signature_and_refusal():
    assert batch_signature(**CELLS[0]) == batch_signature(**CELLS[1])
    other = dict(CELLS[1], sims=32)
    assert batch_signature(**other) != batch_signature(**CELLS[0])
    with pytest.raises(ConfigError, match="differ in more than setting, seed and episodes"):
        evaluate_cells([CELLS[0], other])
    with pytest.raises(ConfigError, match="at least one request"):
        evaluate_cells([])


def test_sweep_batches_settings_and_writes_each_cell(tmp_path):
    cells = sweep.prepare({"problem": [{
        "domain": "tests.play.test_batch_cells:TwoEarTiger", "settings": ["sharp", "dull"],
        "planners": ["pomcp"], "sims": [16, 32]}], "episodes": 2, "seed": 0})[0]
    lines = []
    res = sweep.run_sweep(cells, str(tmp_path), progress=False, log=lines.append)
    assert sorted(res) == sorted(c.name for c in cells)
    for c in cells:
        assert res[c.name]["batch_cells"] == 2, c.name          # two settings per budget
    # --no-batch-cells: one cell per batch, the same episodes; each file as its run wrote.
    out2 = tmp_path / "single"
    res2 = sweep.run_sweep(cells, str(out2), executor=sweep.local_executor, progress=False,
                           log=lines.append)
    for c in cells:
        assert res2[c.name]["batch_cells"] == 1
        for k in ("episode_returns", "episode_undiscounted_returns", "episode_steps"):
            assert res2[c.name][k] == res[c.name][k], (c.name, k)
        on_disk = sweep.read_cell_file(sweep.cell_path(str(tmp_path), c))[0]
        assert on_disk["episode_returns"] == res[c.name]["episode_returns"]


def test_compile_only_compiles_the_batches_the_sweep_plays(capsys):
    from airec_jax.cli import sweep_cli
    cells = sweep.prepare({"problem": [{
        "domain": "tests.play.test_batch_cells:TwoEarTiger", "settings": ["sharp", "dull"],
        "planners": ["pomcp"], "sims": [16, 32]}], "episodes": 2, "seed": 0})[0]
    assert sweep_cli._compile_only(cells) == 0
    out = capsys.readouterr().out.splitlines()
    # Two batches (one per budget) of 4 episodes; both budgets in one capacity bucket.
    assert out[-1].startswith("1 executable(s) for 4 cell(s) in 2 batch(es)"), out
    assert sum("plays in one batch with" in ln for ln in out) == 2, out
    assert sum("shares the executable of" in ln for ln in out) == 1, out
    assert sweep_cli._compile_only(cells, batched=False) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("1 executable(s) for 4 cell(s) in 4 batch(es)"), out
