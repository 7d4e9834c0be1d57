"""Assembly domain, exactly as docs/models.md#assembly (quirks included).

Two trucks are built part by part from numbered containers and then glued; the robot
perceives the worker, inspects the truck (glue type) or a container (empty?), brings glue
or restocks containers. Two layouts (docs/models.md#assembly-layouts): ``MODEL_LAYOUT``
(7 containers, the one the model runs and the default) and ``PAPER_LAYOUT`` (6 containers,
the paper's text).

State (int32[13 + 4*Kc], Kc = number of containers; 41 for the model layout):
``[act, pose, out, cur, glue, type0, type1, asm0, asm1, done0, done1, stock[Kc],
needed[Kc], eflag[Kc], active[Kc], d0, d1]``. ``glue`` is -1 (none) or the glue type held;
``d[i]`` is the signed count of informative truck-type readings ("0" minus "1"), an exact
replacement for the model's P0 = 1/(1 + ((1-a)/a)^d). The dead variables (P(empty) and its
likelihoods, the type latch) are dropped (nothing reads them;
docs/models.md#assembly-state).

Every robot step holds exactly one worker tick, and the worker is deterministic, so a step
needs only 3 uniforms (one noisy reading) and a local move 9; each is one random call.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import operator

import jax
import jax.numpy as jnp
import numpy as np

from airec_jax.model.domain import Domain, coin, noisy_fields, randint_from

# Worker activity and outcome.
NONE, WAIT, ASSEMBLE, GLUE = 0, 1, 2, 3
FAIL, OK = 0, 1
NUM_ACTIVITIES = 4
NO_GLUE = -1
CAPACITY, REFILL = 15, 5
ENTROPY_LIMIT = 0.5          # bits; the truck type is "certain" at or below it
NUM_PARTICLE_CONTAINERS = 5  # IRE features 2..6 only reach the particles
                             # (docs/models.md#assembly-ire)

# Pose: 0 none, 1 + g glue type g, 3 + k container k.
POSE_NONE, POSE_GLUE0, POSE_CONTAINER0 = 0, 1, 3

# Fixed state offsets; the per-container blocks follow (their offsets are on the instance).
ACT, POSE, OUT, CUR, GLUE_HELD = 0, 1, 2, 3, 4
TYPE0 = 5     # type[0..1]
ASM0 = 7      # asm[0..1]
DONE0 = 9     # done[0..1]
STOCK0 = 11   # stock[0..Kc-1]

PERCEIVE, INSPECT_TRUCK, INSPECT0 = 0, 1, 2

# The model's P0 = L0/(L0 + L1) is a double; it is exactly 1 once ((1-a)/a)^d <= 2^-53 and
# exactly 0 once 1/(1 + ((1-a)/a)^d) underflows, and its entropy is then undefined, which
# the model counts as uncertain (docs/models.md#assembly-truck-type-evidence). In log
# space t = d*ln((1-a)/a):
_T_P0_ONE = -53.0 * math.log(2.0)
_T_P0_ZERO = 1074.0 * math.log(2.0)


@dataclasses.dataclass(frozen=True)
class Layout:
    """A truck/container layout (docs/models.md#assembly-layouts). Both trucks need glue.

    parts: per truck (exactly 2), the containers of its parts in assembly order.
    stock: initial stock per container (capacity 15).
    """
    name: str
    parts: tuple
    stock: tuple
    num_containers: int
    container_names: tuple = ()

    def __post_init__(self):
        if len(self.parts) != 2:
            raise ValueError(f"layout {self.name}: exactly 2 trucks, got {len(self.parts)}")
        if len(self.stock) != self.num_containers:
            raise ValueError(f"layout {self.name}: stock has {len(self.stock)} entries, "
                             f"expected num_containers={self.num_containers}")
        for p in self.parts:
            if not p or any(not 0 <= k < self.num_containers for k in p):
                raise ValueError(f"layout {self.name}: bad part list {p!r}")
        if any(not 0 <= s <= CAPACITY for s in self.stock):
            raise ValueError(f"layout {self.name}: stock must lie in [0, {CAPACITY}]")
        if self.container_names and len(self.container_names) != self.num_containers:
            raise ValueError(f"layout {self.name}: one name per container")


MODEL_LAYOUT = Layout(
    name="model",
    parts=((0, 1, 2, 5, 6), (0, 1, 2, 3, 4)),   # truck 0 yellow, truck 1 blue
    stock=(2, 2, 1, 1, 1, 1, 1),
    num_containers=7,
    container_names=("front chassis", "rear chassis", "cabin", "blue trailer", "blue lid",
                     "yellow trailer", "yellow lid"),
)

PAPER_LAYOUT = Layout(
    name="paper",
    parts=((0, 2, 1, 5), (0, 4, 1, 5)),          # truck 0 blue, truck 1 red
    stock=(1, 2, 2, 0, 2, 1),
    num_containers=6,
    container_names=("chassis", "wheels", "blue cabin", "yellow cabin", "red cabin",
                     "container"),
)


def _pick(v, i):
    """v[i] for a traced index (0 if i is out of range), as a select chain unrolled over
    the short static axis: elementwise, so it fuses into its readers, where a gather or a
    one-hot sum is a kernel of its own on a CPU. Equal to the one-hot sum bit for bit."""
    out = jnp.where(i == 0, v[0], 0)
    for j in range(1, v.shape[0]):
        out = jnp.where(i == j, v[j], out)
    return out


def _put(v, i, x):
    """v with v[i] := x, as a one-hot select (no scatter)."""
    return jnp.where(jnp.arange(v.shape[0]) == i, x, v)


@dataclasses.dataclass(frozen=True, repr=False)
class Assembly(Domain):
    name = "assembly"
    reward_range = 30.0
    supports_relevance = True
    # Long uniform rollouts: 4 rollout steps per lane iteration (x1.9 sims/s, measured
    # by scripts/benchmark.py Part 4); results do not depend on it.
    rollout_burst = 4

    STEP_UNIFORMS = 3   # one noisy reading: coin, field, value (u[0] is every coin)
    MOVE_UNIFORMS = 6   # transform, pick, value, one fresh reading

    layout: Layout = MODEL_LAYOUT

    def __post_init__(self):
        layout = self.layout
        kc = layout.num_containers
        num_poses = POSE_CONTAINER0 + kc
        glue_action0 = INSPECT0 + kc
        restock_action0 = glue_action0 + 2
        needed0 = STOCK0 + kc
        eflag0 = needed0 + kc
        active0 = eflag0 + kc
        evidence0 = active0 + kc             # d[0..1]
        self._derive(num_containers=kc, num_poses=num_poses,
                     num_obs=NUM_ACTIVITIES * num_poses * 2, glue_action0=glue_action0,
                     restock_action0=restock_action0, num_actions=restock_action0 + kc,
                     needed0=needed0, eflag0=eflag0, active0=active0,
                     evidence0=evidence0, state_size=evidence0 + 2)

        names = layout.container_names or tuple(f"container {k}" for k in range(kc))
        # IRE (docs/models.md#assembly-ire): feature 0/1 = glue type, 2+k = container k;
        # table order (glue 0), (glue 1), then per container (inspect k), (restock k).
        self._derive(
            action_names=(("perceive", "inspect truck")
                          + tuple(f"inspect {n}" for n in names)
                          + ("bring glue 0", "bring glue 1")
                          + tuple(f"restock {n}" for n in names)),
            num_features=2 + kc,
            entry_action=((glue_action0, glue_action0 + 1)
                          + sum(((INSPECT0 + k, restock_action0 + k)
                                 for k in range(kc)), ())),
            entry_feature=(0, 1) + sum(((2 + k, 2 + k) for k in range(kc)), ()))

        # Part lists, flattened [truck * width + position], padded with the last part.
        width = max(len(p) for p in layout.parts)
        self._derive(
            _width=width,
            _parts=np.array(sum((list(p) + [p[-1]] * (width - len(p))
                                 for p in layout.parts), []), np.int32),
            _nparts=np.array([len(p) for p in layout.parts], np.int32),
            _sizes=np.array([NUM_ACTIVITIES, num_poses, 2], np.int32))

    def __repr__(self):
        return f"<Assembly {self.layout.name}>"

    def default_params(self):
        # expertise is unused (docs/models.md#assembly-worker-policy)
        return {"accuracy": 0.85, "expertise": 0.75}

    # ---- state packing ------------------------------------------------------------------
    def unpack(self, s):
        """The state as named fields: scalars, int32[2] per truck, int32[Kc] per container."""
        kc = self.num_containers
        return dict(act=s[ACT], pose=s[POSE], out=s[OUT], cur=s[CUR], glue=s[GLUE_HELD],
                    type=s[TYPE0:TYPE0 + 2], asm=s[ASM0:ASM0 + 2], done=s[DONE0:DONE0 + 2],
                    stock=s[STOCK0:STOCK0 + kc], needed=s[self.needed0:self.needed0 + kc],
                    eflag=s[self.eflag0:self.eflag0 + kc],
                    active=s[self.active0:self.active0 + kc],
                    d=s[self.evidence0:self.evidence0 + 2])

    def pack(self, f):
        scalars = jnp.stack([f["act"], f["pose"], f["out"], f["cur"], f["glue"]])
        return jnp.concatenate([scalars, f["type"], f["asm"], f["done"], f["stock"],
                                f["needed"], f["eflag"], f["active"], f["d"]]).astype(jnp.int32)

    def stock(self, s):
        return self.unpack(s)["stock"]

    def needed(self, s):
        return self.unpack(s)["needed"]

    def eflag(self, s):
        return self.unpack(s)["eflag"]

    def active(self, s):
        return self.unpack(s)["active"]

    def obs_index(self, act, pose, out):
        return (2 * self.num_poses * act + 2 * pose + out).astype(jnp.int32)

    def uncertain(self, d, params):
        """Is a truck with evidence count d uncertain, H2(P0) > 0.5 bit
        (docs/models.md#assembly-truck-type-evidence)?"""
        a = params["accuracy"]
        t = jnp.where(d == 0, 0.0, d * jnp.log((1.0 - a) / a))   # P0 = 1/(1 + e^t)
        tc = jnp.clip(t, -100.0, 100.0)
        h_bits = (jax.nn.softplus(tc) - tc * jax.nn.sigmoid(tc)) / math.log(2.0)
        undefined = (t <= _T_P0_ONE) | (t >= _T_P0_ZERO)
        return (h_bits > ENTROPY_LIMIT) | undefined

    def _informative(self, f):
        """Truck inspection is accurate iff truck cur is >= 50 % assembled
        (docs/models.md#assembly-differences-and-quirks)."""
        cur = f["cur"]
        return 2 * _pick(f["asm"], cur) >= _pick(jnp.asarray(self._nparts), cur)

    # ---- model ------------------------------------------------------------------------
    def init_state(self, key, params):
        types = jax.random.bernoulli(key, 0.5, (2,)).astype(jnp.int32)
        return self.initial_state(types)

    def initial_state(self, types):
        """The initial state for given glue types (int[2]), the only randomness of the
        initial state (docs/models.md#assembly-initial-state)."""
        kc = self.num_containers
        z2, zk = jnp.zeros((2,), jnp.int32), jnp.zeros((kc,), jnp.int32)
        i32 = jnp.int32
        return self.pack(dict(
            act=i32(NONE), pose=i32(POSE_NONE), out=i32(OK), cur=i32(0), glue=i32(NO_GLUE),
            type=jnp.asarray(types, jnp.int32), asm=z2, done=z2,
            stock=jnp.asarray(self.layout.stock, jnp.int32), needed=zk, eflag=zk,
            active=jnp.ones((kc,), jnp.int32), d=z2))

    def worker_tick(self, s, params):
        """One (deterministic) worker tick (docs/models.md#assembly-worker-policy). Returns
        (state', w, terminal)."""
        f, w, terminal = self._tick(self.unpack(s))
        return self.pack(f), w, terminal

    def _tick(self, f):
        act, pose, out, cur = f["act"], f["pose"], f["out"], f["cur"]
        done = f["done"] == 1
        asm_c = _pick(f["asm"], cur)
        has_part = asm_c < _pick(jnp.asarray(self._nparts), cur)
        slot = cur * self._width + jnp.clip(asm_c, 0, self._width - 1)
        next_part = _pick(jnp.asarray(self._parts), slot)
        terminal = done[0] & done[1]

        # Stage (i): completion test + transition (reads only act/out and the trucks).
        is_ok = out == OK
        new_act = jnp.select(
            [act == NONE, act == ASSEMBLE, act == WAIT, act == GLUE],
            [jnp.where(has_part, ASSEMBLE, GLUE), jnp.where(is_ok, NONE, WAIT), NONE,
             jnp.where(is_ok, NONE, WAIT)], act)
        new_pose = jnp.where(act == NONE,
                             jnp.where(has_part, POSE_CONTAINER0 + next_part,
                                       POSE_GLUE0 + _pick(f["type"], cur)), pose)
        glued = (act == GLUE) & is_ok
        new_pose = jnp.where(glued, POSE_NONE, new_pose)
        new_cur = jnp.where(glued & _pick(done, cur) & (cur == 0), 1, cur)
        new_act = jnp.where(terminal, NONE, new_act)
        new_pose = jnp.where(terminal, POSE_NONE, new_pose)
        new_cur = jnp.where(terminal, cur, new_cur)

        # Stage (ii): outcome of the new activity and the worker reward.
        stock = f["stock"]
        at_k = jnp.arange(self.num_containers) == new_pose - POSE_CONTAINER0
        assembling = new_act == ASSEMBLE
        took = assembling & (jnp.sum(jnp.where(at_k, stock, 0)) > 0)
        on_cur = jnp.arange(2) == new_cur
        gluing = new_act == GLUE
        glue_ok = gluing & (f["glue"] == new_pose - POSE_GLUE0)
        failed = (assembling & ~took) | (gluing & ~glue_ok)
        w = jnp.where(new_act == WAIT, -2.0,
                      jnp.where(failed, -5.0, jnp.where(glue_ok, 5.0, 0.0)))
        f = dict(f, act=new_act, pose=new_pose, out=jnp.where(failed, FAIL, OK), cur=new_cur,
                 glue=jnp.where(glue_ok, NO_GLUE, f["glue"]),
                 stock=stock - (at_k & took), asm=f["asm"] + (on_cur & took),
                 done=jnp.where(on_cur & glue_ok, 1, f["done"]))
        return f, w, terminal

    def _perceive(self, u, f, params):
        fields = jnp.stack([f["act"], f["pose"], f["out"]])
        g = noisy_fields(u, fields, jnp.asarray(self._sizes), params["accuracy"])
        return self.obs_index(g[0], g[1], g[2])

    def _inspect_container(self, u0, f, k, params):
        full = _pick(f["stock"], k) > 0
        return jnp.where(coin(u0, params["accuracy"]), full, ~full).astype(jnp.int32)

    def _inspect_truck(self, u0, f, params):
        q = jnp.where(self._informative(f), params["accuracy"], 0.5)
        t = _pick(f["type"], f["cur"])
        return jnp.where(coin(u0, q), t, 1 - t).astype(jnp.int32)

    def step(self, key, state, action, params):
        u = jax.random.uniform(key, (self.STEP_UNIFORMS,))
        f, z, r, done = self._step(u, self.unpack(state), action, params)
        return self.pack(f), z, r, done

    def _step(self, u, f, action, params):
        """The step of docs/models.md#assembly-actions-and-step on given uniforms u[0..2],
        over unpacked fields."""
        kc = self.num_containers
        action = jnp.asarray(action, jnp.int32)
        is_truck = action == INSPECT_TRUCK
        is_cont = (action >= INSPECT0) & (action < self.glue_action0)
        is_glue = (action >= self.glue_action0) & (action < self.restock_action0)
        is_restock = action >= self.restock_action0

        # Action effect and observation, on the pre-tick state.
        z_perc = self._perceive(u, f, params)
        z_cont = self._inspect_container(u[0], f, action - INSPECT0, params)
        z_truck = self._inspect_truck(u[0], f, params)
        z = jnp.select([action == PERCEIVE, is_truck, is_cont], [z_perc, z_truck, z_cont], 1)

        at_r = is_restock & (jnp.arange(kc) == action - self.restock_action0)
        over = f["stock"] > CAPACITY - REFILL
        over_r = _pick(over, action - self.restock_action0) == 1    # no reduction kernel
        r = jnp.where(is_restock, jnp.where(over_r, -5.0, -2.0),
                      jnp.where(is_glue, -2.0, -0.5))
        stock = jnp.where(at_r, jnp.where(over, CAPACITY, f["stock"] + REFILL), f["stock"])
        informative = is_truck & self._informative(f)
        evidence = jnp.where(z_truck == 0, 1, -1)
        f = dict(f, stock=stock, eflag=jnp.where(at_r, 0, f["eflag"]),
                 needed=jnp.where(at_r, 0, f["needed"]),
                 glue=jnp.where(is_glue, action - self.glue_action0, f["glue"]),
                 d=f["d"] + jnp.where(informative & (jnp.arange(2) == f["cur"]), evidence, 0))

        # One worker tick; its terminal flag is the step's.
        f, w, done = self._tick(f)
        r = r + w

        # Knowledge: a failed assembly makes its container needed; the defective empty
        # flag marks container 0 whenever any container is empty
        # (docs/models.md#assembly-differences-and-quirks).
        failed_at = ((f["act"] == ASSEMBLE) & (f["out"] == FAIL)
                     & (jnp.arange(kc) == f["pose"] - POSE_CONTAINER0))
        any_empty = functools.reduce(operator.or_, [f["stock"][i] == 0 for i in range(kc)])
        f = dict(f, needed=jnp.where(failed_at, 1, f["needed"]),
                 eflag=jnp.where(any_empty & (jnp.arange(kc) == 0), 1, f["eflag"]))
        return f, z.astype(jnp.int32), r.astype(jnp.float32), done

    def legal_actions(self, state, params):
        return jnp.ones((self.num_actions,), bool)

    def local_move(self, key, prev_state, action, obs, params):
        """One step with the real action, then T0/T1/T2, validate
        (docs/models.md#assembly-local-move)."""
        kc = self.num_containers
        u = jax.random.uniform(key, (self.STEP_UNIFORMS + self.MOVE_UNIFORMS,))
        action = jnp.asarray(action, jnp.int32)
        f, _, _, _ = self._step(u[:self.STEP_UNIFORMS], self.unpack(prev_state), action,
                                params)
        v = u[self.STEP_UNIFORMS:]       # [transform, pick, value, reading u0..u2]
        rd = v[3:6]
        is_cont = (action >= INSPECT0) & (action < self.glue_action0)
        is_restock = action >= self.restock_action0

        which = randint_from(v[0], 3)
        t0, t1, t2 = which == 0, which == 1, which == 2

        # T0: take one part out of container k (an empty one gets one part instead).
        k = randint_from(v[1], kc)
        at_k = t0 & (jnp.arange(kc) == k)
        stock = jnp.where(at_k, jnp.where(f["stock"] <= 0, 1, f["stock"] - 1), f["stock"])
        eflag = jnp.where(at_k & (stock == 0), 1, f["eflag"])

        # T1: redraw one field of the worker triple.
        field = randint_from(v[1], 3)
        value = randint_from(v[2], _pick(jnp.asarray(self._sizes), field))

        # T2: redraw the current truck's glue type (P0 untouched).
        on_cur = t2 & (jnp.arange(2) == f["cur"])

        g = dict(f, stock=stock, eflag=eflag,
                 act=jnp.where(t1 & (field == 0), value, f["act"]),
                 pose=jnp.where(t1 & (field == 1), value, f["pose"]),
                 out=jnp.where(t1 & (field == 2), value, f["out"]),
                 type=jnp.where(on_cur, randint_from(v[1], 2), f["type"]))

        # Validation against the real observation, by a fresh reading of g.
        reject0 = ((is_restock & (action - self.restock_action0 == k)
                    & (_pick(eflag, k) == 1))
                   | (is_cont & (self._inspect_container(rd[0], g, action - INSPECT0, params)
                                 != obs)))
        reject1 = (action == PERCEIVE) & (self._perceive(rd, g, params) != obs)
        reject2 = (action == INSPECT_TRUCK) & (self._inspect_truck(rd[0], g, params) != obs)
        reject = (t0 & reject0) | (t1 & reject1) | (t2 & reject2)
        return self.pack(g), ~reject

    def worker_activity(self, state):
        return state[ACT]

    # ---- relevance (docs/models.md#assembly-pgs, docs/models.md#assembly-ire) --------
    def _uncertain_truck(self, f, truck, params):
        return self.uncertain(_pick(f["d"], truck), params).astype(jnp.float32)

    def pgs(self, state, params):
        f = self.unpack(state)
        trucks = jnp.sum(jnp.where(f["done"] == 1, 1.0, -0.5))
        needed = jnp.sum(f["needed"]).astype(jnp.float32)
        return (trucks - needed - 0.5 * self._uncertain_truck(f, f["cur"], params)).astype(
            jnp.float32)

    def pgs_delta(self, state, action, next_state, params):
        f, g = self.unpack(state), self.unpack(next_state)
        action = jnp.asarray(action, jnp.int32)
        glued = (g["act"] == GLUE) & (g["out"] == OK)
        useful = ((action >= self.restock_action0)
                  & (_pick(f["needed"], action - self.restock_action0) == 1))
        c = g["cur"]
        du = (-0.5 * self._uncertain_truck(g, c, params)
              + 0.5 * self._uncertain_truck(f, c, params))
        delta = (jnp.where(glued, 1.5, 0.0) + jnp.where(useful, 1.0, 0.0)
                 + jnp.where(action == INSPECT_TRUCK, du, 0.0))
        return delta.astype(jnp.float32)

    def pgs_candidates(self, state, params):
        """Perceive, both glues and the active restocks; never an inspection
        (docs/models.md#assembly-pgs)."""
        kc = self.num_containers
        return jnp.concatenate([jnp.ones((1,), bool), jnp.zeros((1 + kc,), bool),
                                jnp.ones((2,), bool), self.active(state) == 1])

    def apply_features(self, state, feature_on):
        n = min(NUM_PARTICLE_CONTAINERS, self.num_containers)   # (docs/models.md#assembly-ire)
        flags = jnp.asarray(feature_on)[2:2 + n].astype(jnp.int32)
        return state.at[self.active0:self.active0 + n].set(flags)

    # ---- intention readout (airec_jax/model/intentions.py) ----------------------------------
    # "glue truck i": the glue type truck i needs (hidden until inspected or glued).
    # "container": the container of the worker's next part while it is empty, i.e. the
    # restock the worker needs before it can go on (the worker is deterministic, so the
    # need is known before the failed assembly that marks it needed); -1 when the next
    # part is in stock, or the worker is gluing or done.
    @property
    def intention_variables(self):
        names = self.layout.container_names or tuple(
            f"container {k}" for k in range(self.num_containers))
        return (("glue truck 0", ("glue 0", "glue 1")),
                ("glue truck 1", ("glue 0", "glue 1")),
                ("container", names))

    intention_needs = ("container",)

    def intentions(self, state):
        f = self.unpack(state)
        cur = f["cur"]
        asm_c = _pick(f["asm"], cur)
        has_part = asm_c < _pick(jnp.asarray(self._nparts), cur)
        slot = cur * self._width + jnp.clip(asm_c, 0, self._width - 1)
        nxt = _pick(jnp.asarray(self._parts), slot)
        # A part is "next" until it is assembled: while the worker fails at it (ASSEMBLE,
        # FAIL; WAIT) asm has not moved, so it stays the need until the restock lands.
        empty = _pick(f["stock"], nxt) == 0
        finished = (f["done"][0] == 1) & (f["done"][1] == 1)
        container = jnp.where(has_part & empty & ~finished, nxt, -1)
        return jnp.stack([f["type"][0], f["type"][1], container]).astype(jnp.int32)
