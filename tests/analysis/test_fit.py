"""airec fit: the exact worker-chain likelihood equals the domain's sampled step, its
gradient is finite, maximum likelihood recovers simulated parameters, and the CLI."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.analysis import fit
from airec_jax.cli import fit_cli
from domains import maintenance as mt

E_TRUE, A_TRUE = 0.75, 0.85


def _head_of(states):
    """Head values of packed states [..., S] (numpy)."""
    x = np.asarray(states)
    return fit._head(x[..., mt.ACT], x[..., mt.POSE], x[..., mt.OUT], x[..., mt.OK0],
                     x[..., mt.OK0 + 1], x[..., mt.INSP0], x[..., mt.INSP0 + 1])


@pytest.fixture(scope="module")
def small_traces():
    return fit.simulate(60, E_TRUE, A_TRUE, seed=11)


# The fixture's tests share one xdist worker: the fixture runs once per worker that needs
# it, and the fits of test_recovery and test_cli_json compile the same programs.
_traces_group = pytest.mark.xdist_group("fit-small-traces")


def test_one_step_model_matches_domain_sampling():
    """P(z, head' | state, action) of the forward pass against 6000 samples of
    domain.step, from several reachable states and present patterns, every action."""
    dom = mt.Maintenance()
    e, a = 0.6, 0.8                       # away from the defaults and the e = 0.5 kink
    params = dom.make_params(expertise=e, accuracy=a)
    heads = fit.reachable_heads()
    idx = {h: i for i, h in enumerate(heads)}
    S = np.asarray(fit.step_matrices(jnp.float32(e)))
    Em = np.asarray(fit.emission(jnp.float32(a)))
    n = 6000
    step = jax.jit(jax.vmap(dom.step, in_axes=(0, None, None, None)))
    rng = np.random.default_rng(0)
    s = dom.init_state(jax.random.PRNGKey(3), params)
    starts = []
    for t in range(12):                  # a walk through reachable states
        s = step(jax.random.split(jax.random.PRNGKey(t), 1), s, int(rng.integers(7)),
                 params)[0][0]
        starts.append(s)
    for k, s in enumerate(starts[::3] + [dom.init_state(jax.random.PRNGKey(9), params)]):
        present = rng.integers(0, 2, 6)
        s = s.at[mt.PRESENT0:mt.PRESENT0 + 6].set(jnp.asarray(present, jnp.int32))
        p = int(present[0] | present[1] << 1 | present[2] << 2)
        i = idx[int(_head_of(s))]
        for action in range(7):
            s2, z, _, _ = step(jax.random.split(jax.random.PRNGKey(100 * k + action), n),
                               s, action, params)
            h2 = [idx[h] for h in _head_of(s2).tolist()]   # KeyError: unreachable
            emp = np.zeros((40, len(heads)))
            np.add.at(emp, (np.asarray(z), h2), 1.0 / n)
            if action == 0:
                model = Em[i][:, None] * S[0, p, i][None, :]
            else:
                model = np.zeros_like(emp)
                model[mt.BRING_OBS] = S[action, p, i]
            tol = 5 * np.sqrt(model * (1 - model) / n) + 2.0 / n
            assert np.all(np.abs(emp - model) <= tol), (k, action)


@_traces_group
def test_gradient_finite_and_matches_differences(small_traces):
    data = fit._padded({k: v for k, v in fit.prepare(small_traces).items()
                        if not isinstance(v, int)})
    f = lambda e, a: fit.log_likelihood(e, a, data)
    g = jax.jit(jax.grad(f, argnums=(0, 1)))(0.7, 0.8)
    assert all(np.isfinite(float(x)) for x in g)
    h = 1e-2
    ll = jax.jit(f)
    fd_e = (float(ll(0.7 + h, 0.8)) - float(ll(0.7 - h, 0.8))) / (2 * h)
    fd_a = (float(ll(0.7, 0.8 + h)) - float(ll(0.7, 0.8 - h))) / (2 * h)
    assert abs(float(g[0]) - fd_e) < 0.02 * abs(fd_e) + 0.5
    assert abs(float(g[1]) - fd_a) < 0.02 * abs(fd_a) + 0.5


@_traces_group
def test_recovery_within_three_stderr(small_traces):
    for labels in (False, True):
        r = fit.fit_traces(small_traces, use_labels=labels)
        assert r["episodes"] == 60
        for k, true in (("expertise", E_TRUE), ("accuracy", A_TRUE)):
            est, se = r[k]["estimate"], r[k]["stderr"]
            assert 0 < se < 0.2, (k, se)
            assert abs(est - true) < 3 * se, (labels, k, est, se)


@_traces_group
def test_cli_json(tmp_path, small_traces, capsys):
    src = tmp_path / "run.json"
    src.write_text(json.dumps({"domain": "maintenance", "params": {"expertise": 0.75},
                               "traces": small_traces}))
    out = tmp_path / "fit.json"
    fit_cli.main(["fit", str(src), "--domain", "maintenance", "--json", str(out)])
    res = json.loads(out.read_text())
    for k in ("expertise", "accuracy"):
        assert set(res[k]) == {"estimate", "stderr"}
        assert 0 < res[k]["estimate"] < 1 and res[k]["stderr"] > 0
    assert res["episodes"] == 60
    assert "expertise" in capsys.readouterr().out


@pytest.mark.parametrize("case, word", [
    ("missing", "not found"), ("domain", "--domain"), ("recorded", "records domain"),
    ("no_obs", "'observations'"), ("labels", "'activity'"), ("no_traces", "'traces'"),
    ("bad_obs", "'observations'")])
def test_cli_bad_input(tmp_path, capsys, case, word):
    tr = {"actions": [[0, 2, -1]], "observations": [[2, 2, -1]]}
    doc = {"domain": "maintenance", "traces": tr}
    args = ["--domain", "maintenance"]
    if case == "domain":
        args = ["--domain", "tiger"]
    elif case == "recorded":
        doc["domain"] = "tiger"
    elif case == "no_obs":
        del tr["observations"]
    elif case == "labels":
        args.append("--labels")
    elif case == "no_traces":
        doc = {"domain": "maintenance"}
    elif case == "bad_obs":
        tr["observations"] = [[2, 7, -1]]            # a bring must observe 2
    path = tmp_path / "t.json"
    if case != "missing":
        path.write_text(json.dumps(doc))
    with pytest.raises(SystemExit) as ex:
        fit_cli.main(["fit", str(path)] + args)
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err
