"""Sweeps: kill-safe resume, corrupt-cell detection, strict config validation, the CSV.

The subprocess tests run real tiger cells (POMCP, 8 episodes, a few budgets) through
``python3 -m airec_jax.cli sweep``; with the compilation cache warm each takes ~1-2 s.
"""
import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

from tests.helpers import (airec_in_process, assert_one_line_cli_error, kill_sweep_when,
                           load_script, sweep_args)

from airec_jax.experiments import presets, sweep
from airec_jax.config import ConfigError
from airec_jax.experiments.sweep_cells import cell_statistics

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TIGER_SIMS = [8, 16, 32]
EPISODES = 8
TIGER_TOML = f"""
seed = 0
episodes = {EPISODES}
[[problem]]
domain = "tiger"
planners = ["pomcp"]
sims = {TIGER_SIMS}
"""
# The killed-and-resumed fixture's sweep: its last budget costs far more than the first
# two (its own executable, and 64x the simulations), so the fixture's SIGKILL lands after
# two cells and before the third. With three tiny budgets the third cell could finish
# within one poll of the second (seen on a loaded 2-core machine).
KILLED_SIMS = [8, 16, 1024]
KILLED_TOML = TIGER_TOML.replace(f"sims = {TIGER_SIMS}", f"sims = {KILLED_SIMS}")
NAMES = [f"tiger-default-pomcp-{s}" for s in KILLED_SIMS]


def sweep_cmd(config, out, *extra):
    return [sys.executable, "-m", "airec_jax.cli", *sweep_args(config, out, *extra)]


def run_sweep_proc(config, out, *extra, timeout=300):
    return subprocess.run(sweep_cmd(config, out, *extra), cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def cell_files(out):
    d = os.path.join(out, "cells")
    if not os.path.isdir(d):
        return {}
    return {f[:-5]: os.path.join(d, f) for f in os.listdir(d)
            if f.endswith(".json") and not f.startswith(".")}


def snapshot(out):
    """{cell name: (mtime_ns, bytes)} of the finished cell files."""
    snap = {}
    for name, path in cell_files(out).items():
        with open(path, "rb") as f:
            snap[name] = (os.stat(path).st_mtime_ns, f.read())
    return snap


# The tests of this fixture share one worker: a module fixture runs once per worker
# that needs it, and this one plays a sweep twice.
_fixture_group = pytest.mark.xdist_group("sweep-killed-and-resumed")


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    """Start a tiger sweep, SIGKILL it once two cells are finished, then restart it."""
    tmp = tmp_path_factory.mktemp("sweep")
    config = tmp / "tiger.toml"
    config.write_text(KILLED_TOML)
    out = tmp / "out"
    code = kill_sweep_when(sweep_cmd(config, out), REPO, tmp / "first.log",
                           lambda: len(cell_files(out)) >= 2, "no two cells finished",
                           poll=0.02)
    assert code == -signal.SIGKILL
    before = snapshot(out)
    assert 2 <= len(before) < len(KILLED_SIMS), \
        f"killed too late to test resuming: {sorted(before)}"
    restart = run_sweep_proc(config, out)
    return dict(tmp=tmp, config=config, out=out, before=before, restart=restart)


# ---- (a) SIGKILL mid-sweep, then resume ----------------------------------------------------
@_fixture_group
def test_kill_loses_no_finished_cell_and_resume_skips_them(killed_and_resumed):
    r = killed_and_resumed
    before, restart, out = r["before"], r["restart"], r["out"]
    assert restart.returncode == 0, restart.stderr
    # every cell file that existed at the kill was complete
    for name, (_, data) in before.items():
        rec = json.loads(data)
        assert rec["cell_name"] == name and rec["episodes"] == EPISODES
    # the restart said which cells it skipped and left them alone
    skip_lines = [ln for ln in restart.stdout.splitlines() if ln.startswith("skip ")]
    assert len(skip_lines) == 1, restart.stdout
    for name in before:
        assert name in skip_lines[0]
    after = snapshot(out)
    for name, (mtime, data) in before.items():
        assert after[name] == (mtime, data), f"{name} was recomputed or rewritten"
    # ... and finished the rest, and nothing else
    assert sorted(after) == sorted(NAMES)
    done_lines = [ln.split()[1].rstrip(":") for ln in restart.stdout.splitlines()
                  if ln.startswith("done ")]
    assert sorted(done_lines) == sorted(set(NAMES) - set(before))
    assert not [f for f in os.listdir(os.path.join(out, "cells")) if f.startswith(".tmp-")]
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["cells"] == NAMES and prov["config"]["seed"] == 0
    assert len(prov["previous_runs"]) == 1          # the killed run is kept
    assert "sweep" in prov["command"]


@_fixture_group
def test_rerun_of_finished_sweep_does_nothing(killed_and_resumed):
    r = killed_and_resumed
    before = snapshot(r["out"])
    res = airec_in_process(*sweep_args(r["config"], r["out"], "--dry-run"))
    assert res.returncode == 0, res.stderr
    assert res.stdout.count(" done") == len(NAMES)
    assert snapshot(r["out"]) == before


# ---- (b) a truncated cell file is detected and recomputed ----------------------------------
@_fixture_group
def test_truncated_cell_is_detected_and_recomputed(killed_and_resumed, tmp_path):
    src = killed_and_resumed["out"]
    out = tmp_path / "out"
    shutil.copytree(src, out)
    victim = os.path.join(out, "cells", NAMES[1] + ".json")
    with open(victim, "rb") as f:
        good = json.loads(f.read())
    with open(victim, "r+b") as f:
        f.truncate(os.path.getsize(victim) // 2)
    before = snapshot(out)
    res = run_sweep_proc(killed_and_resumed["config"], out)
    assert res.returncode == 0, res.stderr
    assert f"redo {NAMES[1]}: cell file truncated or corrupt JSON" in res.stdout, res.stdout
    after = snapshot(out)
    for name in NAMES:
        if name != NAMES[1]:
            assert after[name] == before[name], f"{name} should have been skipped"
    rec = json.loads(after[NAMES[1]][1])
    assert rec["cell_hash"] == good["cell_hash"]
    assert rec["episode_returns"] == good["episode_returns"]   # same seed, same episodes


# ---- (c) invalid configs fail before any work ----------------------------------------------
BAD_CONFIGS = {
    "unknown_key": ("budget = 3\n" + TIGER_TOML, ["'budget'", "allowed:", "episodes"]),
    "unknown_problem_key": (TIGER_TOML + "simulations = [1]\n",
                            ["'simulations'", "allowed:", "planners"]),
    "bad_budget": (TIGER_TOML.replace("[8, 16, 32]", "[16, -4]"),
                   ["sims", "positive integer", "-4"]),
    "float_budget": (TIGER_TOML.replace("[8, 16, 32]", "[16, 32.0]"),
                     ["sims", "positive integer", "32.0"]),
    "unknown_domain": (TIGER_TOML.replace('"tiger"', '"tigre"'),
                       ["domain", "'tigre'", "allowed:", "maintenance"]),
    "unknown_planner": (TIGER_TOML.replace('["pomcp"]', '["pomcp", "ucb"]'),
                        ["planners", "'ucb'", "pomcp, pgs, rage"]),
    "empty_grid": ("seed = 0\nepisodes = 8\n", ["empty grid"]),
}


@pytest.mark.parametrize("case, in_process", [("unknown_key", False), ("bad_budget", True),
                                              ("unknown_domain", True)])
def test_invalid_config_cli_fails_before_work(case, in_process, tmp_path):
    # One case through the entry point; the others in this process (they fail before
    # any work, so a subprocess would only add its JAX import).
    text, words = BAD_CONFIGS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    out = tmp_path / "out"
    res = (airec_in_process(*sweep_args(config, out)) if in_process
           else run_sweep_proc(config, out, timeout=120))
    assert_one_line_cli_error(res, words, out)
    assert "done" not in res.stdout


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_invalid_config_messages(case, tmp_path):
    text, words = BAD_CONFIGS[case]
    config = tmp_path / "bad.toml"
    config.write_text(text)
    with pytest.raises(ConfigError) as e:
        sweep.config_cells(sweep.load_config(str(config)))
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize("raw, words", [
    ({"episodes": 0, "problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [4]}]},
     ["episodes", "positive integer"]),
    ({"seed": -1, "problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [4]}]},
     ["seed", "non-negative"]),
    ({"problem": [{"domain": "tiger", "planners": [], "sims": [4]}]},
     ["empty grid", "planners"]),
    ({"problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": []}]},
     ["empty grid", "sims"]),
    ({"problem": [{"domain": "maintenance", "settings": ["mid"], "planners": ["rage"],
                   "sims": [4]}]}, ["'mid'", "low, medium, high"]),
    ({"problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [4],
                   "options": {"alpah": 1.0}}]}, ["'alpah'", "alpha", "tau"]),
    ({"problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [4],
                   "options": {"alpha": "big"}}]}, ["alpha", "finite number"]),
    ({"problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [True]}]},
     ["sims", "positive integer"]),
])
def test_parse_config_rejects(raw, words):
    with pytest.raises(ConfigError) as e:
        sweep.config_cells(sweep.parse_config(raw, "t"))
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_validate_cells_catches_planner_domain_mismatch():
    cfg = sweep.parse_config({"problem": [{"domain": "tiger", "planners": ["rage"],
                                           "sims": [8]}]}, "t")
    with pytest.raises(ConfigError, match="tiger-default-rage-8"):
        sweep.validate_cells(sweep.config_cells(cfg, "t"), "t")


# ---- (d) the collected CSV matches the cell files ------------------------------------------
@_fixture_group
def test_summary_csv_matches_cell_files(killed_and_resumed):
    out = killed_and_resumed["out"]
    rows = sweep.read_summary_csv(os.path.join(out, "summary.csv"))
    with open(os.path.join(out, "summary.csv")) as f:
        header = f.readline().strip().split(",")
    assert tuple(header) == sweep.CSV_COLUMNS + sweep.CSV_EXTRA_COLUMNS
    files = cell_files(out)
    assert len(rows) == len(files) == len(NAMES)
    for row in rows:
        name = f"{row['domain']}-{row['setting']}-{row['planner']}-{row['sims']}"
        with open(files[name]) as f:
            rec = json.load(f)
        for k in sweep.CSV_COLUMNS:
            assert row[k] == rec[k], (name, k, row[k], rec[k])
        assert row["seed"] == 0 and row["episodes"] == EPISODES
        # the variant options from the record's config, its CPU seconds as kept
        assert (row["rollout"], row["rng"]) == (rec["config"]["rollout"], rec["config"]["rng"])
        assert row["cpu_seconds"] == rec["cpu_seconds"] is not None


# ---- in-process: executors, ordering, stale cells, the lock, presets -----------------------
def fake_summary(cell, value=1.0):
    """What run_cell returns for the part ``cell`` (episodes first_episode.. of it),
    every episode returning ``value``: consistent, so a sweep can merge and reread it."""
    from airec_jax.experiments.sweep_cells import cell_statistics
    n = cell.episodes - cell.first_episode
    s = {k: 0.0 for k in sweep.CSV_COLUMNS}
    arrays = {"episode_returns": [value] * n, "episode_undiscounted_returns": [value] * n,
              "episode_steps": [1] * n, "episode_terminal": [True] * n,
              "episode_belief_empty": [False] * n, "episode_intentions": {}}
    s.update(domain=cell.domain, setting=cell.setting, planner=cell.planner, sims=cell.sims,
             episodes=n, seed=cell.seed, first_episode=cell.first_episode,
             git_commit="g", jax_version="j", device="d", **arrays,
             **cell_statistics(arrays))
    return s


def test_pluggable_executors_and_stale_cells(tmp_path, capsys):
    cfg = sweep.parse_config({"episodes": 3, "problem": [
        {"domain": "tiger", "planners": ["pomcp"], "sims": [64, 8, 16]}]}, "t")
    cells = sweep.config_cells(cfg)
    assert [c.sims for c in cells] == [8, 16, 64]                   # cheap first
    calls = []

    def executor(cell):
        calls.append(cell.name)
        if cell.sims == 16:
            raise RuntimeError("boom")
        return fake_summary(cell)

    out = str(tmp_path)
    with pytest.raises(sweep.SweepFailed, match="tiger-default-pomcp-16"):
        sweep.run_sweep(cells, out, executor=executor, config=cfg, progress=False)
    assert calls == ["tiger-default-pomcp-8", "tiger-default-pomcp-16",
                     "tiger-default-pomcp-64"]                      # a failure goes on
    assert sorted(cell_files(out)) == ["tiger-default-pomcp-64", "tiger-default-pomcp-8"]

    class Imap:                                   # the parallel-executor protocol
        def __init__(self):
            self.seen = []

        def imap(self, todo):
            self.seen = [c.name for c in todo]
            for c in reversed(todo):
                yield c, fake_summary(c, 2.0)

    ex = Imap()
    res = sweep.run_sweep(cells, out, executor=ex, config=cfg, progress=False)
    assert ex.seen == ["tiger-default-pomcp-16"]                    # only the missing one
    assert res["tiger-default-pomcp-16"]["discounted_return_mean"] == 2.0

    # more episodes extend each cell: only episode 3 plays
    ex3 = Imap()
    res = sweep.run_sweep(sweep.config_cells(sweep.cap_config(cfg, episodes=4)), out,
                          executor=ex3, progress=False)
    assert len(ex3.seen) == 3 and all(r["episodes"] == 4 for r in res.values())
    assert [p["episodes"] for p in res["tiger-default-pomcp-8"]["parts"]] == [3, 1]
    # another request (another seed) is refused before any work, every file untouched ...
    cfg2 = sweep.cap_config(cfg, episodes=4, seed=1)
    cells2 = sweep.config_cells(cfg2)
    before = snapshot(out)
    ex2 = Imap()
    with pytest.raises(sweep.CellConflict, match=r"3 finished cell\(s\).*seed 0 -> 1"):
        sweep.run_sweep(cells2, out, executor=ex2, config=cfg2, progress=False)
    assert ex2.seen == [] and snapshot(out) == before
    # ... and with force, redone, each old file kept aside
    capsys.readouterr()
    sweep.run_sweep(cells2, out, executor=ex2, config=cfg2, progress=False, force=True)
    assert sorted(ex2.seen) == sorted(c.name for c in cells2)
    assert capsys.readouterr().out.count("replace tiger-default-pomcp-") == 3
    rows = sweep.read_summary_csv(os.path.join(out, "summary.csv"))
    assert [r["episodes"] for r in rows] == [4, 4, 4]
    kept = sorted(f for f in os.listdir(os.path.join(out, "cells")) if ".replaced-" in f)
    assert len(kept) == 3
    for f in kept:
        name = f.split(".json.replaced-")[0]
        assert before[name][1] == open(os.path.join(out, "cells", f), "rb").read()


def test_a_batch_given_up_is_said_and_played_cell_by_cell(tmp_path, monkeypatch):
    # The default executor plays a group as one batch; when that fails (here: refused),
    # the sweep log says so and why, and each cell then plays alone.
    from airec_jax.play import runner
    cells = [sweep.Cell("tests.play.test_batch_cells:TwoEarTiger", setting, "pomcp", 8, 3)
             for setting in ("sharp", "dull")]                  # one batch signature

    def refuse(requests):
        raise ConfigError("combined batch needs 9 GB,\n more than the 8 GB free")
    monkeypatch.setattr(runner, "evaluate_cells", refuse)
    alone = []
    monkeypatch.setattr(sweep, "local_executor",
                        lambda c: alone.append(c.name) or fake_summary(c))
    lines = []
    sweep.run_sweep(cells, str(tmp_path), progress=False, log=lines.append)
    notes = [line for line in lines if "not played together" in line]
    assert len(notes) == 1, lines
    assert sorted(alone) == sorted(c.name for c in cells) and len(cell_files(tmp_path)) == 2
    assert notes[0] == (f"batch of 2 cells ({alone[0]} ...) not played together "
                        f"(combined batch needs 9 GB, more than the 8 GB free); "
                        f"playing them one by one")


def test_second_sweep_on_same_folder_is_refused(tmp_path):
    cfg = sweep.parse_config({"problem": [{"domain": "tiger", "planners": ["pomcp"],
                                           "sims": [8]}]}, "t")
    with sweep._sweep_lock(str(tmp_path)):
        with pytest.raises(ConfigError, match="another sweep"):
            sweep.run_sweep(sweep.config_cells(cfg), str(tmp_path),
                            executor=fake_summary, progress=False)


def test_presets():
    p = sweep.config_cells(sweep.parse_config(presets.get("paper"), "paper"))
    m = {c.sims for c in p if c.domain == "maintenance"}
    a = {c.sims for c in p if c.domain == "assembly"}
    assert sorted(m) == [2 ** k for k in range(5, 18)]
    assert sorted(a) == [2 ** k for k in range(8, 18)]
    assert {c.planner for c in p} == {"pomcp", "rage", "pgs"}
    assert {c.setting for c in p if c.domain == "maintenance"} == {"low", "medium", "high"}
    assert {c.episodes for c in p} == {100} and {c.seed for c in p} == {0}
    q = sweep.config_cells(sweep.parse_config(presets.get("quick"), "quick"))
    assert {c.sims for c in q if c.domain == "maintenance"} == {32, 64, 128}
    assert {c.sims for c in q if c.domain == "assembly"} == {256}
    assert {c.planner for c in q} == {"pomcp", "rage"}
    q2 = presets.get("quick", max_sims=1024, pgs=True)
    assert q2["problem"][1]["sims"] == [256, 512, 1024]
    assert "pgs" in q2["problem"][0]["planners"]
    s = sweep.config_cells(sweep.parse_config(presets.get("smoke"), "smoke"))
    assert len(s) <= 8 and {c.episodes for c in s} == {8}
    with pytest.raises(ConfigError, match="allowed: paper, quick, smoke"):
        presets.get("full")
    for name in ("paper", "quick", "smoke"):                        # configs/ mirror presets
        path = os.path.join(REPO, "configs", f"{name}.toml")
        assert sweep.load_config(path) == sweep.parse_config(presets.get(name), name)


@_fixture_group
def test_verify_cells_script_reproduces_and_flags_changes(killed_and_resumed, tmp_path):
    # scripts/verify_cells.py on a cell the fixture's sweep wrote: it reproduces exactly,
    # a tampered copy beside it is DIFFERENT (exit 1), and a broken file among the inputs
    # stops the script before it plays any (exit 2).
    path = cell_files(killed_and_resumed["out"])["tiger-default-pomcp-8"]
    script = [sys.executable, os.path.join(REPO, "scripts", "verify_cells.py")]
    rec = json.load(open(path))
    rec["episode_steps"][0] += 1
    rec.update(cell_statistics(rec))        # tampered consistently: it still reads
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(rec))
    res = subprocess.run(script + [path, str(bad)], capture_output=True, text=True,
                         timeout=300)
    lines = res.stdout.splitlines()
    assert res.returncode == 1 and len(lines) == 2, res.stdout + res.stderr
    assert lines[0].startswith("tiger-default-pomcp-8.json: IDENTICAL"), lines[0]
    assert lines[1].startswith("bad.json: DIFFERENT in 1 of 8 episodes"), lines[1]
    # Only the first N episodes (--episodes): a change past them is not seen.
    res = subprocess.run(script + [str(bad), "--episodes", "1"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 1 and "DIFFERENT in 1 of 1 episodes" in res.stdout, res.stdout
    rec["episode_steps"][0] -= 1
    rec["episode_steps"][5] += 1
    rec.update(cell_statistics(rec))
    bad.write_text(json.dumps(rec))
    res = subprocess.run(script + [str(bad), "--episodes", "2"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith("bad.json: IDENTICAL; episodes 0..1 of 8"), res.stdout
    # --one-per-commit: of two cells of one folder and commit, the cheaper (then the first
    # by name) is kept; --list replays nothing.
    good = tmp_path / "a.json"
    good.write_text(open(path).read())
    res = subprocess.run(script + [str(bad), str(good), path, "--one-per-commit",
                                   "--episodes", "3", "--list"],
                         capture_output=True, text=True, timeout=300)
    listed = res.stdout.splitlines()
    assert res.returncode == 0 and len(listed) == 3, res.stdout + res.stderr
    at = f"(8 sims, played at {rec['git_commit'][:7]})"
    assert sorted(listed[1:]) == sorted([f"{good}: episodes 0..2 {at}",
                                         f"{path}: episodes 0..2 {at}"]), listed
    # A merged cell whose two parts name two commits: one range of each is replayed, at
    # its own offset (episode 5 is wrong, so the second range differs).
    rec["parts"] = [dict(first_episode=0, episodes=4, git_commit="aaaaaaa1"),
                    dict(first_episode=4, episodes=4, git_commit="bbbbbbb2")]
    bad.write_text(json.dumps(rec))
    res = subprocess.run(script + [str(bad), "--one-per-commit", "--episodes", "2"],
                         capture_output=True, text=True, timeout=300)
    out = res.stdout.splitlines()
    assert res.returncode == 1 and len(out) == 3, res.stdout + res.stderr
    assert out[1] == f"{bad}: IDENTICAL; " + out[1].split("; ", 1)[1]
    assert "episodes 0..1 of 8 (played at aaaaaaa)" in out[1], out[1]
    assert out[2].startswith(f"{bad}: DIFFERENT in 1 of 2 episodes"), out[2]
    assert "episodes 4..5 of 8 (played at bbbbbbb)" in out[2], out[2]
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    err = subprocess.run(script + [path, str(broken)], capture_output=True, text=True,
                         timeout=300)
    assert err.returncode == 2 and "corrupt JSON" in err.stderr and err.stdout == "", err


# ---- issue #13: finished results are never lost, bad input never reaches the work --------
@_fixture_group
def test_more_episodes_extend_a_cell_exactly_and_differing_requests_are_refused(
        killed_and_resumed, tmp_path):
    """4 episodes, then 8: only episodes 4..7 run, and the merged cell equals the fresh
    8-episode cell of the fixture. Fewer episodes or another seed change no byte."""
    config = tmp_path / "t8.toml"
    config.write_text(TIGER_TOML.replace(f"sims = {TIGER_SIMS}", "sims = [8]"))
    out = tmp_path / "out"
    name = "tiger-default-pomcp-8"
    first = run_sweep_proc(config, out, "--episodes", "4")
    assert first.returncode == 0, first.stderr
    second = run_sweep_proc(config, out)                          # the config's 8 episodes
    assert second.returncode == 0, second.stderr
    assert f"extend {name}: 4 episodes finished, playing 4..7" in second.stdout
    merged = json.loads(open(cell_files(out)[name]).read())
    fresh = json.loads(open(cell_files(killed_and_resumed["out"])[name]).read())
    for k in ("cell", "cell_hash", "episodes", "first_episode", *sweep.EPISODE_ARRAYS,
              "discounted_return_mean", "discounted_return_se", "undiscounted_return_mean",
              "undiscounted_return_se", "terminal_fraction", "mean_steps",
              "belief_empty_episodes"):
        assert merged[k] == fresh[k], k
    assert [p["episodes"] for p in merged["parts"]] == [4, 4]
    assert merged["wall_seconds"] == sum(p["wall_seconds"] for p in merged["parts"])
    assert all(p["finished_at"] for p in merged["parts"])        # each part says when
    assert merged["parts"][-1]["finished_at"] == merged["finished_at"]
    before = snapshot(out)
    for extra, words in ((["--episodes", "2"], ["episodes 8 -> 2"]),
                         (["--seed", "1"], ["seed 0 -> 1"])):
        res = airec_in_process(*sweep_args(config, out, *extra))    # refused: no work
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        for w in [name, "new --out", "--force", *words]:
            assert w in res.stderr, (w, res.stderr)
        assert snapshot(out) == before
    dry = airec_in_process(*sweep_args(config, out, "--dry-run"))
    assert dry.returncode == 0 and f"{name}" in dry.stdout and " done" in dry.stdout


def test_unreadable_inputs_are_one_line(tmp_path):
    folder = tmp_path / "cfg.toml"
    folder.mkdir()
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"seed = 0\n\xff\xfe\n")
    for path, words in ((folder, ["is a folder"]), (binary, ["not UTF-8"])):
        with pytest.raises(ConfigError) as e:
            sweep.load_config(str(path))
        assert "\n" not in str(e.value) and all(w in str(e.value) for w in words)
    # a budget beyond the domain's key space is refused by the sweep's preflight
    with pytest.raises(ConfigError, match=r"cell maintenance-medium-pomcp-8000000: sims "
                                          r"must be at most 7669583"):
        sweep.prepare({"problem": [{"domain": "maintenance", "planners": ["pomcp"],
                                    "sims": [8000000]}]})
    # a cell file that is not UTF-8 is corrupt: redone with a notice, named by plot
    cell = sweep.Cell("tiger", "default", "pomcp", 8, 3)
    os.makedirs(tmp_path / "out" / "cells")
    open(sweep.cell_path(str(tmp_path / "out"), cell), "wb").write(b"\xff\xfe{")
    assert sweep.check_cell_file(str(tmp_path / "out"), cell) == (None, "corrupt (not UTF-8)")
    from airec_jax.cli.sweep_cli import plot_warnings
    assert plot_warnings(str(tmp_path / "out")) == [
        f"warning: skipped cell file {cell.name}.json: corrupt (not UTF-8)"]


@_fixture_group
def test_closed_stdout_does_not_kill_the_sweep(killed_and_resumed):
    """``airec sweep ... | head -1``: the reader has gone; the command still succeeds."""
    proc = subprocess.Popen(sweep_cmd(killed_and_resumed["config"], killed_and_resumed["out"],
                                      "--dry-run"), cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_compile_only_compiles_one_executable_per_bucket_and_plays_nothing(tmp_path):
    # Tiger at 8, 16 and 32 sims: one capacity bucket, so one executable for three cells.
    config = tmp_path / "tiger.toml"
    config.write_text(TIGER_TOML)
    out = tmp_path / "out"
    res = run_sweep_proc(config, out, "--compile-only")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert lines[-1].startswith("1 executable(s) for 3 cell(s)"), res.stdout
    assert sum("shares the executable of" in line for line in lines) == 2, res.stdout
    assert cell_files(out) == {}


def test_a_parallel_sims_cell_is_the_same_cell_only_at_the_burst_it_was_played_with():
    """With parallel_sims > 1 the rollout burst changes the episodes, so a record of a
    cell that leaves the burst to its domain's default is reused or extended only if it
    was played with the burst this code uses (Assembly's default went from 1 to 4 and
    left a committed W = 16 cell that no longer replayed); with W = 1 the burst is free.
    verify_cells replays such records with their recorded burst, and refuses one that
    predates recording it instead of calling it DIFFERENT."""
    from airec_jax.experiments.sweep_cells import cell_differences, schedule_burst
    w16 = sweep.Cell("assembly", "default", "pomcp", 64, 4, options=(("parallel_sims", 16),))
    w1 = sweep.Cell("assembly", "default", "pomcp", 64, 4)
    pinned = sweep.Cell("assembly", "default", "pomcp", 64, 4,
                        options=(("parallel_sims", 16), ("rollout_burst", 2)))
    assert (schedule_burst(w16), schedule_burst(w1), schedule_burst(pinned)) == (4, None, 2)
    assert schedule_burst(sweep.Cell("maintenance", "medium", "pomcp", 64, 4,
                                     options=(("parallel_sims", 8),))) == 1

    def record(cell, burst):
        rec = {"cell": cell.identity(), "cell_hash": cell.hash}
        return rec if burst is None else dict(rec, rollout_burst=burst)

    assert cell_differences(record(w16, 4), w16) == {}
    assert cell_differences(record(w16, 1), w16) == {"rollout_burst": (1, 4)}
    assert cell_differences(record(w16, None), w16) == {"rollout_burst": (None, 4)}
    assert cell_differences(record(w1, None), w1) == {}           # W = 1: any burst
    assert cell_differences(record(w1, 1), w1) == {}
    assert cell_differences(record(pinned, 2), pinned) == {}
    more = sweep.Cell("assembly", "default", "pomcp", 64, 8, options=(("parallel_sims", 16),))
    assert cell_differences(record(w16, 4), more) == {"episodes": (4, 8)}   # extendable
    assert cell_differences(record(w16, 1), more) == {"episodes": (4, 8),   # not: differs
                                                      "rollout_burst": (1, 4)}

    vc = load_script("verify_cells")
    assert vc.replay_options(record(w16, 1)) == {"parallel_sims": 16, "rollout_burst": 1}
    assert vc.replay_options(record(w16, None)) is None
    assert vc.replay_options(record(pinned, 4)) == {"parallel_sims": 16, "rollout_burst": 2}
    assert vc.replay_options(record(w1, None)) == {}
