"""Intention readout: domain hooks on real states, the JAX posterior, host metrics."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from airec_jax.model import intentions as it
from airec_jax.model.domain import Domain
from domains import assembly as asm_mod
from domains import maintenance as mt
from domains.assembly import Assembly
from domains.maintenance import Maintenance
from domains.tiger import Tiger


_MT_INDEX = {"act": mt.ACT, "pose": mt.POSE, "out": mt.OUT, "ok0": mt.OK0,
             "ok1": mt.OK0 + 1, "present": slice(mt.PRESENT0, mt.PRESENT0 + 6)}


def _maint_state(**fields):
    """A Maintenance initial state (numpy) with some fields overwritten."""
    s = np.zeros(mt.STATE_SIZE, np.int32)
    s[mt.OUT] = mt.OUT_NONE
    s[mt.ACTIVE0:mt.ACTIVE0 + 6] = 1
    for k, v in fields.items():
        s[_MT_INDEX[k]] = v
    return jnp.asarray(s)


# ---- hooks on real states ------------------------------------------------------------------
def test_hooks_declared_consistently():
    for d in (Maintenance(), Assembly(), Assembly(asm_mod.PAPER_LAYOUT), Tiger()):
        names = [n for n, _ in it.variables(d)]
        assert len(set(names)) == len(names) and names
        assert set(it.needs(d)) <= set(names)
        y = np.asarray(jax.jit(lambda k, p: d.intentions(d.init_state(k, p)))(
            jax.random.PRNGKey(3), d.make_params()))
        assert y.dtype == np.int32 and y.shape == (len(names),)
        for v, (_, labels) in enumerate(it.variables(d)):
            assert -1 <= y[v] < len(labels)
    assert it.variables(Domain()) == () and it.num_values(Domain()) == 0


def test_maintenance_readout_agrees_with_fields():
    d = Maintenance()
    p = d.make_params()
    read = jax.jit(d.intentions)
    # Initial states: faulty from ok0/ok1, no tool lacking.
    init = jax.jit(d.init_state)
    for i in range(8):
        s = init(jax.random.PRNGKey(i), p)
        y = np.asarray(read(s))
        ok0, ok1 = int(s[mt.OK0]), int(s[mt.OK0 + 1])
        assert y[0] == (1 - ok0) + 2 * (1 - ok1) and y[1] == -1
    # Hand-made activities: the tool the activity requires, while it is absent.
    cases = [((mt.INSPECT, mt.BOARD), 1), ((mt.SCREW, mt.COMPARTMENT), 0),
             ((mt.REPLACE, mt.BOARD), 2), ((mt.INSPECT, mt.COMPARTMENT), -1),
             ((mt.NONE, mt.BOARD), -1), ((mt.DONE, mt.BOARD), -1)]
    for (act, pose), tool in cases:
        absent = np.zeros(6, np.int32)
        assert int(read(_maint_state(act=act, pose=pose, present=absent))[1]) == tool
        assert int(read(_maint_state(act=act, pose=pose, present=1 - absent))[1]) == -1
    assert int(read(_maint_state(ok0=0, ok1=0))[0]) == 3
    assert int(read(_maint_state(ok0=1, ok1=0))[0]) == 2


def test_maintenance_readout_along_random_episodes():
    """After real steps (random actions), the readout matches a reference read off the
    unpacked fields, and tool >= 0 exactly when that tool's needed flag is set."""
    d = Maintenance()
    p = d.make_params()
    B, T = 16, 12

    def play(key):
        def body(s, k):
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, 2) * jax.random.randint(ka, (), 1, 4)
            s2, _, _, _ = d.step(ks, s, a, p)
            return s2, (s2, d.intentions(s2))
        k0, k1 = jax.random.split(key)
        _, out = jax.lax.scan(body, d.init_state(k0, p), jax.random.split(k1, T))
        return out

    states, ys = jax.jit(jax.vmap(play))(jax.random.split(jax.random.PRNGKey(7), B))
    states, ys = np.asarray(states).reshape(-1, mt.STATE_SIZE), np.asarray(ys).reshape(-1, 2)
    seen = set()
    for s, y in zip(states, ys):
        act, pose = s[mt.ACT], s[mt.POSE]
        req = {(mt.SCREW, mt.COMPARTMENT): 0, (mt.INSPECT, mt.BOARD): 1,
               (mt.REPLACE, mt.BOARD): 2}.get((int(act), int(pose)), -1)
        want = req if req >= 0 and s[mt.PRESENT0 + req] == 0 else -1
        assert y[1] == want
        assert y[0] == (1 - s[mt.OK0]) + 2 * (1 - s[mt.OK0 + 1])
        if want >= 0:
            assert s[mt.NEEDED0 + want] == 1      # the tick that entered it marked it
        seen.add(int(y[1]))
    assert {-1, 1} <= seen                          # some episodes lacked the multimeter


def test_assembly_readout_glue_types_and_the_cabin_need():
    d = Assembly()
    p = d.make_params()
    read = jax.jit(d.intentions)
    for types in ((0, 0), (0, 1), (1, 0), (1, 1)):
        s = d.initial_state(jnp.asarray(types))
        assert list(np.asarray(read(s))) == [types[0], types[1], -1]
    # The worker alone (no restock): the cabin's only part goes to truck 0, so the need
    # arises when truck 1's next part is the cabin, and lasts while the worker fails.
    s = d.initial_state(jnp.asarray((1, 0)))
    # One compiled step for everything; perceive = one worker tick and a reading.
    act = jax.jit(lambda s, a: d.step(jax.random.PRNGKey(0), s, a, p)[0])
    first = None
    for t in range(30):
        f = d.unpack(np.asarray(s))
        y = np.asarray(read(s))
        assert list(y[:2]) == [1, 0]
        cur, a = int(f["cur"]), np.asarray(f["asm"])
        if y[2] >= 0:
            assert y[2] == 2 and cur == 1 and a[1] == 2 and int(f["stock"][2]) == 0
            first = t if first is None else first
        elif first is not None:
            break
        if int(f["act"]) == asm_mod.NONE and a[cur] == 5 and int(f["glue"]) < 0:
            s = act(s, d.glue_action0 + int(f["type"][cur]))   # the right glue, in time
        else:
            s = act(s, asm_mod.PERCEIVE)
    assert first is not None
    assert int(np.asarray(read(s))[2]) == 2        # still failing at the cabin
    restock = d.restock_action0 + 2
    s2 = act(s, restock)
    assert int(np.asarray(read(s2))[2]) == -1


def test_tiger_readout():
    d = Tiger()
    assert int(d.intentions(jnp.array([1], jnp.int32))[0]) == 1
    assert int(d.intentions(jnp.array([0], jnp.int32))[0]) == 0


# ---- the JAX posterior -------------------------------------------------------------------
def test_posterior_histogram_over_live_particles():
    d = Maintenance()
    rows = [_maint_state(ok0=1, ok1=1),                      # neither, no tool
            _maint_state(ok0=0, ok1=1, act=mt.INSPECT, pose=mt.BOARD),   # board, multimeter
            _maint_state(ok0=0, ok1=1),                      # board
            _maint_state(ok0=0, ok1=0, act=mt.SCREW, pose=mt.COMPARTMENT),  # both, screwdr.
            _maint_state(ok0=1, ok1=0)]                      # dead padding (count = 4)
    belief = jnp.stack(rows)
    post = np.asarray(jax.jit(lambda b, c: it.posterior(d, b, c))(belief, 4))
    K = it.num_values(d)
    assert post.shape == (2, K + 1) and K == 4
    np.testing.assert_allclose(post[0], [0.25, 0.5, 0.0, 0.25, 0.0])
    np.testing.assert_allclose(post[1], [0.25, 0.25, 0.0, 0.0, 0.5])   # 2 of 4: none
    # vmappable over a batch of beliefs with their own counts; count 0 gives zeros.
    batch = jax.jit(jax.vmap(lambda b, c: it.posterior(d, b, c)))(
        jnp.stack([belief, belief]), jnp.array([1, 0]))
    np.testing.assert_allclose(np.asarray(batch[0, 0]), [1, 0, 0, 0, 0])
    assert float(jnp.sum(batch[1])) == 0.0
    np.testing.assert_array_equal(np.asarray(jax.jit(lambda s: it.truth(d, s))(rows[3])), [3, 0])
    assert it.posterior(Domain(), belief, 4).shape == (0, 1)


def test_trace_block_drops_padding_and_keeps_none_for_needs():
    d = Maintenance()
    P = np.zeros((2, 2, 5))
    P[:, 0, :4] = [[0.5, 0.5, 0, 0], [0, 1, 0, 0]]
    P[:, 1, [0, 4]] = [[0.2, 0.8], [0.0, 1.0]]
    block = it.trace_block(d, P, np.array([[1, -1], [1, 0]]))
    assert block["faulty"]["labels"] == ["neither", "board", "compartment", "both"]
    assert block["faulty"]["posterior"] == [[0.5, 0.5, 0, 0], [0, 1, 0, 0]]
    assert block["tool"]["labels"] == ["screwdriver", "multimeter", "part", "none"]
    assert block["tool"]["posterior"][0] == [0.2, 0, 0, 0.8]
    assert block["tool"]["truth"] == [-1, 0] and block["tool"]["need"]
    assert not block["faulty"]["need"]


# ---- host metrics on hand-computed numbers ---------------------------------------------------
def test_accuracy_log_loss_brier_by_hand():
    post = [[0.5, 0.5, 0.0],    # truth -1: excluded
            [0.8, 0.2, 0.0],    # right;  -ln .8;  .04 + .04
            [0.3, 0.7, 0.0],    # wrong;  -ln .3;  .49 + .49
            [0.0, 0.0, 0.0]]    # empty belief -> uniform 1/3: argmax 0, wrong
    m = it.variable_metrics(post, [-1, 0, 0, 1])
    assert m["accuracy"] == pytest.approx(1 / 3)
    assert m["log_loss"] == pytest.approx((-math.log(.8) - math.log(.3) + math.log(3)) / 3)
    assert m["brier"] == pytest.approx((0.08 + 0.98 + 6 / 9) / 3)
    assert math.isnan(m["lead_time"]) and "needs" not in m
    none = it.variable_metrics(post, [-1, -1, -1, -1])
    assert all(math.isnan(none[k]) for k in it.METRICS)
    floor = it.variable_metrics([[1.0, 0.0]], [1])
    assert floor["log_loss"] == pytest.approx(-math.log(1e-6))
    assert floor["brier"] == pytest.approx(2.0) and floor["accuracy"] == 0.0


def test_lead_time_by_hand():
    y = [-1, -1, 1, 1, -1, 0, 0, -1, 1]
    p = np.full((9, 3), 1 / 3)
    p[1] = [0.05, 0.95, 0.0]     # need 1 arises at t=2; known at t=1: lead +1
    p[6] = [0.92, 0.08, 0.0]     # need 0 arises at t=5; known at t=6: lead -1
    # need 1 arises again at t=8 (window [7, 8]): never >= 0.9: missed.
    assert it.lead_times(p, y) == [1, -1, None]
    m = it.variable_metrics(p, y, need=True)
    assert m["lead_time"] == pytest.approx(0.0)
    assert (m["needs"], m["recognised"]) == (3, 2)
    # The window starts after the previous defined step: knowledge at t=3 (during the
    # first need) does not count for the second (window [4, 6]).
    p2 = np.full((9, 3), 1 / 3)
    p2[3] = [0.95, 0.05, 0]
    assert it.lead_times(p2, y) == [None, None, None]
    # Back-to-back needs: the second's window is the need itself (lead <= 0).
    assert it.lead_times([[1, 0], [1, 0], [0, 1]], [0, 0, 1]) == [0, 0]
    assert it.lead_times([[0.95, 0.05], [0.95, 0.05], [0.95, 0.05]], [-1, 0, 1]) == [1, None]


def test_lead_time_threshold_is_exactly_0_9():
    # Posteriors between 0.8 and 0.9 do not recognise a need; exactly 0.9 does (>=).
    # Every default-threshold entry point is checked, so moving THRESHOLD (or one
    # function's default) off 0.9 fails here.
    y = [-1, 0, 0, -1, 1, 1, -1, 0, 0]
    p = np.full((9, 3), 1 / 3)
    p[0] = [0.85, 0.15, 0]       # need 0 arises at t=1 (window [0, 2]): 0.85, 0.89, 0.89
    p[1] = p[2] = [0.89, 0.11, 0]  # -> never >= 0.9: missed (0.8 would say lead +1)
    p[3] = [0.10, 0.90, 0]       # need 1 arises at t=4 (window [3, 5]): 0.9 at t=3: lead +1
    p[6] = [0.80, 0.20, 0]       # need 0 arises at t=7 (window [6, 8]): 0.8 at t=6,
    p[7] = [0.85, 0.15, 0]       # 0.85 at t=7, 0.9 at t=8: lead 7 - 8 = -1
    p[8] = [0.90, 0.10, 0]       # (0.8 would say lead +1)
    assert it.lead_times(p, y) == [None, 1, -1]
    assert it.lead_times(p, y, threshold=0.8) == [1, 1, 1]     # the threshold decides
    m = it.variable_metrics(p, y, need=True)
    assert (m["needs"], m["recognised"], m["lead_time"]) == (3, 2, 0.0)
    block = {"tool": {"labels": ["a", "b", "none"], "need": True, "posterior": p.tolist(),
                      "truth": y}}
    assert it.episode_metrics(block)["tool"]["lead_time"] == 0.0
    cell = it.summarize([{"intentions": block}])["cell"]["tool"]
    assert (cell["needs"], cell["recognised"], cell["lead_time"]) == (3, 2, 0.0)
    assert it.THRESHOLD == 0.9                  # what the viewer draws its marks with


def test_episode_and_cell_metrics():
    block = {"tool": {"labels": ["a", "b", "none"], "need": True,
                      "posterior": [[0, 0, 1], [0.95, 0, 0.05], [1, 0, 0], [0, 0, 1]],
                      "truth": [-1, -1, 0, -1]},
             "side": {"labels": ["l", "r"], "need": False,
                      "posterior": [[0.5, 0.5], [0.5, 0.5], [0, 1], [0, 1]],
                      "truth": [1, 1, 1, 1]}}
    e1 = it.episode_metrics(block)
    assert e1["tool"]["lead_time"] == 1.0 and e1["tool"]["accuracy"] == 1.0
    assert e1["side"]["accuracy"] == 0.5 and math.isnan(e1["side"]["lead_time"])
    block2 = {"tool": dict(block["tool"], truth=[-1, -1, -1, -1])}
    e2 = it.episode_metrics(block2)
    cell = it.cell_metrics([e1, e2])
    assert cell["tool"]["lead_time"] == 1.0 and cell["tool"]["accuracy"] == 1.0
    assert (cell["tool"]["needs"], cell["tool"]["recognised"]) == (1, 1)
    assert cell["side"]["accuracy"] == 0.5
    s = it.summarize([{"intentions": block}, {"intentions": block2}, {}])
    assert len(s["episodes"]) == 3
    assert s["cell"]["tool"] == cell["tool"] and s["cell"]["side"]["brier"] == 0.25
