"""Every ``airec`` command's exit status, each as a real process: 0 on success, 2 on bad
input (one line on stderr). The in-process tests (``tests.helpers.airec_in_process``)
call ``cli.main`` and cannot see what the console entry point turns a return value
into: ``airec fit`` exited 1 after every successful fit because its result dict became
the exit status.

Tiger at 8 sims and 8 episodes, the shapes the sweep tests compile; the successful
``bench`` and ``fit`` compile programs of their own, so they are in the slow set.
"""
import json
import os
import subprocess
import sys

import pytest

from tests.helpers import sweep_args

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TIGER = ["--domain", "tiger", "--sims", "8", "--episodes", "8"]
pytestmark = pytest.mark.xdist_group("cli-exit-status")


def airec(*args, timeout=300):
    """``airec ARGS`` as the console script runs it (its entry point, in a new process)."""
    code = "import sys; from airec_jax.cli import main; sys.exit(main())"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def assert_bad_input(res, word):
    assert res.returncode == 2, (res.returncode, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in res.stderr, \
        res.stderr


@pytest.fixture(scope="module")
def traced_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "run.json"
    res = airec("run", *TIGER, "--traces", "--json", str(out))
    return res, out


def test_run_and_view_exit_0(traced_run, tmp_path):
    res, out = traced_run
    assert res.returncode == 0, res.stderr
    assert json.loads(out.read_text())["episodes"] == 8
    view = airec("view", str(out), "--episode", "0", "--out", str(tmp_path / "v"))
    assert view.returncode == 0, view.stderr
    assert view.stdout.split() == [str(tmp_path / "v.png"), str(tmp_path / "v.html")]


def test_sweep_and_plot_exit_0(tmp_path):
    cfg = tmp_path / "t.toml"
    cfg.write_text('episodes = 8\n[[problem]]\ndomain = "tiger"\nplanners = ["pomcp"]\n'
                   'sims = [8]\n')
    res = airec(*sweep_args(cfg, tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    plot = airec("plot", str(tmp_path / "out"))
    assert plot.returncode == 0, plot.stderr
    assert "tiger_default.png" in plot.stdout and "table1.md" in plot.stdout


def test_version_exits_0():
    res = airec("--version")
    assert res.returncode == 0 and res.stdout.startswith("airec-jax "), res


@pytest.mark.parametrize("args, word", [
    (["run", "--domain", "tiger", "--sims", "0"], "sims"),
    (["sweep", "--preset", "nope"], "preset"),
    (["plot", "/nonexistent/results"], "not found"),
    (["bench", "--domain", "nope"], "domain"),
    (["view", "/nonexistent/run.json"], "no such file"),
    (["fit", "/nonexistent/traces.json", "--domain", "maintenance"], "not found"),
    (["--bogus"], "required: command"),
], ids=["run", "sweep", "plot", "bench", "view", "fit", "no-command"])
def test_bad_input_exits_2_in_one_line(args, word):
    assert_bad_input(airec(*args), word)


@pytest.mark.slow
def test_bench_exits_0(tmp_path):
    res = airec("bench", *TIGER, "--json", str(tmp_path / "b.json"))
    assert res.returncode == 0, res.stderr
    assert os.path.isfile(tmp_path / "b.json")


@pytest.mark.slow
def test_fit_exits_0_and_prints_no_dict(tmp_path):
    from airec_jax.analysis import fit
    src = tmp_path / "traces.json"
    src.write_text(json.dumps({"domain": "maintenance", "params": {"expertise": 0.75},
                               "traces": fit.simulate(8, seed=3)}, default=_plain))
    res = airec("fit", str(src), "--domain", "maintenance", "--json",
                str(tmp_path / "fit.json"))
    assert res.returncode == 0, res.stderr
    assert "{" not in res.stderr and os.path.isfile(tmp_path / "fit.json")


def _plain(x):
    import numpy as np
    return np.asarray(x).tolist()
