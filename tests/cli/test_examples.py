"""The example user domain (examples/four_door_tiger.py, docs/domains.md) end to end:
check_domain, evaluate (by reference and by instance), the CLI (run, a sweep TOML) with
--domain module:Class, and a broken user domain's one-line error."""
import json
import os
import subprocess
import sys

import pytest

import airec_jax
from examples.four_door_tiger import FourDoorTiger
from tests.helpers import airec_in_process, assert_one_line_cli_error

REF = "examples.four_door_tiger:FourDoorTiger"
SIMS, EPISODES, SEED = 16, 4, 0


def airec(*args, cwd):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [os.path.dirname(os.path.dirname(os.path.abspath(airec_jax.__file__)))]
        + os.environ.get("PYTHONPATH", "").split(os.pathsep)))
    return subprocess.run([sys.executable, "-m", "airec_jax.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def example_eval():
    return airec_jax.evaluate(REF, sims=SIMS, episodes=EPISODES, seed=SEED)


def test_check_domain_and_settings():
    airec_jax.check_domain(FourDoorTiger())          # relevance hooks included
    assert airec_jax.get_domain(REF, "noisy").params == {"accuracy": 0.6}
    with pytest.raises(airec_jax.ConfigError, match="allowed: default, noisy"):
        airec_jax.get_domain(REF, "loud")


def test_evaluate_by_reference_and_by_instance(example_eval):
    ev = example_eval
    assert ev.domain == REF and ev.setting == "default"
    assert ev.episode_returns.shape == (EPISODES,)
    by_instance = airec_jax.evaluate(FourDoorTiger(), sims=SIMS, episodes=EPISODES, seed=SEED)
    assert by_instance.domain == "four_door_tiger"
    assert by_instance.episode_returns.tolist() == ev.episode_returns.tolist()


def test_cli_run_and_sweep(example_eval, repo_root, tmp_path):
    out = tmp_path / "r.json"
    p = airec("run", "--domain", REF, "--sims", str(SIMS), "--episodes", str(EPISODES),
              "--seed", str(SEED), "--json", str(out), cwd=repo_root)
    assert p.returncode == 0, p.stderr
    rec = json.loads(out.read_text())
    assert rec["domain"] == REF and rec["setting"] == "default"
    assert rec["episode_returns"] == example_eval.episode_returns.tolist()

    cfg = tmp_path / "s.toml"
    cfg.write_text(f'episodes = {EPISODES}\nseed = {SEED}\n[[problem]]\n'
                   f'domain = "{REF}"\nplanners = ["pomcp"]\nsims = [{SIMS}]\n')
    p = airec("sweep", str(cfg), "--out", str(tmp_path / "sw"), "--no-progress",
              cwd=repo_root)
    assert p.returncode == 0, p.stderr
    cells = list((tmp_path / "sw" / "cells").glob("*.json"))
    assert len(cells) == 1
    assert json.loads(cells[0].read_text())["episode_returns"] == rec["episode_returns"]


BROKEN = '''
import dataclasses
import jax.numpy as jnp
from examples.four_door_tiger import FourDoorTiger

@dataclasses.dataclass(frozen=True, repr=False)
class Broken(FourDoorTiger):
    name = "broken"
    def step(self, key, state, action, params):
        s2, z, r, done = super().step(key, state, action, params)
        return s2, z + 7, r, done          # observations outside [0, num_obs)
'''


def test_user_domain_errors_are_one_line(repo_root, tmp_path, monkeypatch):
    (tmp_path / "broken_domain.py").write_text(BROKEN)
    p = airec("run", "--domain", "broken_domain:Broken", "--sims", "8", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "check_domain(broken): step returned observation" in lines[0]
    # The import errors in this process, run from the user's folder (no JAX import to
    # pay for twice more; the entry point ran above).
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for domain, words in (("no_such_module:X", "cannot import module 'no_such_module'"),
                          ("broken_domain:Nope", "has no attribute 'Nope'")):
        assert_one_line_cli_error(airec_in_process("run", "--domain", domain), [words])
