"""Every script in scripts/ builds its command line: ``--help`` exits 0 as a real process.

A script's parser is built inside its ``main``, so a clash between the options it adds
and the shared ones (``add_cell_args``) only shows when it runs: profile_lane_loop.py
added ``--rollout-burst`` a second time once ``add_cell_args`` had it, and exited with an
argparse traceback for every user. ``--help`` builds the whole parser and plays nothing.
"""
import glob
import os
import subprocess
import sys

import pytest

from tests.helpers import load_script

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPTS = sorted(glob.glob(os.path.join(ROOT, "scripts", "*.py")))


def test_the_scripts_folder_is_found():
    assert len(SCRIPTS) >= 20


@pytest.mark.parametrize("path", SCRIPTS, ids=os.path.basename)
def test_script_help_exits_zero(path):
    proc = subprocess.run([sys.executable, path, "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage:" in proc.stdout


def test_rocksample_table_writes_its_readme_table_in_place(tmp_path):
    """scripts/rocksample_table.py --write-readme replaces the README's table (the rows
    after its header) and nothing else; a README without the table is a one-line error."""
    mod = load_script("rocksample_table")
    head = "| planner | sims | ours | C++ (rolloutKnowledge) | ours s | C++ s |"
    text = f"intro\n\n{head}\n|---|\n| old | row |\n\nafter\n"
    new = [head, "|---|---|", "| new | 1 |", "| new | 2 |"]
    assert mod.replace_table(text, new) == (
        f"intro\n\n{head}\n|---|---|\n| new | 1 |\n| new | 2 |\n\nafter\n")
    readme = tmp_path / "rocksample" / "README.md"
    readme.parent.mkdir()
    readme.write_text("no table here\n")
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "rocksample_table.py"),
                           "--root", str(tmp_path), "--write-readme"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("rocksample_table: error:")
    assert len(proc.stderr.strip().splitlines()) == 1
    assert readme.read_text() == "no table here\n"


def test_committed_rocksample_table_is_the_committed_cells(tmp_path):
    """results/rocksample/README.md shows the table its committed cells give (every row,
    every figure): a cell committed without `rocksample_table.py --write-readme` fails.
    In a git checkout it reads the committed files (HEAD), not the working tree, where a
    sweep under way rewrites its cells chunk by chunk."""
    mod = load_script("rocksample_table")
    results = os.path.join(ROOT, "results")
    if os.path.isdir(os.path.join(ROOT, ".git")) or os.path.isfile(os.path.join(ROOT, ".git")):
        archive = subprocess.run(["git", "archive", "HEAD", "results/rocksample",
                                  "results/checks_a"], cwd=ROOT, capture_output=True,
                                 timeout=120)
        assert archive.returncode == 0, archive.stderr.decode()[-2000:]
        subprocess.run(["tar", "-x", "-C", str(tmp_path)], input=archive.stdout, check=True,
                       timeout=120)
        results = str(tmp_path / "results")
    lines = mod.table(results)
    with open(os.path.join(results, "rocksample", "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    assert mod.replace_table(text, lines) == text
    assert len(lines) > 2 + 6      # header, rule and the rows of every planner run
