"""Shared test utilities: batched random-policy episodes, sample statistics, CLI errors,
an episode replayed through the Planner API, a script of scripts/ loaded as a module."""
import contextlib
import importlib.util
import io
import os
import subprocess

import jax
import jax.numpy as jnp
import numpy as np


def random_play_states(domain, params, n, steps, every, seed=0):
    """States of random play: n walks of uniformly random actions (an episode that ends
    restarts from a fresh initial state), every ``every``-th step of each, so the
    evidence a domain keeps in its state varies. int32[n * ceil(steps / every), S]"""
    from airec_jax import rng
    step = jax.vmap(domain.step, in_axes=(0, 0, 0, None))
    init = jax.vmap(domain.init_state, in_axes=(0, None))

    @jax.jit
    def walk(key):
        key = rng.wrap("threefry", key)
        s = init(jax.random.split(key, n), params)

        def body(s, k):
            k_a, k_s, k_r = jax.random.split(k, 3)
            a = jax.random.randint(k_a, (n,), 0, domain.num_actions)
            s2, _, _, done = step(jax.random.split(k_s, n), s, a, params)
            s2 = jnp.where(done[:, None], init(jax.random.split(k_r, n), params), s2)
            return s2, s2
        _, seen = jax.lax.scan(body, s, jax.random.split(jax.random.fold_in(key, 1), steps))
        return seen[::every].reshape(-1, s.shape[-1])
    return walk(jax.random.PRNGKey(seed))


def assert_lookahead_is_the_default(domain, params, states, seed=5):
    """``domain.pgs_lookahead`` equals the protocol's default (``Domain.pgs_lookahead``:
    a copy stepped per action, the same keys) bit for bit on every state, under every
    planner generator. Returns the default's scores (the last generator's)."""
    from airec_jax import rng
    from airec_jax.model.domain import Domain
    raw = jax.random.split(jax.random.PRNGKey(seed), states.shape[0])
    for gen in rng.ROUNDS:
        def both(k, s, gen=gen):
            k = rng.wrap(gen, k)
            return (domain.pgs_lookahead(k, s, params),
                    Domain.pgs_lookahead(domain, k, s, params))
        fast, slow = jax.jit(jax.vmap(both))(raw, states)
        np.testing.assert_array_equal(np.asarray(fast), np.asarray(slow), err_msg=gen)
    return np.asarray(slow)


def random_policy_returns(domain, params, n, seed=0, steps=100):
    """Discounted returns and terminal flags of the uniformly random robot policy."""
    def episode(key):
        k0, k1 = jax.random.split(key)

        def body(c, k):
            s, done, ret, disc = c
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, domain.num_actions)
            s2, _, r, d = domain.step(ks, s, a, params)
            ret = ret + jnp.where(done, 0.0, disc * r)
            return (jnp.where(done, s, s2), done | d, ret, disc * domain.discount), None

        init = (domain.init_state(k0, params), jnp.bool_(False), jnp.float32(0), jnp.float32(1))
        (_, done, ret, _), _ = jax.lax.scan(body, init, jax.random.split(k1, steps))
        return ret, done

    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    ret, done = jax.jit(jax.vmap(episode))(keys)
    return np.asarray(ret, np.float64), np.asarray(done)


# One bucket executable that test_capacity and test_preflight share (tests of one xdist
# group, so it compiles once): Maintenance, 3 episodes on 2 lanes, a budget (40 sims,
# 300 particles) far inside its buckets (256, 2048 at the tests' capacity factor 8), and
# the rejection update, whose local-move top-up draws prefixes of longer draws.
REJECTION_BUCKET_GROUP = "maintenance-rejection-bucket"


def rejection_bucket_batch():
    """(domain, cfg, keys, params, knobs, lanes) of that batch."""
    from airec_jax.model import registry
    from airec_jax.play.batch import batch_keys
    from airec_jax.config import PlannerConfig, make_knobs
    from airec_jax.play.runner import batched_params
    maint = registry.get("maintenance").domain
    cfg = PlannerConfig(num_simulations=40, num_particles=300, belief_update="rejection")
    return (maint, cfg, batch_keys(2, np.arange(3)), batched_params(maint, {}, 3),
            make_knobs(maint), 2)


def within(x, target, k=4.0, extra_se=0.0):
    x = np.asarray(x, np.float64)
    se = np.sqrt(x.var() / len(x) + extra_se ** 2)
    return abs(x.mean() - target) <= k * se, x.mean(), se


def assert_one_line_cli_error(res, words, out=None, prefix="airec: error:"):
    """``res`` (a finished subprocess, or :func:`airec_in_process`) failed with exit 2 and
    one line starting with ``prefix`` (argparse's own say ``airec run: error:``) and
    containing every word, with no traceback, before creating the results folder
    ``out`` (when given)."""
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith(prefix), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert out is None or not out.exists(), "the sweep created its results folder before failing"


def sweep_args(config, out, *extra):
    """The arguments of ``airec sweep CONFIG --out OUT --no-progress EXTRA``."""
    return ["sweep", str(config), "--out", str(out), "--no-progress", *extra]


def airec_in_process(*args):
    """``airec ARGS`` run by this process's interpreter, as a finished
    ``subprocess.CompletedProcess`` (returncode, stdout, stderr). A CLI subprocess spends
    ~4.5 s importing JAX before it reads its arguments; bad-input checks that fail before
    any work need none of it. Each test file that uses this keeps one real subprocess case,
    so the entry point itself (exit status, stderr) stays covered. An exception other
    than the CLI's exit propagates: the test fails with its traceback."""
    from airec_jax import cli
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            cli.main(list(args))
        except SystemExit as e:                 # as the interpreter reports an exit
            if e.code is None or isinstance(e.code, int):
                code = e.code or 0
            else:
                err.write(f"{e.code}\n")
                code = 1
    return subprocess.CompletedProcess(["airec", *args], code, out.getvalue(), err.getvalue())


def kill_sweep_when(cmd, cwd, log_path, ready, what, timeout=240.0, poll=0.01):
    """Start ``cmd`` (a sweep) with its output in ``log_path``, SIGKILL it as soon as
    ``ready()`` is true, and return its exit code (-SIGKILL). Fails the test if the
    sweep ends first or ``ready`` stays false for ``timeout`` seconds (``what`` says
    what was awaited)."""
    import os
    import signal
    import subprocess
    import time
    log = open(log_path, "w")
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.time() + timeout
    try:
        while not ready():
            assert proc.poll() is None, "the sweep ended before it could be killed: " + \
                open(log_path).read()
            assert time.time() < deadline, f"{what} within {timeout:.0f} s"
            time.sleep(poll)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
        log.close()
    return proc.returncode


def replay_with_planner(planner, key):
    """The actions of the episode of ``key`` (as ``init_carry`` takes it) played through
    ``planner``'s plan/update with the runner's per-step keys: what evaluate's episode of
    that key must equal."""
    from airec_jax.play.episode import real_step_keys
    dom, params = planner.domain, planner.params
    k_true, k_bel, k_steps = jax.random.split(key, 3)
    state = dom.init_state(k_true, params)
    belief = planner.initial_belief(k_bel)
    actions = []
    for t in range(dom.max_steps):
        k = real_step_keys(k_steps, t)
        plan = planner._plan_keys(belief, k[0], k[1])
        actions.append(plan.action)
        state, z, r, done = dom.step(k[2], state, plan.action, params)
        if bool(done):
            break
        belief = planner._update_keys(belief, plan.action, int(z), plan, k[3], k[5])
    return actions


def load_script(name):
    """scripts/NAME.py as a module. Such a script pins one JAX device for its own process
    through XLA_FLAGS when it is loaded: the variable is put back, out of this one."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(root, "scripts", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    flags = os.environ.get("XLA_FLAGS")
    try:
        spec.loader.exec_module(mod)
    finally:
        if flags is None:
            os.environ.pop("XLA_FLAGS", None)
        else:
            os.environ["XLA_FLAGS"] = flags
    return mod
