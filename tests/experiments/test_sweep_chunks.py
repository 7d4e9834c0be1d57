"""Chunked cells: a cell played in chunks, killed mid-cell and resumed, equals one
uninterrupted run in every field; schema-1 files are replayed (each episode checked)
before they are extended; chunk sizes follow the measured time per episode; cell files
are validated when read.

Tiger cells at 8 sims (the suite's smallest shapes) with chunks of 2 episodes.
"""
import json
import os
import signal
import subprocess
import sys

import pytest

from tests.helpers import (airec_in_process, assert_one_line_cli_error, kill_sweep_when,
                           sweep_args)

from airec_jax.experiments import sweep
from airec_jax.model import registry
from airec_jax.experiments.sweep_cells import (EPISODE_ARRAYS, EPISODE_COLUMNS, cell_statistics,
                                   read_cell_file, validate_record)
from airec_jax.experiments.sweep_chunks import (CHUNK_SECONDS, CellRun, CompileClock, Estimator,
                                                floor_pow2)

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EPISODES = 12
# Two settings of one domain: the default executor plays them as one batch, so this
# also checks that batched cells chunk the same way.
TOML = f"""
seed = 0
episodes = {EPISODES}
[[problem]]
domain = "tests.play.test_batch_cells:TwoEarTiger"
settings = ["sharp", "dull"]
planners = ["pomcp"]
sims = [8]
"""
# Fields that say how and when a record was made, not what it holds.
EXECUTION_KEYS = {"wall_seconds", "cpu_seconds", "compile_seconds", "sims_per_second", "parts",
                  "finished_at", "command", "git_commit", "lanes_per_device", "devices",
                  "batch_cells", "batch_episodes", "config_hash", "xla_loops"}


def assert_same_cell(merged: dict, fresh: dict):
    """Every field equal but how and when each part ran."""
    keys = (set(merged) | set(fresh)) - EXECUTION_KEYS
    diff = sorted(k for k in keys if merged.get(k) != fresh.get(k))
    assert not diff, {k: (merged.get(k), fresh.get(k)) for k in diff}


def cells(out):
    """{cell name: file} of OUT/cells, keyed by the name each record holds (a file name
    spells a user domain's ':' as '_'; the sweep's messages use the name)."""
    d = os.path.join(out, "cells")
    if not os.path.isdir(d):
        return {}
    found = {}
    for f in os.listdir(d):
        if f.endswith(".json") and not f.startswith("."):
            path = os.path.join(d, f)
            try:
                with open(path) as fh:
                    found[json.load(fh).get("cell_name", f[:-5])] = path
            except (OSError, ValueError):
                found[f[:-5]] = path
    return found


def episodes_on_disk(out):
    n = {}
    for name, path in cells(out).items():
        try:
            with open(path) as f:
                n[name] = json.load(f)["episodes"]
        except (OSError, ValueError, KeyError):
            pass
    return n


def load(path):
    with open(path) as f:
        return json.load(f)


_group = pytest.mark.xdist_group("sweep-chunks")


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """The same cells played uninterrupted, in one batch (no chunking)."""
    tmp = tmp_path_factory.mktemp("fresh")
    (tmp / "c.toml").write_text(TOML)
    res = airec_in_process(*sweep_args(tmp / "c.toml", tmp / "out",
                                       "--chunk-episodes", str(EPISODES)))
    assert res.returncode == 0, res.stderr
    return {name: load(path) for name, path in cells(tmp / "out").items()}


@_group
def test_killed_mid_cell_resumes_and_equals_an_uninterrupted_run(fresh, tmp_path):
    """SIGKILL a chunked sweep once its cells hold some but not all episodes, rerun the
    same command: it goes on after the last chunk, and every cell equals the
    uninterrupted run in every field (intention metrics included)."""
    (tmp_path / "c.toml").write_text(TOML)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "airec_jax.cli",
           *sweep_args(tmp_path / "c.toml", out, "--chunk-episodes", "2")]
    def some_but_not_all():
        n = episodes_on_disk(out)
        return len(n) == 2 and all(0 < v < EPISODES for v in n.values())
    code = kill_sweep_when(cmd, REPO, tmp_path / "first.log", some_but_not_all,
                           "no chunk finished", poll=0.002)
    assert code == -signal.SIGKILL
    at_kill = episodes_on_disk(out)
    assert all(0 < v < EPISODES and v % 2 == 0 for v in at_kill.values()), at_kill
    for path in cells(out).values():            # what the kill left is a usable cell
        rec, problem = read_cell_file(path)
        assert problem is None and rec["episodes"] == len(rec["episode_returns"])
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    for name, v in at_kill.items():             # resumed after the last chunk
        assert f"extend {name}: {v} episodes finished, playing {v}..{EPISODES - 1}" \
            in again.stdout, again.stdout
    assert again.stdout.count("chunk ") + again.stdout.count("done ") >= 2
    for name, path in cells(out).items():
        merged = load(path)
        assert merged["episodes"] == EPISODES
        assert_same_cell(merged, fresh[name])
        assert merged["intentions"] and merged[EPISODE_COLUMNS]
        assert sum(p["episodes"] for p in merged["parts"]) == EPISODES
        assert all(p["episodes"] == 2 for p in merged["parts"])
        assert all(p["batch_cells"] == 2 for p in merged["parts"])    # batched chunks
        # the rate of what ran, as a fresh batched record gives it (the batches')
        assert merged["sims_per_second"] == pytest.approx(
            sum(p["batch_sims"] for p in merged["parts"]) / merged["wall_seconds"])


def _as_schema1(rec):
    """What a cell file looked like before per-episode flags and intention columns."""
    old = {k: v for k, v in rec.items()
           if k not in ("episode_terminal", "episode_belief_empty", EPISODE_COLUMNS,
                        "batch_episodes")}
    old["schema_version"] = 1
    return old


@_group
def test_schema1_file_is_replayed_checked_then_extended(fresh, tmp_path):
    """A schema-1 cell asked for more episodes: its episodes are replayed (the old file
    stays readable until the replay passes it), then the rest play; the result equals
    a fresh cell in every field. A replayed episode that differs stops that cell."""
    name = "tests.play.test_batch_cells:TwoEarTiger-sharp-pomcp-8"
    cfg = sweep.parse_config({"seed": 0, "episodes": 4, "problem": [
        {"domain": "tests.play.test_batch_cells:TwoEarTiger", "settings": ["sharp"],
         "planners": ["pomcp"], "sims": [8]}]})
    out = str(tmp_path / "out")
    sweep.run_sweep(sweep.config_cells(cfg), out, config=cfg, progress=False,
                    log=lambda *a: None)
    path = cells(out)[name]
    old = _as_schema1(load(path))
    with open(path, "w") as f:
        json.dump(old, f)
    assert read_cell_file(path)[1] is None               # a schema-1 file still reads

    seen = []                       # the main file's episodes after every round

    class Watch(sweep.BatchedLocalExecutor):
        def imap(self, todo):
            for c, s in super().imap(todo):
                yield c, s
                seen.append(load(path)["episodes"])

    cfg8 = sweep.cap_config(cfg, episodes=8)
    lines = []
    res = sweep.run_sweep(sweep.config_cells(cfg8), out, executor=Watch(), config=cfg8,
                          progress=False, log=lines.append, chunk_episodes=2)
    assert any(ln.startswith(f"upgrade {name}: its file of 4 episodes") for ln in lines)
    assert seen[0] == 4, seen                   # replaying 0..1: the old file stays
    assert seen[-1] == 8 and not os.path.exists(path + ".replay")
    rec = load(path)
    assert rec == res[name] and rec["episodes"] == 8
    assert rec["episode_returns"][:4] == old["episode_returns"]
    assert [p["episodes"] for p in rec["parts"]] == [2, 2, 2, 2]
    # equal to the first 8 episodes of the uninterrupted 12-episode run, every
    # per-episode list and every statistic
    f = fresh[name]
    first8 = {k: f[k][:8] for k in EPISODE_ARRAYS}
    first8[EPISODE_COLUMNS] = {v: {m: col[:8] for m, col in cols.items()}
                               for v, cols in f[EPISODE_COLUMNS].items()}
    first8.update(cell_statistics(first8))
    assert {k: rec[k] for k in first8} == first8

    # A schema-1 file whose episode 1 was changed (consistently): the replay stops
    tampered = dict(old)
    tampered["episode_returns"] = list(old["episode_returns"])
    tampered["episode_returns"][1] += 1.0
    from airec_jax.stats import mean_se
    tampered["discounted_return_mean"], tampered["discounted_return_se"] = \
        mean_se(tampered["episode_returns"])
    with open(path, "w") as f:
        json.dump(tampered, f)
    before = open(path, "rb").read()
    lines = []
    with pytest.raises(sweep.SweepFailed, match=name.replace(".", r"\.")):
        sweep.run_sweep(sweep.config_cells(cfg8), out, config=cfg8, progress=False,
                        log=lines.append, chunk_episodes=2)
    assert open(path, "rb").read() == before        # the old file is untouched


def test_chunk_sizes_follow_the_measured_time_per_episode():
    c = sweep.Cell("maintenance", "medium", "rage", 131072, 100)
    est = Estimator()
    # nothing measured: a guess from max_steps and the budget, small chunks
    s, where = est.seconds(CellRun(c))
    assert where == "a guess" and s == 100 * 131072 * 2e-5
    assert est.chunk_episodes([CellRun(c)]) == floor_pow2(CHUNK_SECONDS / s) == 2
    # a finished cell of the same domain and planner at another budget, scaled by sims
    est.add({"domain": "maintenance", "planner": "rage", "sims": 8192, "episodes": 20,
             "wall_seconds": 60.0, "batch_cells": 3, "batch_episodes": 60})
    s, where = est.seconds(CellRun(c))
    assert where == "maintenance rage at 8192 sims" and s == pytest.approx(16.0)
    # three cells in one batch: K * 3 * 16 s <= 600 s, rounded down to a power of two
    runs = [CellRun(c), CellRun(c), CellRun(c)]
    assert est.chunk_episodes(runs) == 8 and 8 * 3 * 16 <= CHUNK_SECONDS < 16 * 3 * 16
    # what this sweep measured wins; an explicit K wins over everything
    runs[0].measured = 100.0
    assert est.seconds(runs[0]) == (100.0, "measured")
    assert est.chunk_episodes(runs) == 4                    # 600 / (100 + 16 + 16)
    assert est.chunk_episodes(runs, explicit=5) == 5
    # the ETA: episodes left times seconds per episode
    r = CellRun(c, have=90, measured=10.0)
    assert est.remaining([r]) == 100.0 and r.next_chunk(16).episodes == 100
    assert r.next_chunk(4).first_episode == 90 and r.next_chunk(4).episodes == 94
    assert [floor_pow2(x) for x in (0.3, 1, 2, 3, 4, 1000)] == [1, 1, 2, 2, 4, 512]


def test_budgets_of_one_bucket_play_chunks_of_one_shape(monkeypatch):
    # K is sized for the bucket's largest budget, so the budgets of one capacity bucket
    # play batches of one shape and share one executable (a cold `airec sweep --preset
    # paper --compile-only` at factor 8 compiles 18 executables, not 54).
    est = Estimator()
    est.add({"domain": "maintenance", "planner": "rage", "sims": 8192, "episodes": 20,
             "wall_seconds": 60.0, "batch_cells": 3, "batch_episodes": 60})
    k = lambda sims: est.chunk_episodes([CellRun(sweep.Cell("maintenance", "medium",
                                                            "rage", sims, 100))])
    # factor 2 (the default; the tests run at 8): each doubling budget is its own
    # bucket, chunks halve with it
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "2")
    assert [k(s) for s in (4096, 8192, 16384)] == [1024, 512, 256]
    assert k(3000) == k(4096)               # a budget between buckets: sized for its bucket
    monkeypatch.setenv("AIREC_CAPACITY_FACTOR", "8")
    assert [k(s) for s in (4096, 8192, 16384)] == [256] * 3        # bucket 16384
    assert [k(s) for s in (32768, 65536, 131072)] == [32] * 3       # bucket 131072
    # ... so their first batches (one chunk of each of three settings) share one executable
    from airec_jax.play.runner import executable_key
    keys = {executable_key("maintenance", "medium", planner, s, 3 * k(s))
            for s in (4096, 8192, 16384) for planner in ("pgs", "rage")}
    assert len(keys) == 1
    # a bucket whose tree would not fit the key space runs at its exact budget
    from airec_jax.search import capacity
    dom = registry.get("maintenance", "medium").domain
    big = capacity.max_simulations(dom)
    assert capacity.sims_capacity(dom, big) == big < capacity.bucket(big)


def test_rounds_play_the_least_advanced_cells_first(tmp_path):
    """Every round gives each unfinished cell a chunk, the least advanced first, so a
    sweep stopped and resumed again and again (each session restarting a round) still
    advances its cells alike instead of always starting with the cheapest."""
    from tests.experiments.test_sweep import fake_summary
    cheap, dear = (sweep.Cell("tiger", "default", "pomcp", s, 4) for s in (8, 16))
    out = str(tmp_path)
    half = sweep.Cell("tiger", "default", "pomcp", 8, 2)     # the cheap cell: 2 of 4 done
    os.makedirs(os.path.join(out, "cells"))
    with open(sweep.cell_path(out, cheap), "w") as f:
        json.dump(dict(fake_summary(half), finished_at="t", cell=half.identity(),
                       cell_name=half.name, cell_hash=half.hash), f)
    order = []

    def executor(c):
        order.append((c.sims, c.first_episode))
        return fake_summary(c)
    sweep.run_sweep([cheap, dear], out, executor=executor, progress=False,
                    log=lambda *a: None, chunk_episodes=1)
    # round 1: 16 sims (0/4) before 8 sims (2/4); then 1/4 before 3/4; then 16 alone
    assert order == [(16, 0), (8, 2), (16, 1), (8, 3), (16, 2), (16, 3)]


def test_the_eta_counts_the_compilations_still_to_come(tmp_path, capsys):
    """A sweep's ETA is its run time plus the compilation left: before any batch has
    compiled it names how many are to come (the smoke preset's first line said "ETA 00:05"
    and the sweep took three minutes, nearly all compiling); then the mean compile of the
    batches started so far times those not started."""
    from tests.experiments.test_sweep import fake_summary
    c8, c16, c64 = (sweep.Cell("tiger", "default", "pomcp", s, 2) for s in (8, 16, 64))
    runs = [CellRun(c) for c in (c8, c16, c64)]
    clock = CompileClock([[runs[0]], runs[1:]])     # two batches: 8 alone, 16 with 64
    assert (clock.waiting(), clock.remaining()) == (2, None)
    clock.add(c16.name, 30.0)
    clock.add(c64.name, 90.0)                       # the same batch: counted once
    assert (clock.waiting(), clock.remaining()) == (1, 30.0)
    unknown = CompileClock([[runs[1]], [runs[2]]])
    unknown.add(c16.name, None)                     # started, but no figure
    assert (unknown.waiting(), unknown.remaining()) == (1, None)
    runs[0].have = 2                                # finished: nothing left to compile
    assert (clock.waiting(), clock.remaining()) == (0, 0.0)

    compiles = iter([10.0, 20.0, 0.0])

    def executor(c):                                # one batch per cell
        return dict(fake_summary(c), compile_seconds=next(compiles))
    lines = []
    sweep.run_sweep([c8, c16, c64], str(tmp_path), executor=executor, progress=False,
                    log=lines.append, chunk_episodes=2)
    assert "of run time + 3 compilations (a compilation takes seconds" in lines[0]
    assert "compilation" not in sweep.eta_text(Estimator(), CompileClock([]), [])
    done = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("done ")]
    # the run time left is under a second here (Tiger at 8..64 sims): the rest compiles
    assert [ln.rsplit("ETA ", 1)[1] for ln in done] == ["00:20)", "00:15)", "00:00)"]


def test_a_record_from_its_parts_gives_seconds_per_episode():
    from airec_jax.experiments.sweep_cells import seconds_per_episode
    rec = {"episodes": 4, "wall_seconds": 9.0, "batch_cells": 1, "parts": [
        {"episodes": 2, "wall_seconds": 4.0, "batch_episodes": 4},       # 1 s/episode
        {"episodes": 2, "wall_seconds": 6.0, "batch_cells": 3}]}         # 1 s/episode
    assert seconds_per_episode(rec) == 1.0
    assert seconds_per_episode({"episodes": 2, "wall_seconds": 0.0}) is None


def _record(n=3):
    arrays = {"episode_returns": [1.0, -2.0, 0.5][:n],
              "episode_undiscounted_returns": [1.0, -2.0, 0.5][:n],
              "episode_steps": [3, 4, 5][:n], "episode_terminal": [True, False, True][:n],
              "episode_belief_empty": [False, False, True][:n],
              EPISODE_COLUMNS: {"side": {"accuracy": [1.0, None, 0.5][:n]}}}
    return {"episodes": n, **arrays, **cell_statistics(arrays)}


@pytest.mark.parametrize("edit, words", [
    (lambda r: r.update(discounted_return_mean=999.0), "discounted_return_mean is 999.0"),
    (lambda r: r.update(episodes=4), "episode_returns has 3 values for 4 episodes"),
    (lambda r: r.update(episode_returns="1,2,3"), "episode_returns is not a list"),
    (lambda r: r.pop("episode_returns"), "episode_returns is missing"),
    (lambda r: r.update(episode_steps=[3, 4, 5.5]), "not an integer"),
    (lambda r: r.update(episode_terminal=[1, 0, 1]), "not a bool"),
    (lambda r: r.update(terminal_fraction=1.0), "terminal_fraction is 1.0"),
    (lambda r: r.update(belief_empty_episodes=0), "belief_empty_episodes is 0"),
    (lambda r: r["intentions"]["side"].update(accuracy=0.1), "intentions is"),
    (lambda r: r.update(episodes=True), "not a positive integer"),
    (lambda r: r[EPISODE_COLUMNS]["side"].update(needs=[0, 1, 0]),
     "needs without recognised"),
])
def test_inconsistent_records_are_refused(edit, words):
    rec = _record()
    assert validate_record(rec) is None
    assert rec["terminal_fraction"] == 2 / 3 and rec["belief_empty_episodes"] == 1
    assert rec["intentions"]["side"]["accuracy"] == 0.75        # None skipped
    edit(rec)
    problem = validate_record(rec)
    assert problem and words in problem, problem


def test_a_cell_with_non_finite_returns_reads_as_written():
    """A domain's -inf penalty or a NaN reward gives NaN statistics: the file the sweep
    writes must read back (NaN equals NaN as JSON), not be redone on every run."""
    rec = _record()
    rec["episode_returns"] = [1.0, float("-inf"), float("nan")]
    rec.update(cell_statistics(rec))
    back = json.loads(json.dumps(rec))
    assert validate_record(back) is None


def test_a_hand_edited_cell_is_redone_not_summed(fresh, tmp_path):
    """A cell file whose mean was edited to 999 is 'inconsistent: will redo it' in a dry
    run and never reaches summary.csv."""
    (tmp_path / "c.toml").write_text(TOML)
    out = tmp_path / "out"
    os.makedirs(out / "cells")
    for name, rec in fresh.items():
        rec = dict(rec, discounted_return_mean=999.0)
        with open(out / "cells" / sweep.cell_file_name(name), "w") as f:
            json.dump(rec, f)
    dry = airec_in_process(*sweep_args(tmp_path / "c.toml", out, "--dry-run"))
    assert dry.returncode == 0, dry.stderr
    assert dry.stdout.count("inconsistent (discounted_return_mean is 999.0") == 2
    assert dry.stdout.count("will redo it") == 2
    sweep.write_summary_csv(str(out))
    assert "999" not in (out / "summary.csv").read_text()


@pytest.mark.parametrize("value", ["0", "-3", "x"])
def test_chunk_episodes_must_be_positive(value, tmp_path):
    (tmp_path / "c.toml").write_text(TOML)
    res = airec_in_process(*sweep_args(tmp_path / "c.toml", tmp_path / "out",
                                       "--chunk-episodes", value))
    assert_one_line_cli_error(res, ["chunk-episodes"], prefix="airec sweep: error:")
    assert not os.path.exists(tmp_path / "out")


def test_chunk_episodes_in_a_config(tmp_path):
    raw = {"chunk_episodes": 0, "problem": [{"domain": "tiger", "planners": ["pomcp"],
                                             "sims": [8]}]}
    with pytest.raises(sweep.ConfigError, match="chunk_episodes must be a positive"):
        sweep.parse_config(raw, "t")
    cfg = sweep.parse_config(dict(raw, chunk_episodes=3), "t")
    assert cfg["chunk_episodes"] == 3
    # how a cell is cut changes no number: not part of the config hash
    assert sweep.config_hash(cfg) == sweep.config_hash(dict(cfg, chunk_episodes=7))



def test_compile_only_compiles_the_first_chunks_shape(tmp_path, monkeypatch):
    """--compile-only compiles what the sweep plays first: one chunk of each cell of a
    batch (here 2 settings x 2 episodes), not the whole cells."""
    from airec_jax.play import runner
    seen = []
    monkeypatch.setattr(runner, "compile_cell",
                        lambda **kw: seen.append(kw) or {"seconds": 0.0, "reused": False})
    (tmp_path / "c.toml").write_text(TOML)
    res = airec_in_process(*sweep_args(tmp_path / "c.toml", tmp_path / "out",
                                       "--compile-only", "--chunk-episodes", "2"))
    assert res.returncode == 0, res.stderr
    assert [kw["episodes"] for kw in seen] == [4]
    assert "1 executable(s) for 2 cell(s) in 1 batch(es)" in res.stdout


def test_a_merged_cell_reports_the_rate_of_what_ran():
    """sims_per_second of a merged cell: the parts' batch simulations over their summed
    seconds, as a fresh batched record reports its batch's rate (by hand: 32 sims/s for
    10 s and 16 sims/s for 10 s make 480 simulations in 20 s, 24 sims/s)."""
    from tests.experiments.test_sweep import fake_summary
    from airec_jax.experiments.sweep_cells import merge_parts
    a = dict(fake_summary(sweep.Cell("tiger", "default", "pomcp", 8, 2)),
             wall_seconds=10.0, compile_seconds=1.0, sims_per_second=32.0, batch_cells=2)
    b = dict(fake_summary(sweep.Cell("tiger", "default", "pomcp", 8, 4, first_episode=2)),
             wall_seconds=10.0, compile_seconds=0.0, sims_per_second=16.0, batch_cells=2)
    merged = merge_parts(a, b)
    assert [p["batch_sims"] for p in merged["parts"]] == [320.0, 160.0]
    assert merged["sims_per_second"] == 24.0 and merged["wall_seconds"] == 20.0


def test_a_merged_cell_sums_cpu_seconds_only_when_every_part_has_them():
    """cpu_seconds of a merged cell: the parts' sum; unknown (None) when a part was
    written before CPU time was kept, never the last part's value alone."""
    from tests.experiments.test_sweep import fake_summary
    from airec_jax.experiments.sweep_cells import merge_parts
    a = dict(fake_summary(sweep.Cell("tiger", "default", "pomcp", 8, 2)), cpu_seconds=3.5)
    b = dict(fake_summary(sweep.Cell("tiger", "default", "pomcp", 8, 4, first_episode=2)),
             cpu_seconds=1.25)
    merged = merge_parts(a, b)
    assert merged["cpu_seconds"] == 4.75
    assert [p["cpu_seconds"] for p in merged["parts"]] == [3.5, 1.25]
    old = {k: v for k, v in a.items() if k != "cpu_seconds"}
    assert merge_parts(old, b)["cpu_seconds"] is None
