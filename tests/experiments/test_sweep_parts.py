"""Chunks that finish out of order (airec_jax.experiments.sweep_parts): an executor with
more slots than the sweep has cells plays several chunks of one cell at once; a chunk
that comes back before an earlier one waits in a part file and merges in order, so the
cell equals one uninterrupted run in every field, and a stop loses no played chunk.

One Tiger cell at 8 sims (the suite's smallest shapes), chunks of 2 episodes, played in
this process by a fake executor that returns each round's chunks last to first.
"""
import glob
import os

import pytest

from airec_jax.experiments import sweep
from airec_jax.experiments.sweep_chunks import CellRun
from airec_jax.experiments.sweep_parts import (cell_key, load_waiting, next_chunks,
                                               plan_round, write_waiting)
from tests.experiments.test_sweep_chunks import assert_same_cell, load
from tests.helpers import airec_in_process, sweep_args

CELL = sweep.Cell("tiger", "default", "pomcp", 8, 10)


class Stopped(Exception):
    """The sweep stopped mid-round (as a kill would)."""


class Backwards:
    """Plays each chunk in this process, yields a round's chunks last to first; stops
    (:class:`Stopped`) instead of yielding a chunk that starts at ``stop_at``."""

    def __init__(self, slots, stop_at=None):
        self._slots, self.stop_at, self.rounds = slots, stop_at, []

    def slots(self):
        return self._slots

    def imap(self, cells):
        self.rounds.append([(c.first_episode, c.episodes) for c in cells])
        played = [(c, sweep.local_executor(c)) for c in cells]
        for c, summary in reversed(played):
            if c.first_episode == self.stop_at:
                raise Stopped
            yield c, summary


def parts_on_disk(out):
    return sorted(os.path.basename(p).split(".json.")[1]
                  for p in glob.glob(os.path.join(out, "cells", "*.part-*")))


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """{episodes: record} of the cell played at once, with 6 and 10 episodes."""
    out = str(tmp_path_factory.mktemp("fresh"))
    recs = {}
    for n in (6, 10):
        cell = sweep.Cell(**{**CELL.__dict__, "episodes": n})
        sweep.run_sweep([cell], os.path.join(out, str(n)), progress=False,
                        log=lambda *_: None, chunk_episodes=n)
        recs[n] = load(sweep.cell_path(os.path.join(out, str(n)), cell))
    return recs


def test_out_of_order_chunks_merge_into_the_fresh_cell(fresh, tmp_path):
    ex, lines = Backwards(slots=3), []
    sweep.run_sweep([CELL], str(tmp_path), executor=ex, progress=False,
                    log=lines.append, chunk_episodes=2)
    assert ex.rounds == [[(0, 2), (2, 4), (4, 6)], [(6, 8), (8, 10)]]
    rec = load(sweep.cell_path(str(tmp_path), CELL))
    assert_same_cell(rec, fresh[10])
    assert [(p["first_episode"], p["episodes"]) for p in rec["parts"]] == \
        [(0, 2), (2, 2), (4, 2), (6, 2), (8, 2)]
    assert parts_on_disk(tmp_path) == []


def test_a_stop_keeps_the_waiting_parts_and_the_rerun_merges_them(fresh, tmp_path):
    """Stopped before the first chunk came back: the two later chunks of the round are on
    disk as parts; the rerun (the default executor) plays 0..1 and 6..9 only."""
    out = str(tmp_path)
    with pytest.raises(Stopped):
        sweep.run_sweep([CELL], out, executor=Backwards(slots=3, stop_at=0),
                        progress=False, log=lambda *_: None, chunk_episodes=2)
    assert parts_on_disk(out) == ["part-2-4", "part-4-6"]
    assert not os.path.exists(sweep.cell_path(out, CELL))
    assert sweep.collect(out) == []             # plots and summary.csv read no part
    config = tmp_path / "c.toml"
    config.write_text('seed = 0\nepisodes = 10\n[[problem]]\ndomain = "tiger"\n'
                      'planners = ["pomcp"]\nsims = [8]\n')
    dry = airec_in_process(*sweep_args(config, out, "--dry-run"))
    assert dry.returncode == 0, dry.stderr
    assert "missing; waiting parts hold episodes 2..3, 4..5" in dry.stdout, dry.stdout
    assert parts_on_disk(out) == ["part-2-4", "part-4-6"]      # a dry run changes nothing
    lines, played = [], []

    def executor(c):
        played.append((c.first_episode, c.episodes))
        return sweep.local_executor(c)
    sweep.run_sweep([CELL], out, executor=executor, progress=False, log=lines.append,
                    chunk_episodes=2)
    assert played == [(0, 2), (6, 8), (8, 10)]
    assert any("waiting parts hold episodes 2..3, 4..5" in ln for ln in lines), lines
    assert_same_cell(load(sweep.cell_path(out, CELL)), fresh[10])
    assert parts_on_disk(out) == []


def test_parts_that_do_not_fit_are_left_and_used_once_they_fit(fresh, tmp_path):
    """A part beyond the episodes asked for is named and left on disk; asked for more
    later, the cell merges it (a stop between a merge and the parts after it leaves this
    state too) and plays nothing it holds."""
    out = str(tmp_path)
    with pytest.raises(Stopped):
        sweep.run_sweep([CELL], out, executor=Backwards(slots=3, stop_at=0),
                        progress=False, log=lambda *_: None, chunk_episodes=2)
    two = sweep.Cell(**{**CELL.__dict__, "episodes": 2})
    lines = []
    sweep.run_sweep([two], out, progress=False, log=lines.append, chunk_episodes=2)
    assert sum("do not fit the 2 asked for" in ln for ln in lines) == 2, lines
    assert parts_on_disk(out) == ["part-2-4", "part-4-6"]
    six = sweep.Cell(**{**CELL.__dict__, "episodes": 6})
    played = []

    def executor(c):
        played.append((c.first_episode, c.episodes))
        return sweep.local_executor(c)
    sweep.run_sweep([six], out, executor=executor, progress=False, log=lambda *_: None,
                    chunk_episodes=2)
    assert played == []
    assert_same_cell(load(sweep.cell_path(out, six)), fresh[6])
    assert parts_on_disk(out) == []


def test_a_part_of_another_request_is_never_merged(fresh, tmp_path):
    out = str(tmp_path)
    other = sweep.Cell(**{**CELL.__dict__, "seed": 1})
    with pytest.raises(Stopped):
        sweep.run_sweep([other], out, executor=Backwards(slots=2, stop_at=0),
                        progress=False, log=lambda *_: None, chunk_episodes=2)
    assert parts_on_disk(out) == ["part-2-4"]
    lines = []
    sweep.run_sweep([CELL], out, progress=False, log=lines.append, chunk_episodes=2)
    assert any("made for another request" in ln for ln in lines), lines
    assert parts_on_disk(out) == ["part-2-4"]
    assert_same_cell(load(sweep.cell_path(out, CELL)), fresh[10])


def test_unreadable_or_overlapping_parts_are_ignored(tmp_path, fresh):
    out = str(tmp_path)
    os.makedirs(os.path.join(out, "cells"))
    base = sweep.cell_path(out, CELL)
    with open(base + ".part-2-4", "w") as f:
        f.write("{not json")
    summary = {"first_episode": 4, "episodes": 2}
    part = write_waiting(out, CELL, 4, 6, summary)
    assert part == dict(summary, finished_at=part["finished_at"])
    write_waiting(out, CELL, 5, 7, {"first_episode": 5, "episodes": 2})
    lines = []
    found = load_waiting(out, CELL, 0, lines.append)
    assert found == {4: (6, part)}
    assert any("not a readable part file" in ln for ln in lines)
    assert any("episodes 5..6 do not fit" in ln for ln in lines)
    assert cell_key(CELL) == cell_key(sweep.Cell(**{**CELL.__dict__, "episodes": 99}))
    assert cell_key(CELL) != cell_key(sweep.Cell(**{**CELL.__dict__, "sims": 16}))


def test_next_chunks_skip_what_waiting_parts_hold():
    waiting = {4: (6, None), 8: (9, None)}
    got = [(c.first_episode, c.episodes) for c in next_chunks(CELL, 1, waiting, 4, 9)]
    assert got == [(1, 4), (6, 8), (9, 10)]
    assert next_chunks(CELL, 10, {}, 4, 3) == []


def test_a_round_spreads_spare_slots_over_the_cells_in_order():
    a = CellRun(sweep.Cell("tiger", "default", "pomcp", 8, 6))
    b = CellRun(sweep.Cell("tiger", "default", "pomcp", 16, 2))
    c = CellRun(sweep.Cell("tiger", "default", "pomcp", 32, 8), check={"episodes": 8})
    spans = lambda cs: [(ch.sims, ch.first_episode, ch.episodes) for ch in cs]  # noqa: E731
    assert spans(plan_round([[a], [b, c]], [2, 2], 1)) == \
        [(8, 0, 2), (16, 0, 2), (32, 0, 2)]
    # b has one chunk only, c replays a schema-1 file (in order): a takes the rest
    assert spans(plan_round([[a], [b, c]], [2, 2], 6)) == \
        [(8, 0, 2), (8, 2, 4), (8, 4, 6), (16, 0, 2), (32, 0, 2)]


def test_the_eta_shares_the_run_time_among_the_slots():
    """4 episodes of 10 s left: 40 s on one slot, 20 s on two, 10 s on 8 (at most one
    episode per slot)."""
    from airec_jax.experiments.sweep_chunks import CompileClock, Estimator
    r = CellRun(CELL, have=6)
    r.measured = 10.0
    clock = CompileClock([])
    assert [sweep.eta_text(Estimator(), clock, [r], s) for s in (1, 2, 8)] == \
        ["00:40", "00:20", "00:10"]
