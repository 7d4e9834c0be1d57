"""One POMCP / PGS / RAGE search from a particle belief (one episode; vmapped outside).

Per simulation: sample a particle, descend the tree with UCB (carrying only the O(depth)
path, reading the tree), roll out, then back up the whole path with one scatter-add and
insert at most one node with one scatter. The tree is the carry of a ``fori_loop`` with a
static trip count, so under ``vmap`` it is never ``select``-ed per iteration; only the
small descent and rollout carries live in data-dependent ``while_loop``s.

Conventions (DOMAINS.md C3/C4): a child belief node is created only if the action node had
been visited before this visit and the step was not terminal, and it is descended into at
once; depth cap D = floor(log 0.01 / log gamma); Q is the plain mean; the final action is
the argmax of the mean Q with random ties.
"""
from __future__ import annotations


import chex
import jax
import jax.numpy as jnp

from airec_jax import relevance, tree as tree_lib
from airec_jax.tree import EMPTY, ROOT


@chex.dataclass(frozen=True)
class SearchOutput:
    """Result of one search. N = simulations, S = state size, E = IRE entries.

    tree: the final Tree.
    d1_action, d1_obs: int32[N]  the depth-1 edge each simulation passed (if d1_valid).
    d1_state: int32[N, S]        the state on arrival at that depth-1 node.
    d1_valid: bool[N]            the simulation passed a depth-1 belief node, non-terminal.
    table: (float32[E], float32[E])  the IRE feature table after the search.
    """
    tree: tree_lib.Tree
    d1_action: chex.Array
    d1_obs: chex.Array
    d1_state: chex.Array
    d1_valid: chex.Array
    table: tuple


def step_keys(sim_key, depth):
    """(action key, environment key) of a simulation's step at ``depth``. Every search
    (the sequential reference and the lane engine, tree steps and rollouts) draws its
    keys here, which is what makes them bit-identical."""
    return jax.random.split(jax.random.fold_in(sim_key, depth))


def simulate_step(domain, cfg, knobs, params, key, state, action):
    """One simulated robot step with the planner's (possibly shaped) reward."""
    nxt, obs, reward, done = domain.step(key, state, action, params)
    if cfg.use_shaping:
        reward = reward + relevance.shaping_bonus(domain, cfg, knobs, params, state, action,
                                                  nxt)
    return nxt, obs, reward, done


def _descend(domain, cfg, knobs, params, tree, sim_key, state, depth_cap, g):
    """Walk down the tree from the root; returns the path and where the rollout starts."""
    A, O, S = domain.num_actions, domain.num_obs, domain.state_size
    D = depth_cap
    init = dict(
        node=jnp.int32(ROOT), state=state, depth=jnp.int32(0), stop=jnp.bool_(False),
        term=jnp.bool_(False),
        path_node=jnp.zeros((D,), jnp.int32), path_action=jnp.zeros((D,), jnp.int32),
        path_prefix=jnp.zeros((D,), jnp.float32), acc=jnp.float32(0.0),
        path_reward=jnp.zeros((D,), jnp.float32),
        create=jnp.bool_(False), slot=jnp.int32(0), key=jnp.int32(0),
        d1_state=jnp.zeros((S,), jnp.int32), d1_action=jnp.int32(0), d1_obs=jnp.int32(0),
        d1_valid=jnp.bool_(False),
    )

    def body(c):
        k_sel, k_env = step_keys(sim_key, c["depth"])
        node, s, depth = c["node"], c["state"], c["depth"]
        legal = domain.legal_actions(s, params)
        a = tree_lib.ucb_action(k_sel, tree, node, legal, knobs["exploration"])
        s2, z, r, term = simulate_step(domain, cfg, knobs, params, k_env, s, a)
        ekey = tree_lib.edge_key(node, a, z, A, O)
        child, slot = tree_lib.lookup(tree, ekey)
        create = (child == EMPTY) & (tree.child_visits[node, a] >= cfg.expand_after) & ~term & ~c["create"]
        nxt = jnp.where(child != EMPTY, child, jnp.where(create, tree.num_nodes, EMPTY))
        at_root = depth == 0
        d1 = at_root & (nxt != EMPTY) & ~term
        new_depth = depth + 1
        return dict(
            node=nxt, state=s2, depth=new_depth, term=term,
            stop=term | (nxt == EMPTY) | (new_depth >= D),
            path_node=c["path_node"].at[depth].set(node),
            path_action=c["path_action"].at[depth].set(a),
            path_prefix=c["path_prefix"].at[depth].set(c["acc"]), acc=c["acc"] + g[depth] * r,
            path_reward=c["path_reward"].at[depth].set(r),
            create=c["create"] | create,
            slot=jnp.where(create, slot, c["slot"]), key=jnp.where(create, ekey, c["key"]),
            d1_state=jnp.where(d1, s2, c["d1_state"]),
            d1_action=jnp.where(at_root, a, c["d1_action"]),
            d1_obs=jnp.where(at_root, z, c["d1_obs"]),
            d1_valid=c["d1_valid"] | d1,
        )

    return jax.lax.while_loop(lambda c: ~c["stop"], body, init)


def rollout(domain, cfg, knobs, params, sim_key, state, depth, depth_cap):
    """Discounted (shaped) return of the rollout policy from ``state`` at ``depth``: runs
    while depth < D and no terminal step occurred. float32[]."""
    gamma = domain.discount

    def cond(c):
        return (c[1] < depth_cap) & ~c[2]

    def body(c):
        s, d, _, ret, disc = c
        k_pol, k_env = step_keys(sim_key, d)
        a = relevance.rollout_action(domain, cfg, k_pol, s, params)
        s2, _, r, term = simulate_step(domain, cfg, knobs, params, k_env, s, a)
        return s2, d + 1, term, ret + disc * r, disc * gamma

    init = (state, depth, jnp.bool_(False), jnp.float32(0.0), jnp.float32(1.0))
    return jax.lax.while_loop(cond, body, init)[3]


def power_table(gamma, depth_cap):
    """float32[D + 1]: 1, gamma, gamma^2, ... (shared by both search implementations so
    their returns are bit-identical)."""
    steps = jnp.full((depth_cap,), gamma, jnp.float32)
    return jnp.cumprod(jnp.concatenate([jnp.ones((1,), jnp.float32), steps]))


def path_returns(prefix, acc, length, tail, g):
    """G_t = r_t + gamma G_{t+1} for t < length, G_length = tail, from the discounted
    prefix sums prefix_t = sum_{k<t} g_k r_k (acc = prefix_length) kept during the descent:
    G_t = (acc + g_length tail - prefix_t) / g_t. O(D) and elementwise. float32[D].

    The subtraction amplifies rounding by at most 1/g_D: the depth cap keeps
    gamma^D >= 0.01, so errors stay ~1e-5 of the return scale. For small discounts (IRE's
    gamma_f = 0.5) use :func:`discounted_suffix`."""
    D = prefix.shape[0]
    t = jnp.arange(D)
    total = acc + g[length] * tail
    return jnp.where(t < length, (total - prefix) / g[:D], 0.0)


def discounted_suffix(rewards, length, g):
    """F_t = sum_{t <= k < length} gamma^(k-t) r_k, computed stably (a reverse scan of the
    discounted rewards, no cancellation), for any gamma in (0, 1]. float32[D]."""
    D = rewards.shape[0]
    t = jnp.arange(D)
    w = jnp.where(t < length, rewards * g[:D], 0.0)
    suffix = jax.lax.associative_scan(jnp.add, w, reverse=True)
    return jnp.where(t < length, suffix / g[:D], 0.0)


def search(domain, cfg, knobs, params, key, belief, count, table):
    """Run cfg.num_simulations simulations from the particle belief.

    belief: int32[C, S] particles, the first ``count`` valid (count >= 1).
    table: IRE feature table (n, S), each float32[E] (updated only when cfg.use_ire).
    """
    N = cfg.num_simulations
    A, S = domain.num_actions, domain.state_size
    D = cfg.depth(domain.discount)
    capacity = N + 1
    tree_lib.check_key_space(capacity, A, domain.num_obs)
    entry_of = jnp.asarray(relevance.entry_of_action(domain)) if cfg.use_ire else None
    g = power_table(domain.discount, D)
    gf = power_table(knobs["gamma_f"], D)

    def one_sim(i, carry):
        tree, d1_action, d1_obs, d1_state, d1_valid, table = carry
        sim_key = jax.random.fold_in(key, i)
        k_part, k_sim = jax.random.split(sim_key)
        idx = jax.random.randint(k_part, (), 0, count)
        c = _descend(domain, cfg, knobs, params, tree, k_sim, belief[idx], D, g)
        tail = jnp.where(c["term"], 0.0,
                         rollout(domain, cfg, knobs, params, k_sim, c["state"], c["depth"], D))
        length = c["depth"]
        G = path_returns(c["path_prefix"], c["acc"], length, tail, g)
        valid = jnp.arange(D) < length
        rows = jnp.where(valid, c["path_node"], capacity)    # out of range -> dropped
        tree = tree.replace(
            node_visits=tree.node_visits.at[rows].add(1, mode="drop"),
            child_visits=tree.child_visits.at[rows, c["path_action"]].add(1, mode="drop"),
            child_value=tree.child_value.at[rows, c["path_action"]].add(G, mode="drop"),
        )
        tree = tree_lib.insert(tree, c["create"], c["slot"], c["key"])
        if cfg.use_ire:
            # F_t = r_t + gamma_f F_{t+1} over tree steps; rollouts contribute nothing;
            # a terminal tree step passes its reward up but updates no entry.
            F = discounted_suffix(c["path_reward"], length, gf)
            last = jnp.arange(D) == length - 1
            upd = valid & ~(last & c["term"])
            e = jnp.where(upd, entry_of[c["path_action"]], -1)
            e = jnp.where(e >= 0, e, table[0].shape[0])
            table = (table[0].at[e].add(1.0, mode="drop"), table[1].at[e].add(F, mode="drop"))
        d1_action = d1_action.at[i].set(c["d1_action"])
        d1_obs = d1_obs.at[i].set(c["d1_obs"])
        d1_state = d1_state.at[i].set(c["d1_state"])
        d1_valid = d1_valid.at[i].set(c["d1_valid"])
        return tree, d1_action, d1_obs, d1_state, d1_valid, table

    init = (tree_lib.empty_tree(capacity, A), jnp.zeros((N,), jnp.int32),
            jnp.zeros((N,), jnp.int32), jnp.zeros((N, S), jnp.int32),
            jnp.zeros((N,), bool), table)
    tree, d1a, d1o, d1s, d1v, table = jax.lax.fori_loop(0, N, one_sim, init)
    return SearchOutput(tree=tree, d1_action=d1a, d1_obs=d1o, d1_state=d1s, d1_valid=d1v,
                        table=table)


def final_action(domain, key, tree, legal):
    """argmax of the root's mean Q over ``legal`` (DOMAINS.md C4), random ties."""
    return tree_lib.argmax_random_ties(key, tree_lib.q_values(tree, ROOT), legal)
