"""Peer benchmark helpers: pomdp_py's POMCP on its own shipped Tiger and RockSample.

Used by ``scripts/peer_pomdp_py.py``. pomdp_py is an optional dependency
(``pip install -e '.[bench]'``); it is imported lazily, so this module imports without it.

The peer is configured to match our POMCP as closely as pomdp_py allows:

* the shipped problem classes (``pomdp_py.problems.tiger`` / ``.rocksample``) with our
  rewards, noise (Tiger listen noise 0.15, RockSample half-efficiency distance 20),
  discount 0.95 and the Smith & Simmons RockSample(7, 8) layout;
* ``pomdp_py.POMCP(max_depth=89, discount_factor=0.95, num_sims=N,
  exploration_const=reward range, num_visits_init=0, value_init=0)`` with uniform random
  rollouts over the legal actions and a particle belief of N particles (pomdp_py's own
  tree-particle update with its duplication-style particle reinvigoration);
* simulations per second = (total simulations) / (wall time inside ``planner.plan``).

Known differences that remain are listed in :data:`MISMATCH_NOTES`.
"""
from __future__ import annotations

import contextlib
import copy
import importlib.util
import io
import math
import random
import time

import numpy as np

from airec_jax.stats import mean_se

DISCOUNT = 0.95
MAX_STEPS = 100
MAX_DEPTH = 89                     # floor(log 0.01 / log 0.95), our depth cap
TIGER_EXPLORATION = 110.0          # our UCB constant = reward range
ROCKSAMPLE_EXPLORATION = 20.0
TIGER_NOISE = 0.15                 # our listen accuracy 0.85
ROCKSAMPLE_N, ROCKSAMPLE_K = 7, 8

MISMATCH_NOTES = {
    "common": [
        "pomdp_py rollouts never stop at a terminal state: they always run to depth 89 "
        "(after a terminal state only zero rewards follow, so values agree but each "
        "pomdp_py simulation does more model steps than ours, which stop at termination).",
        "Tree reuse: pomdp_py keeps the subtree root->a->o after each real step (Silver & "
        "Veness), so its next search adds N simulations to the statistics already there; "
        "ours discards the tree (docs/models.md#search-and-statistics), so each search "
        "has exactly N. --peer-tree-reuse off makes pomdp_py start every search on a "
        "fresh tree too.",
        "Child belief nodes: pomdp_py creates one on the first visit of (a, o) (Silver & "
        "Veness); ours by default only from the second visit of the action (expand_after=1, "
        "the team's model).",
        "Belief: pomdp_py keeps the particles that reached root->a->o during search and "
        "tops up to N by duplicating random ones (no transform); ours (belief_update='tree') "
        "adds N/16 domain local-move transforms. If pomdp_py's tree never saw the real "
        "observation it raises 'Particle deprivation'; this harness then falls back to a "
        "rejection filter from the previous belief (counted as 'deprivations').",
        "UCB ties: pomdp_py takes the first maximum in dict order, ours breaks ties at "
        "random. Both use Q + c sqrt(ln(N+1)/n) with unvisited actions first and pick the "
        "final action by the highest Q.",
        "Throughput: ours runs all episodes of a cell batched in one compiled JAX program "
        "(multi-threaded XLA, compile time excluded); pomdp_py runs one episode at a time, "
        "one simulation at a time, single-threaded Cython/Python.",
    ],
    "tiger": [
        "pomdp_py's shipped Tiger resets the tiger after an open (continuing problem, "
        "random observation after an open); ours terminates. The harness stops each "
        "pomdp_py episode at the first open, but its planner still plans for the "
        "continuing game (rollouts keep opening doors for -45 on average per open until "
        "depth 89), unless --peer-tiger terminal is used (the shipped classes with an "
        "absorbing terminal state after an open, zero reward there).",
    ],
    "rocksample": [
        "pomdp_py's shipped RockSample allows 'sample' on an empty cell (reward 0, no-op); "
        "ours masks it as illegal. The harness masks it too (a subclass of the shipped "
        "RSPolicyModel drops Sample off a rock), so tree and rollouts use our legal set. "
        "That subclass also caches the sorted legal list per position (the shipped one "
        "rebuilds Python sets on every call), so the peer's rollout policy is slightly "
        "cheaper than the shipped one.",
        "pomdp_py's north is y-1 (ours y+1): a relabelling of the two vertical moves with "
        "the same rock coordinates, so the problem is the same up to action names.",
        "pomdp_py's shipped init_particles_belief hard-codes 200 particles and "
        "generate_instance draws a random layout; the harness builds the fixed RockSample(7,8) "
        "layout with start (0, 3) and N = sims uniform particles itself.",
    ],
}


def have_pomdp_py() -> bool:
    return importlib.util.find_spec("pomdp_py") is not None


def pomdp_py_version() -> str:
    try:
        from importlib.metadata import version
        return version("pomdp-py")
    except Exception:  # noqa: BLE001
        return "unknown"


def rocksample_layout():
    """(start, rocks) of our RockSample(7, 8), from domains/rocksample.py (imported here:
    it brings jax, which this module otherwise does without)."""
    from domains.rocksample import LAYOUTS
    return LAYOUTS[(ROCKSAMPLE_N, ROCKSAMPLE_K)]


# ---- problem builders ---------------------------------------------------------------------
def _tiger_models(variant: str):
    """(TransitionModel, ObservationModel, RewardModel, PolicyModel, State cls, init states)."""
    from pomdp_py.problems.tiger import tiger_problem as tp

    class SortedPolicyModel(tp.PolicyModel):
        """The shipped uniform policy; its action list comes from a set of strings, whose
        order changes with PYTHONHASHSEED, so fix it (same cost, reproducible seeds)."""
        ACTIONS = sorted(tp.PolicyModel.ACTIONS, key=lambda a: a.name)

        def get_all_actions(self, state=None, history=None):
            return SortedPolicyModel.ACTIONS

    class SortedTransition(tp.TransitionModel):
        """The shipped reset-after-open transition with a fixed state order (see above)."""

        def get_all_states(self):
            return [tp.TigerState("tiger-left"), tp.TigerState("tiger-right")]

    if variant == "shipped":
        return (SortedTransition(), tp.ObservationModel(TIGER_NOISE), tp.RewardModel(),
                SortedPolicyModel(), tp.TigerState)
    if variant != "terminal":
        raise ValueError(f"peer tiger variant must be 'shipped' or 'terminal', got {variant!r}")

    class TerminalTigerState(tp.TigerState):
        @property
        def terminal(self):
            return self.name == "terminal"

    class TerminalTransition(tp.TransitionModel):
        def sample(self, state, action):
            if state.name == "terminal" or action.name.startswith("open"):
                return TerminalTigerState("terminal")
            return TerminalTigerState(state.name)

    class TerminalObservation(tp.ObservationModel):
        def sample(self, next_state, action):
            if next_state.name == "terminal":
                return tp.TigerObservation("tiger-left")     # ours: observation 0
            return super().sample(next_state, action)

    class TerminalReward(tp.RewardModel):
        def sample(self, state, action, next_state):
            return 0 if state.name == "terminal" else self._reward_func(state, action)

    return (TerminalTransition(), TerminalObservation(TIGER_NOISE), TerminalReward(),
            SortedPolicyModel(), TerminalTigerState)


def make_tiger(num_particles: int, true_side: str, variant: str = "shipped"):
    """(agent, env, is_done(action, env_state)) for one pomdp_py Tiger episode."""
    import pomdp_py

    T, O, R, policy, State = _tiger_models(variant)
    init = pomdp_py.Particles([State(random.choice(("tiger-left", "tiger-right")))
                               for _ in range(num_particles)])
    agent = pomdp_py.Agent(init, policy, T, O, R)
    env = pomdp_py.Environment(State(true_side), copy.deepcopy(T), copy.deepcopy(R))
    return agent, env, (lambda action, state: action.name.startswith("open"))


def make_rocksample(num_particles: int, rocktypes):
    """(agent, env, is_done) for one pomdp_py RockSample(7, 8) episode, our fixed layout."""
    import pomdp_py
    from pomdp_py.problems.rocksample import rocksample_problem as rp

    n, k = ROCKSAMPLE_N, ROCKSAMPLE_K
    start, rocks = rocksample_layout()
    rock_locs = {pos: i for i, pos in enumerate(rocks)}

    class LegalRSPolicyModel(rp.RSPolicyModel):
        """The shipped policy model minus 'sample' off a rock (our legal-action mask).

        The shipped lists come from sets (order depends on PYTHONHASHSEED); they are
        sorted by name and cached per position, for reproducible seeds."""

        def __init__(self, n, k):
            super().__init__(n, k)
            self._cache = {}

        def get_all_actions(self, **kwargs):
            state = kwargs.get("state", None)
            key = None if state is None else (tuple(state.position), bool(state.terminal))
            actions = self._cache.get(key)
            if actions is None:
                actions = super().get_all_actions(**kwargs)
                if state is not None and tuple(state.position) not in rock_locs:
                    actions = [a for a in actions if not isinstance(a, rp.SampleAction)]
                actions = sorted(actions, key=lambda a: a.name)
                self._cache[key] = actions
            return actions

        def sample(self, state, **kwargs):
            return random.choice(self.get_all_actions(state=state))

        def rollout(self, state, history=None):
            return random.choice(self.get_all_actions(state=state))

    def in_exit_area(pos):
        return pos[0] == n

    particles = [rp.State(start, tuple(rp.RockType.random() for _ in range(k)), False)
                 for _ in range(num_particles)]
    agent = pomdp_py.Agent(
        pomdp_py.Particles(particles), LegalRSPolicyModel(n, k),
        rp.RSTransitionModel(n, rock_locs, in_exit_area),
        rp.RSObservationModel(rock_locs, half_efficiency_dist=20),
        rp.RSRewardModel(rock_locs, in_exit_area))
    env = pomdp_py.Environment(
        rp.State(start, tuple(rocktypes), False),
        rp.RSTransitionModel(n, rock_locs, in_exit_area),
        rp.RSRewardModel(rock_locs, in_exit_area))
    return agent, env, (lambda action, state: bool(state.terminal))


# ---- episode loop ---------------------------------------------------------------------------
def _rejection_fallback(agent, action, obs, num_particles, attempts_per_particle=20):
    """A new belief when pomdp_py's tree never saw the real observation (deprivation)."""
    import pomdp_py

    old = agent.belief
    T, O = agent.transition_model, agent.observation_model
    kept = []
    for _ in range(attempts_per_particle * num_particles):
        s2 = T.sample(old.random(), action)
        if O.sample(s2, action) == obs:
            kept.append(s2)
            if len(kept) >= num_particles:
                break
    if not kept:
        return False
    agent.set_belief(pomdp_py.Particles(kept))
    agent.tree = None
    return True


def play_episode(agent, env, is_done, sims: int, exploration: float,
                 max_steps: int = MAX_STEPS, max_depth: int = MAX_DEPTH,
                 discount: float = DISCOUNT, tree_reuse: bool = True):
    """One episode with pomdp_py.POMCP; returns a per-episode dict. ``tree_reuse=False``
    drops pomdp_py's subtree after each belief update, as ours does."""
    import pomdp_py

    planner = pomdp_py.POMCP(
        max_depth=max_depth, discount_factor=discount, num_sims=sims,
        exploration_const=exploration, num_visits_init=0, value_init=0,
        rollout_policy=agent.policy_model, show_progress=False)
    num_particles = len(agent.init_belief.particles)
    ret, undisc, g = 0.0, 0.0, 1.0
    plan_s, total_sims, steps, deprivations, belief_empty = 0.0, 0, 0, 0, False
    for _ in range(max_steps):
        t0 = time.perf_counter()
        action = planner.plan(agent)
        plan_s += time.perf_counter() - t0
        total_sims += planner.last_num_sims
        reward = env.state_transition(action, execute=True)
        obs = env.provide_observation(agent.observation_model, action)
        ret += g * reward
        undisc += reward
        g *= discount
        steps += 1
        if is_done(action, env.state):
            break
        agent.update_history(action, obs)
        try:
            with contextlib.redirect_stdout(io.StringIO()):   # its reinvigoration prints
                planner.update(agent, action, obs)
            if not tree_reuse:
                agent.tree = None          # the belief is updated; the next search is fresh
        except ValueError as e:                       # "Particle deprivation."
            if "deprivation" not in str(e).lower():
                raise
            deprivations += 1
            if not _rejection_fallback(agent, action, obs, num_particles):
                belief_empty = True
                break
    return {"discounted_return": ret, "undiscounted_return": undisc, "steps": steps,
            "planning_seconds": plan_s, "simulations": total_sims,
            "deprivations": deprivations, "belief_empty": belief_empty}


def _summarise(domain, setting, sims, episodes, seed, rows, extra):
    disc = [r["discounted_return"] for r in rows]
    d_mean, d_se = mean_se(disc)
    u_mean, u_se = mean_se([r["undiscounted_return"] for r in rows])
    plan_s = sum(r["planning_seconds"] for r in rows)
    total = sum(r["simulations"] for r in rows)
    out = {
        "domain": domain, "setting": setting, "planner": "pomdp_py.POMCP", "sims": sims,
        "episodes": episodes, "seed": seed,
        "discounted_return_mean": d_mean, "discounted_return_se": d_se,
        "undiscounted_return_mean": u_mean, "undiscounted_return_se": u_se,
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "episode_returns": disc, "episode_steps": [r["steps"] for r in rows],
        "total_simulations": total, "planning_seconds": plan_s,
        "sims_per_second": total / plan_s if plan_s > 0 else float("nan"),
        "deprivations": sum(r["deprivations"] for r in rows),
        "belief_empty_episodes": sum(bool(r["belief_empty"]) for r in rows),
        "pomdp_py_version": pomdp_py_version(),
        "config": {"max_depth": MAX_DEPTH, "discount": DISCOUNT, "num_sims": sims,
                   "num_particles": sims, "num_visits_init": 0, "value_init": 0,
                   "max_steps": MAX_STEPS, **extra},
    }
    return out


def run_peer_tiger(sims: int, episodes: int, seed: int = 0, variant: str = "shipped",
                   progress=None, tree_reuse: bool = True) -> dict:
    """pomdp_py POMCP on Tiger; episodes stop at the first open (ours terminate there)."""
    rows, t0 = [], time.perf_counter()
    for ep in range(episodes):
        random.seed(1_000_003 * seed + ep)
        side = random.choice(("tiger-left", "tiger-right"))
        agent, env, done = make_tiger(sims, side, variant)
        rows.append(play_episode(agent, env, done, sims, TIGER_EXPLORATION,
                                 tree_reuse=tree_reuse))
        if progress:
            progress(f"  pomdp_py tiger episode {ep + 1}/{episodes}: "
                     f"return {rows[-1]['discounted_return']:.2f}, {rows[-1]['steps']} steps")
    out = _summarise("tiger", "default", sims, episodes, seed, rows,
                     {"exploration": TIGER_EXPLORATION, "listen_noise": TIGER_NOISE,
                      "tiger_variant": variant, "tree_reuse": tree_reuse})
    out["wall_seconds"] = time.perf_counter() - t0
    return out


def run_peer_rocksample(sims: int, episodes: int, seed: int = 0, progress=None,
                        tree_reuse: bool = True) -> dict:
    """pomdp_py POMCP on RockSample(7, 8) with our layout; episodes end on exit or 100 steps."""
    from pomdp_py.problems.rocksample import rocksample_problem as rp

    rows, t0 = [], time.perf_counter()
    for ep in range(episodes):
        random.seed(1_000_003 * seed + ep)
        rocktypes = tuple(rp.RockType.random() for _ in range(ROCKSAMPLE_K))
        agent, env, done = make_rocksample(sims, rocktypes)
        rows.append(play_episode(agent, env, done, sims, ROCKSAMPLE_EXPLORATION,
                                 tree_reuse=tree_reuse))
        if progress:
            progress(f"  pomdp_py rocksample episode {ep + 1}/{episodes}: "
                     f"return {rows[-1]['discounted_return']:.2f}, {rows[-1]['steps']} steps, "
                     f"{rows[-1]['simulations'] / max(rows[-1]['planning_seconds'], 1e-9):.0f} "
                     f"sims/s")
    out = _summarise("rocksample", "7x8", sims, episodes, seed, rows,
                     {"exploration": ROCKSAMPLE_EXPLORATION, "half_efficiency_dist": 20,
                      "layout": dict(zip(("start", "rocks"), rocksample_layout())),
                      "tree_reuse": tree_reuse})
    out["wall_seconds"] = time.perf_counter() - t0
    return out


def ratio(ours: float, peer: float) -> float:
    return ours / peer if peer and math.isfinite(peer) and peer > 0 else float("nan")
