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
