"""The fault-injection pass of issue 26 as tests: inputs that reached a traceback, a hang
or a device file now give one line before any work.

One test (or parametrised family) per class: numeric ranges (CLI, sweep config, API),
paths (empty names, special files, a sweep folder's own files), Ctrl-C on every command,
conflicting flags. Everything runs in this process and refuses before any planning:
``no_play`` makes a test fail if an episode batch would compile or play. One real
subprocess case (Ctrl-C) keeps the entry point itself covered.
"""
import json
import os
import re
import stat
import subprocess
import sys

import pytest

from airec_jax.play import runner
from airec_jax.config import ConfigError
from tests.helpers import airec_in_process, assert_one_line_cli_error, sweep_args

TINY_TOML = """
seed = 0
episodes = 2
[[problem]]
domain = "tiger"
planners = ["pomcp"]
sims = [8]
{options}
"""
CELL = "tiger-default-pomcp-8"
TIGER = ["--domain", "tiger", "--sims", "8", "--episodes", "2"]


@pytest.fixture
def no_play(monkeypatch):
    """Any compile or play of an episode batch fails the test: every refusal here must
    come before work."""
    def played(*a, **k):
        raise AssertionError("an episode batch was compiled or played")
    monkeypatch.setattr(runner, "_play", played)
    monkeypatch.setattr(runner, "compile_cell", played)


def tiny_config(tmp_path, options=""):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_TOML.format(options=options))
    return path


def listing(folder):
    return sorted((p, os.lstat(os.path.join(d, p)).st_mode)
                  for d, dirs, files in os.walk(folder) for p in dirs + files)


# ---- 3. every numeric option has a range the engine can hold -------------------------
@pytest.mark.parametrize("flag, value, needle", [
    # int32 counts: above 2^31 - 1 JAX stopped with an OverflowError traceback
    ("--transform-attempts", 2 ** 31, "transform-attempts must be at most 2147483647"),
    ("--expand-after", 3_000_000_000, "expand-after must be at most 2147483647"),
    ("--rejection-rounds", 2 ** 40, "rejection-rounds must be at most 2147483647"),
    ("--max-depth", 2 ** 31, "max-depth must be at most 2147483647"),
    # unrolled: 2000 built a Python loop of 2000 steps and hung
    ("--rollout-burst", 2000, "rollout-burst must be at most 32"),
    ("--rollout-burst", 33, "unrolled into the compiled search loop"),
    ("--seed", 2 ** 32, "seed must be at most 4294967295 (2^32 - 1)"),
])
def test_numeric_ranges_on_the_command_line(flag, value, needle, no_play):
    for cmd in ("run", "bench"):
        assert_one_line_cli_error(airec_in_process(cmd, *TIGER, flag, str(value)),
                                  [f"argument {flag}", needle],
                                  prefix=f"airec {cmd}: error:")


@pytest.mark.parametrize("options, needle", [
    ("options = { transform_attempts = 3000000000 }",
     "problem[0].options.transform_attempts must be at most 2147483647"),
    ("options = { rollout_burst = 2000 }", "problem[0].options.rollout_burst must be at "
                                           "most 32"),
])
def test_numeric_ranges_in_a_sweep_config(tmp_path, options, needle, no_play):
    out = tmp_path / "out"
    res = airec_in_process(*sweep_args(tiny_config(tmp_path, options), out, "--dry-run"))
    assert_one_line_cli_error(res, [needle], out=out)
    res = airec_in_process(*sweep_args(tiny_config(tmp_path), out, "--episodes",
                                       str(2 ** 31)))
    assert_one_line_cli_error(res, ["episodes must be at most 2147483647"], out=out,
                              prefix="airec sweep: error:")


def test_numeric_ranges_and_types_in_the_api(no_play):
    from airec_jax import evaluate, evaluate_cells
    from airec_jax.experiments import sweep
    tiny = dict(sims=8, episodes=2)
    for kw, needle in [
            (dict(transform_attempts=2 ** 40), "transform_attempts must be at most"),
            (dict(expand_after=2 ** 40), "expand_after must be at most 2147483647"),
            (dict(rollout_burst=2000), "rollout_burst must be at most 32"),
            (dict(seed=2 ** 32), "seed must be at most 4294967295"),
            (dict(seed=2 ** 64), "seed must be at most 4294967295"),
            (dict(first_episode=2 ** 32), "first_episode must be at most 4294967295"),
            (dict(first_episode=2 ** 32 - 1, episodes=2),
             "first_episode + episodes must be at most 2^32")]:
        with pytest.raises(ConfigError, match=re.escape(needle)):
            evaluate("tiger", **dict(tiny, **kw))
    runner.check_episode_range(2 ** 32 - 2, 2)      # the last index 2^32 - 1 is its own
    with pytest.raises(TypeError, match="log must be a callable"):
        evaluate("tiger", log="x", **tiny)
    with pytest.raises(TypeError, match="requests must be a list of dicts"):
        evaluate_cells("tiger")
    with pytest.raises(TypeError, match=r"requests\[0\] must be a dict"):
        evaluate_cells(["tiger"])
    with pytest.raises(ConfigError, match="episodes must be at most 2147483647"):
        sweep.prepare(TINY_TOML_RAW, episodes=2 ** 31)
    # Planner seeds: the run's range (2^32 aliased seed 0; 2^64 stopped inside JAX)
    from airec_jax import Planner
    planner = Planner("tiger", sims=8)
    for seed in (2 ** 32, 2 ** 64):
        with pytest.raises(ConfigError, match="seed must be at most 4294967295"):
            planner.initial_belief(seed=seed)
    with pytest.raises(ConfigError, match="transform_attempts must be at most"):
        Planner("tiger", sims=8, transform_attempts=2 ** 40)


TINY_TOML_RAW = {"seed": 0, "episodes": 2,
                 "problem": [{"domain": "tiger", "planners": ["pomcp"], "sims": [8]}]}


# ---- 4. paths checked before work --------------------------------------------------
def _make(kind, path):
    if kind == "file":
        path.write_text("x")
    elif kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)


@pytest.mark.parametrize("where, kind, needle", [
    ("cells", "file", "cells' exists and is not a folder"),
    (".lock", "folder", ".lock' is a folder, not a regular file"),
    ("provenance.json", "folder", "provenance.json' is a folder"),
    ("summary.csv", "fifo", "summary.csv' is a FIFO"),
    (f"cells/{CELL}.json", "folder", f"{CELL}.json' is a folder"),
    (f"cells/{CELL}.json", "fifo", f"{CELL}.json' is a FIFO"),   # its read would hang
])
@pytest.mark.parametrize("extra", [(), ("--dry-run",)])
def test_a_sweep_folder_with_a_bad_entry_is_refused_before_work(tmp_path, where, kind,
                                                                needle, extra, no_play):
    out = tmp_path / "out"
    (out / "cells").mkdir(parents=True) if where.startswith("cells/") else out.mkdir()
    _make(kind, out / where)
    before = listing(out)
    res = airec_in_process(*sweep_args(tiny_config(tmp_path), out, *extra))
    assert_one_line_cli_error(res, ["results folder", needle, "move it away"])
    assert listing(out) == before           # nothing created, nothing replaced


@pytest.mark.parametrize("args, needle", [
    (["run", *TIGER, "--json", ""], "--json must be a non-empty path, got ''"),
    (["bench", *TIGER, "--json", ""], "--json must be a non-empty path, got ''"),
    (["fit", "t.json", "--domain", "maintenance", "--json", ""],
     "--json must be a non-empty path, got ''"),
    (["view", "r.json", "--out", ""], "--out must be a non-empty path, got ''"),
    (["sweep", "--preset", "smoke", "--out", "", "--dry-run"],
     "--out must be a non-empty path (a folder), got ''"),
])
def test_empty_paths_are_refused(args, needle, no_play):
    res = airec_in_process(*args)
    assert_one_line_cli_error(res, [needle], prefix="airec")


def _special_files(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    found = [str(fifo)]
    if os.path.exists("/dev/full"):     # as root, a rename over it used to succeed
        found.append("/dev/full")
    return found


def test_special_files_are_refused_and_left_alone(tmp_path, no_play):
    for path in _special_files(tmp_path):
        mode = os.stat(path).st_mode
        what = "a character device" if path == "/dev/full" else "a FIFO (named pipe)"
        for args in (["run", *TIGER, "--json", path], ["bench", *TIGER, "--json", path],
                     ["fit", "t.json", "--domain", "maintenance", "--json", path]):
            assert_one_line_cli_error(airec_in_process(*args), [path, what,
                                                                "not a regular file"],
                                      prefix="airec")
        if path != "/dev/full":                 # view adds .png and .html to --out
            os.mkfifo(path + ".png")
            args = ["view", str(_view_run(tmp_path)), "--out", path]
            assert_one_line_cli_error(airec_in_process(*args), [path + ".png", what],
                                      prefix="airec")
            assert stat.S_ISFIFO(os.stat(path + ".png").st_mode)
        assert os.stat(path).st_mode == mode    # still the device or FIFO
        # and the writer itself refuses (a path that turned special after the check)
        from airec_jax.io import OutputError, write_json_atomic
        with pytest.raises(OutputError, match="not a regular file"):
            write_json_atomic(path, {"a": 1})
        assert os.stat(path).st_mode == mode
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")]


FAKE_SUMMARY = {"domain": "tiger", "setting": "default", "planner": "pomcp", "sims": 8,
                "episodes": 2, "seed": 0, "discounted_return_mean": 1.0,
                "discounted_return_se": 0.5, "undiscounted_return_mean": 1.0,
                "undiscounted_return_se": 0.5, "terminal_fraction": 1.0, "mean_steps": 3.0,
                "belief_empty_episodes": 0, "wall_seconds": 0.1, "sims_per_second": 1.0,
                "compile_seconds": 0.0, "device": "cpu"}


def test_a_symlink_is_written_through(tmp_path, monkeypatch):
    """``run --json LINK``: the link's target gets the result, the link stays a link (the
    atomic rename used to replace the link with a regular file)."""
    monkeypatch.setattr(runner, "run_cell", lambda *a, **k: dict(FAKE_SUMMARY))
    (tmp_path / "real").mkdir()
    target, link = tmp_path / "real" / "r.json", tmp_path / "r.json"
    target.write_text("old")
    link.symlink_to(target)
    res = airec_in_process("run", *TIGER, "--json", str(link))
    assert res.returncode == 0, res.stderr
    assert link.is_symlink() and json.loads(target.read_text())["sims"] == 8
    dangling = tmp_path / "new.json"        # a link to a file not there yet
    dangling.symlink_to(tmp_path / "real" / "new.json")
    assert airec_in_process("run", *TIGER, "--json", str(dangling)).returncode == 0
    assert dangling.is_symlink() and json.loads(dangling.read_text())["seed"] == 0
    assert sorted(os.listdir(tmp_path / "real")) == ["new.json", "r.json"]   # no temps


# ---- 5. Ctrl-C: one line, exit 130, no partial file; conflicting flags -------------
def _interrupt(*a, **k):
    raise KeyboardInterrupt


def _view_run(tmp_path):
    run = tmp_path / "run.json"
    run.write_text(json.dumps({"domain": "tiger", "traces": [
        {"steps": 1, "actions": [0], "rewards": [0.0]}]}))
    return run


@pytest.mark.parametrize("command", ["run", "bench", "view", "fit", "sweep"])
def test_ctrl_c_is_one_line_and_exit_130(command, tmp_path, monkeypatch, no_play):
    from airec_jax.analysis import fit, view
    from airec_jax.bench import bench
    from airec_jax.experiments import sweep
    out = tmp_path / "result.json"
    if command == "run":
        monkeypatch.setattr(runner, "run_cell", _interrupt)     # during compile or play
        args = ["run", *TIGER, "--json", str(out)]
    elif command == "bench":
        monkeypatch.setattr(bench, "bench_episodes", _interrupt)
        args = ["bench", *TIGER, "--json", str(out)]
    elif command == "view":
        monkeypatch.setattr(view, "render", _interrupt)
        args = ["view", str(_view_run(tmp_path)), "--out", str(out)]
    elif command == "fit":
        monkeypatch.setattr(fit, "load_traces", _interrupt)
        args = ["fit", "t.json", "--domain", "maintenance", "--json", str(out)]
    else:
        monkeypatch.setattr(sweep, "run_sweep", _interrupt)
        args = sweep_args(tiny_config(tmp_path), tmp_path / "sweep")
    res = airec_in_process(*args)
    assert res.returncode == 130, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("airec: interrupted; "), res.stderr
    assert "Traceback" not in res.stderr
    assert not [p for p in os.listdir(tmp_path) if p.startswith(("result", ".tmp-"))]


def test_ctrl_c_during_the_write_leaves_no_file(tmp_path, monkeypatch):
    """Interrupted inside the atomic write itself (after the data, before the rename):
    neither the result nor its temporary file is left."""
    import airec_jax.io as aio
    monkeypatch.setattr(runner, "run_cell", lambda *a, **k: dict(FAKE_SUMMARY))
    monkeypatch.setattr(aio.os, "fsync", _interrupt)
    res = airec_in_process("run", *TIGER, "--json", str(tmp_path / "r.json"))
    assert res.returncode == 130 and res.stderr.strip() == \
        "airec: interrupted; nothing was written", res.stderr
    assert os.listdir(tmp_path) == []


def test_ctrl_c_from_the_command_line(tmp_path):
    """The entry point itself (a real process, ``main()`` reading sys.argv): exit 130 and
    one line, ending the process without the interpreter's finalisation (which crashed
    with SIGSEGV after a Ctrl-C that stopped an XLA compile)."""
    code = ("import sys; from airec_jax import cli; from airec_jax.play import runner\n"
            "def stop(*a, **k): raise KeyboardInterrupt\n"
            "runner.run_cell = stop\n"
            f"sys.argv = ['airec', 'run', *{TIGER!r}, '--json', "
            f"{str(tmp_path / 'r.json')!r}]\n"
            "print('before', flush=True); sys.exit(cli.main())\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 130, (res.stdout, res.stderr)
    assert res.stdout == "before\n"
    assert res.stderr == "airec: interrupted; nothing was written\n", res.stderr
    assert os.listdir(tmp_path) == []


def test_conflicting_sweep_flags_are_refused(tmp_path, no_play):
    out = tmp_path / "out"
    res = airec_in_process(*sweep_args(tiny_config(tmp_path), out, "--dry-run",
                                       "--compile-only"))
    assert_one_line_cli_error(res, ["--dry-run and --compile-only exclude each other"],
                              out=out)
