"""The cost model's phase doubling (airec_jax/search/phases.py): a doubled phase keeps every
episode bit-identical (so the extra time is all the cost model reads), and with nothing
doubled the hooks leave the program as it was."""
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from airec_jax.cli.args import Parser, add_cell_args, bucket_batch
from airec_jax.play import stream
from airec_jax.search import phases
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _batch(planner):
    ap = Parser(prog="t")
    add_cell_args(ap)
    args = ap.parse_args(["--domain", "maintenance", "--planner", planner, "--sims", "16",
                          "--episodes", "2"])
    return bucket_batch(args)


def test_cell_args_take_the_rollout():
    """The measurement scripts' cell (add_cell_args, bucket_batch) plays POMCP with
    preferred rollouts on ``--rollout preferred``: argparse's prefix match once read it as
    ``--rollout-burst preferred``, so no script could measure issue #29's RockSample
    cells. A bad value is the option table's one-line error, exit 2."""
    ap = Parser(prog="t")
    add_cell_args(ap)
    base = ["--domain", "rocksample", "--sims", "16", "--episodes", "1"]
    args = ap.parse_args(base + ["--rollout", "preferred", "--rollout-burst", "2"])
    _, cfg, *_ = bucket_batch(args)
    assert (cfg.rollout, cfg.burst(None)) == ("preferred", 2)
    _, cfg, *_ = bucket_batch(ap.parse_args(base))
    assert cfg.rollout == "uniform"
    with pytest.raises(SystemExit) as e:
        bucket_batch(ap.parse_args(base + ["--rollout", "sideways"]))
    assert e.value.code == 2


def _run(batch, doubled=()):
    dom, cfg, knobs, keys, params, lanes, group = batch
    phases.set_doubled(doubled)
    jax.clear_caches()
    try:
        out = stream.run_stream(dom, cfg, keys, params, knobs, lanes, group)
        text = stream.run_stream.lower(dom, cfg, keys, params, knobs, lanes, group).as_text()
    finally:
        phases.set_doubled(())
        jax.clear_caches()
    return jax.tree.map(np.asarray, out), text


def _assert_same(a, b):
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y, err_msg=jax.tree_util.keystr(path))


def test_unknown_phase_is_refused():
    with pytest.raises(ValueError, match="unknown phase.*nope.*phases: ucb"):
        phases.set_doubled(["nope"])
    assert phases.DOUBLED == frozenset()


@pytest.mark.parametrize("planner,doubled", [
    ("rage", ("backup", "ucb")),           # an in-place scatter pass and a recomputed one
    pytest.param("rage", tuple(phases.PHASES), marks=pytest.mark.slow),
])
def test_doubled_phases_keep_every_episode(planner, doubled):
    batch = _batch(planner)
    base, text = _run(batch)
    again, doubled_text = _run(batch, doubled)
    _assert_same(base, again)
    # The doubled program really is a different one (more work), the plain one has no
    # barrier at all.
    assert "optimization_barrier" in doubled_text and "optimization_barrier" not in text


@pytest.mark.parametrize("args, words", [
    (["--cells", "tiger-pomcp"], ["--cells", "maintenance, assembly"]),
    (["--latency-parallel", "0,8"], ["--latency-parallel", "1..32"]),
    (["--rollout", "sideways"], ["--rollout", "uniform, preferred", "'sideways'"]),
])
def test_step_cost_bad_input_is_one_line(args, words):
    res = subprocess.run([sys.executable, "scripts/step_cost.py", *args],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines
