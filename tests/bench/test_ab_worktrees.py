"""scripts/ab_worktrees.py refuses what is not two checkouts, as one argparse line, exit 2
(the timed runs themselves need two compilations each and are a benchmark, not a test)."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "ab_worktrees.py")


def test_not_a_checkout_is_one_line(tmp_path):
    res = subprocess.run([sys.executable, SCRIPT, str(tmp_path), ROOT, "--domain", "tiger"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "is not a checkout of this repository" in res.stderr.strip().splitlines()[-1]
    res = subprocess.run([sys.executable, SCRIPT, ROOT, ROOT, "--rounds", "0"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--rounds must be at least 1" in res.stderr
