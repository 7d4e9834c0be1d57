"""Perception probabilities pinned exactly, not by sampling (issue #11 item 6).

A reading is a piecewise-constant function of its three uniforms
(docs/models.md#perception-noise: a coin u0 < accuracy, a field floor(3 u1), a value
floor(size u2)). On the midpoints of a 20 x 3 x 20 grid every piece gets exactly its share
of the 1200 points (0.85 = 17/20, and every field size divides 20), so counting readings
over the grid gives the observation model's probabilities exactly, here times 1200. The
domains' own step functions on given uniforms (``_step``) are used with their default
parameters, so the default accuracy, the field sizes, the observation index and the
perceived-FAIL penalty are all pinned.
"""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from domains import assembly as asm
from domains import maintenance as mt

GRID = 1200
M = mt.Maintenance()
A = asm.Assembly(asm.MODEL_LAYOUT)


def grid(n0=20, n1=3, n2=20):
    mids = lambda n: (np.arange(n) + 0.5) / n
    return np.array(list(itertools.product(mids(n0), mids(n1), mids(n2))), np.float32)


def counts(z, num_obs):
    return dict(enumerate(np.bincount(np.asarray(z), minlength=num_obs).tolist()))


def nonzero(c):
    return {k: v for k, v in c.items() if v}


def test_maintenance_perceive_distribution_is_exact():
    # Initial worker <NONE, BOARD, NONE> = 8*0 + 4*0 + 2 = 2. Masses (x 1200):
    #   exact: 0.85 + 0.05 (1/5 + 1/2 + 1/4) = 0.8975 -> 1077;
    #   activity redrawn to 1..4 (z = 8v + 2): 0.05/5 = 0.01 -> 12 each;
    #   pose redrawn to COMPARTMENT (z = 6): 0.05/2 = 0.025 -> 30;
    #   outcome redrawn to NOT_OK, OK, FAIL (z = 0, 1, 3): 0.05/4 = 0.0125 -> 15 each.
    # A perceived FAIL (z = 3) costs -2 more: reward -2.5 on 15 points, -0.5 elsewhere.
    want = {2: 1077, 10: 12, 18: 12, 26: 12, 34: 12, 6: 30, 0: 15, 1: 15, 3: 15}
    p = M.make_params()
    s = M.init_state(jax.random.PRNGKey(0), p)
    u = jnp.concatenate([jnp.full((GRID, 12), 0.3), jnp.asarray(grid())], axis=1)
    _, z, r, _ = jax.jit(jax.vmap(lambda ui: M._step(ui, s, jnp.int32(0), p)))(u)
    assert nonzero(counts(z, M.num_obs)) == want
    r = np.asarray(r)
    assert np.all(r[np.asarray(z) == 3] == -2.5) and np.all(r[np.asarray(z) != 3] == -0.5)


def test_maintenance_perceived_fail_penalty_rate():
    # True <INSPECT, BOARD, FAIL> (no multimeter): the outcome reads FAIL unless it is the
    # redrawn field and the redraw is not FAIL: 1 - 0.05 * 3/4 = 0.9625 -> 1155 points at
    # -2.5, 45 at -0.5. (The tick after the reading is not terminal: ok = 0.)
    p = M.make_params()
    s = M.init_state(jax.random.PRNGKey(0), p)
    s = s.at[mt.ACT].set(mt.INSPECT).at[mt.POSE].set(mt.BOARD).at[mt.OUT].set(mt.FAIL)
    s = s.at[mt.OK0].set(0)
    u = jnp.concatenate([jnp.full((GRID, 12), 0.3), jnp.asarray(grid())], axis=1)
    _, z, r, d = jax.jit(jax.vmap(lambda ui: M._step(ui, s, jnp.int32(0), p)))(u)
    r = np.asarray(r)
    assert (np.sum(r == -2.5), np.sum(r == -0.5)) == (1155, 45)
    assert int(np.sum(np.asarray(z) == mt.obs_index(1, 0, 3))) == 1077 and not np.any(d)


def _assembly_readings(state, action):
    p = A.make_params()
    f = A.unpack(state)
    u = jnp.asarray(grid())
    return jax.jit(jax.vmap(lambda ui: A._step(ui, f, jnp.int32(action), p)[1]))(u)


def test_assembly_perceive_distribution_is_exact():
    # Initial worker <NONE, pose 0, OK> = 20*0 + 2*0 + 1 = 1. Masses (x 1200):
    #   exact: 0.85 + 0.05 (1/4 + 1/10 + 1/2) = 0.8925 -> 1071;
    #   activity redrawn to 1..3 (z = 20v + 1): 0.05/4 -> 15 each;
    #   pose redrawn to 1..9 (z = 2v + 1): 0.05/10 -> 6 each;
    #   outcome redrawn to FAIL (z = 0): 0.05/2 -> 30.
    want = {1: 1071, 21: 15, 41: 15, 61: 15, 0: 30}
    want.update({2 * v + 1: 6 for v in range(1, 10)})
    z = _assembly_readings(A.initial_state(jnp.asarray([0, 1])), asm.PERCEIVE)
    assert nonzero(counts(z, A.num_obs)) == want


@pytest.mark.parametrize("stock,want_one", [(1, 1020), (0, 180)])
def test_assembly_container_inspection_accuracy(stock, want_one):
    # Inspect container 3: "not empty" (1) w.p. 0.85 if it holds a part, 0.15 if empty.
    s = A.initial_state(jnp.asarray([0, 1])).at[asm.STOCK0 + 3].set(stock)
    z = np.asarray(_assembly_readings(s, asm.INSPECT0 + 3))
    assert int(np.sum(z == 1)) == want_one and int(np.sum(z == 0)) == GRID - want_one


@pytest.mark.parametrize("layout,parts,want_true", [
    (asm.MODEL_LAYOUT, 2, 600), (asm.MODEL_LAYOUT, 3, 1020),
    (asm.PAPER_LAYOUT, 1, 600), (asm.PAPER_LAYOUT, 2, 1020)])
def test_assembly_truck_inspection_accuracy_by_progress(layout, parts, want_true):
    # Truck 0 of type 1: the reading is the type w.p. 0.5 below 50 % progress, 0.85 from
    # 50 % on (docs/models.md#assembly-actions-and-step,
    # docs/models.md#assembly-differences-and-quirks): model layout 2 of 5 parts (40 %) vs
    # 3 (60 %), paper layout 1 of 4 (25 %) vs exactly 2 of 4 (50 %, informative: the test
    # is >=).
    dom = A if layout is asm.MODEL_LAYOUT else asm.Assembly(layout)
    s = dom.initial_state(jnp.asarray([1, 0])).at[asm.ASM0].set(parts)
    p = dom.make_params()
    z = jax.jit(jax.vmap(lambda ui: dom._step(ui, dom.unpack(s), jnp.int32(asm.INSPECT_TRUCK),
                                              p)[1]))(jnp.asarray(grid()))
    z = np.asarray(z)
    assert int(np.sum(z == 1)) == want_true and int(np.sum(z == 0)) == GRID - want_true
