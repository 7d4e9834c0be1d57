"""Every sweep config shipped in configs/ validates and preflights (``airec sweep CONFIG
--dry-run``): a config edited for a long run (a planner dropped, a budget added) must not
wait for that run to find a typo. Into an empty folder, so every cell lists as missing and
nothing is played."""
import glob
import os

import pytest

from tests.helpers import airec_in_process

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "configs", "*.toml")))


def test_the_configs_folder_is_found():
    assert len(CONFIGS) >= 10


@pytest.mark.parametrize("path", CONFIGS, ids=os.path.basename)
def test_shipped_config_dry_runs(path, tmp_path):
    out = airec_in_process("sweep", path, "--dry-run", "--out", str(tmp_path / "out"))
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [l for l in out.stdout.splitlines() if "episodes=" in l]
    assert lines and all(l.rstrip().endswith("missing") for l in lines), out.stdout[-2000:]
    assert not os.path.exists(tmp_path / "out" / "cells") or not os.listdir(
        tmp_path / "out" / "cells")
