"""scripts/rng_share.py: its input checks as a real process, and the cut rounds (in a
process of their own: the count is process-wide) giving other, repeatable bits."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "rng_share.py")


def test_bad_rounds_is_a_usage_error():
    res = subprocess.run([sys.executable, SCRIPT, "--rounds", "20"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "--rounds must be in 1..19 for threefry, got 20" in res.stderr
    # threefry13 is cut below its own 13 rounds; step_cost's --json and --cpp are refused
    # (each timed run would overwrite the one file, or rerun the C++)
    for args, words in ((["--rng", "threefry13", "--rounds", "13"], "1..12 for threefry13"),
                        (["--json", "x.json"], "--json is not taken here"),
                        (["--cpp=/src"], "--cpp is not taken here")):
        res = subprocess.run([sys.executable, SCRIPT, *args], capture_output=True,
                             text=True, timeout=120)
        assert res.returncode == 2 and words in res.stderr.strip().splitlines()[-1], res.stderr


def test_step_costs_arguments_reach_step_cost():
    """What rng_share does not know is step_cost's (``--rollout preferred``):
    handed on to every timed child, so a bad one is step_cost's one-line error (the
    parent once dropped them and timed the default cell instead)."""
    res = subprocess.run([sys.executable, SCRIPT, "--cells", "rocksample-pomcp", "--rollout",
                          "sideways"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert "step_cost failed (20 rounds)" in last
    assert "--rollout must be one of uniform, preferred; got 'sideways'" in last


def test_the_cut_changes_the_planners_stream_and_only_that():
    code = (
        "import runpy, jax, numpy as np\n"
        "from airec_jax import rng\n"
        "raw = jax.random.PRNGKey(3)\n"
        "jaxs = np.asarray(jax.random.bits(raw, (4,)))\n"
        f"m = runpy.run_path({SCRIPT!r})\n"
        "m['cut_threefry'](4)\n"

        "draw = jax.jit(lambda k: jax.random.bits(rng.wrap('threefry', k), (4,)))\n"
        "a, b = np.asarray(draw(raw)), np.asarray(draw(raw))\n"
        "print((a != jaxs).any(), (a == b).all(), rng.ROUNDS['threefry13'])\n"
        "rng.impl.cache_clear()\n"
        "m['cut_threefry'](5, 'threefry13')\n"
        "print(rng.ROUNDS['threefry13'], rng.ROUNDS['threefry'])\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "True", "13", "5", "4"]


def test_rng_microbench_runs_and_checks_its_input():
    script = os.path.join(ROOT, "scripts", "rng_microbench.py")
    bad = subprocess.run([sys.executable, script, "--lanes", "0"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2 and "must be positive integers" in bad.stderr, bad.stderr
    bad = subprocess.run([sys.executable, script, "--rng", "philox"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2 and "--rng" in bad.stderr and "threefry13" in bad.stderr
    for rng in ("threefry", "jax"):
        ok = subprocess.run([sys.executable, script, "--lanes", "2", "--iterations", "50",
                             "--rng", rng], capture_output=True, text=True, timeout=300)
        assert ok.returncode == 0, ok.stderr
        assert f"keys: {rng}" in ok.stdout.splitlines()[0], ok.stdout
        rows = [line.split() for line in ok.stdout.splitlines()[1:]]
        names = [" ".join(r[:-1]) for r in rows]
        assert names == ["fold_in", "fold_in + split", "fold_in + uniform(7) + argmax",
                         "fold_in + uniform(7) + first_max", "7 bare threefry blocks"], names
        assert all(float(r[-1]) >= 0 for r in rows), ok.stdout
