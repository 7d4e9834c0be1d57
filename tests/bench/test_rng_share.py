"""scripts/rng_share.py: its input checks as a real process, and the cut lowering (in a
process of its own: the lowering is process-wide) giving other, repeatable bits."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "rng_share.py")


def test_bad_rounds_is_a_usage_error():
    res = subprocess.run([sys.executable, SCRIPT, "--rounds", "20"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "--rounds must be in 1..19, got 20" in res.stderr


def test_the_cut_lowering_changes_the_stream_and_only_that():
    code = (
        "import runpy, jax, numpy as np\n"
        "full = np.asarray(jax.random.bits(jax.random.key(3), (4,)))\n"
        f"m = runpy.run_path({SCRIPT!r})\n"
        "m['cut_threefry'](4)\n"
        "jax.clear_caches()\n"
        "a = np.asarray(jax.jit(lambda k: jax.random.bits(k, (4,)))(jax.random.key(3)))\n"
        "b = np.asarray(jax.jit(lambda k: jax.random.bits(k, (4,)))(jax.random.key(3)))\n"
        "print((a != full).any(), (a == b).all())\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["True", "True"]


def test_rng_microbench_runs_and_checks_its_input():
    script = os.path.join(ROOT, "scripts", "rng_microbench.py")
    bad = subprocess.run([sys.executable, script, "--lanes", "0"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2 and "must be positive integers" in bad.stderr, bad.stderr
    ok = subprocess.run([sys.executable, script, "--lanes", "2", "--iterations", "50"],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    rows = [line.split() for line in ok.stdout.splitlines()[1:]]
    assert len(rows) == 4 and all(float(r[-1]) >= 0 for r in rows), ok.stdout
