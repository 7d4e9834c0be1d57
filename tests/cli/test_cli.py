"""`airec run`: the summary, the JSON fields and every bad-input path (one line, exit 2)."""
import json
import shlex
import subprocess
import sys

import pytest

from tests.helpers import airec_in_process, assert_one_line_cli_error

REQUIRED = ["domain", "setting", "planner", "sims", "episodes", "seed",
            "discounted_return_mean", "discounted_return_se", "undiscounted_return_mean",
            "undiscounted_return_se", "terminal_fraction", "mean_steps",
            "belief_empty_episodes", "episode_returns", "wall_seconds", "cpu_seconds",
            "compile_seconds",
            "jax_version", "device", "git_commit"]


def airec(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "airec_jax.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


def test_run_json(tmp_path):
    out = tmp_path / "r.json"
    p = airec("run", "--domain", "tiger", "--sims", "16", "--episodes", "5", "--seed", "3",
              "--json", str(out))
    assert p.returncode == 0, p.stderr
    assert "discounted return" in p.stdout
    res = json.loads(out.read_text())
    for k in REQUIRED:
        assert k in res, k
    assert res["domain"] == "tiger" and res["sims"] == 16 and res["seed"] == 3
    assert len(res["episode_returns"]) == 5
    assert abs(sum(res["episode_returns"]) / 5 - res["discounted_return_mean"]) < 1e-6


@pytest.mark.parametrize("args, needle", [
    (["--domain", "bogus"], "allowed: assembly, hotel, maintenance, rocksample, tiger"),
    (["--domain", "maintenance", "--setting", "extreme"], "allowed: low, medium, high"),
    (["--domain", "tiger", "--planner", "mcts"], "planner must be one of pomcp, pgs, rage"),
    (["--domain", "tiger", "--sims", "0"], "sims must be a positive integer"),
    (["--domain", "tiger", "--sims", "-5"], "sims must be a positive integer"),
    (["--domain", "tiger", "--episodes", "0"], "episodes must be a positive integer"),
    (["--domain", "tiger", "--seed", "-1"], "seed must be a non-negative integer"),
    (["--domain", "tiger", "--planner", "rage"], "does not have"),
    (["--domain", "maintenance", "--gamma-f", "2"], "gamma_f must be in (0, 1]"),
    (["--domain", "maintenance", "--belief-update", "magic"], "belief_update must be one of"),
    (["--domain", "tiger", "--parallel-sims", "0"], "parallel-sims must be a positive integer"),
    (["--domain", "tiger", "--sims", "8", "--parallel-sims", "16"],
     "parallel_sims must be at most num_simulations (8)"),
    (["--domain", "tiger", "--lanes", "0"], "lanes must be a positive integer"),
])
def test_bad_input_one_line_exit_2(args, needle):
    # In this process (each check fails before any work); the next test runs the
    # entry point itself.
    assert_one_line_cli_error(airec_in_process("run", *args), [needle], prefix="airec")


def test_bad_input_from_the_command_line():
    assert_one_line_cli_error(airec("run", "--domain", "tiger", "--sims", "0"),
                              ["sims must be a positive integer"], prefix="airec")


def test_bench_search_mode_reports_work_per_simulation():
    from airec_jax.bench.bench import bench_search
    r = bench_search("tiger", None, "pomcp", 32, 2, min_seconds=0.0)
    assert r["timed_runs"] == 1 and r["sims_per_second"] > 0
    # Every simulation takes at least its root step; a 32-sim Tiger tree stays shallow.
    assert 1.0 <= r["tree_steps_per_simulation"] <= 32
    assert r["max_nodes"] <= 33
    assert r["command"] == shlex.join(sys.argv)      # provenance: the process that ran it
