"""Batches of episodes on the streaming runner (:mod:`airec_jax.play.stream`): episode keys,
one-call batches, ahead-of-time compiled batches, and sharding the episodes over devices.
"""
from __future__ import annotations

import functools
import threading

import jax
import jax.numpy as jnp

from airec_jax.play import stream
from airec_jax.search import capacity
from airec_jax.xla import xla_options
from airec_jax.play.episode import EpisodeResult


def episode_key(seed: int, index):
    """Episode ``index``'s key: its randomness depends on (seed, index) alone."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), index)


def batch_keys(seed: int, indices):
    """Episode keys for the given episode indices: key_i = fold_in(PRNGKey(seed), i)."""
    return jax.vmap(lambda i: episode_key(seed, i))(jnp.asarray(indices, jnp.uint32))


def run_batch(domain, cfg, keys, params, knobs, lanes=None, group=None) -> EpisodeResult:
    """Run len(keys) episodes on ``lanes`` streaming search lanes (default: a few
    episodes per lane, see :mod:`airec_jax.play.stream`). params: pytree with a leading [E] axis.
    Bit-identical to :func:`airec_jax.play.reference.run_batch_reference` for any lanes and
    group."""
    E = keys.shape[0]
    lanes = stream.default_lanes(E) if lanes is None else lanes
    group = stream.default_group(lanes) if group is None else group
    cfg, knobs = capacity.shared(domain, cfg, knobs)
    return stream.run_stream(domain, cfg, keys, params, knobs, lanes, group)


def run_batch_sharded(domain, cfg, keys, params, knobs, devices=None, lanes=None):
    """:func:`run_batch` with the episodes split over ``devices`` (default: all local
    devices): each device streams its own share of the episodes on ``lanes`` lanes
    (default: chosen from its share), with no cross-device traffic inside the loop.
    Results equal the single-device run, since each episode depends only on its own key."""
    return compile_batch(domain, cfg, keys, params, knobs, lanes=lanes, devices=devices)(
        keys, params, knobs)


class CompiledBatch:
    """An ahead-of-time compiled runner ``f(keys, params, knobs) -> EpisodeResult`` for
    one episode count and one simulation budget, on the executable of the budget's
    capacity bucket (:mod:`airec_jax.search.capacity`; ``budget``: the traced budget knobs it
    adds). With several devices the episodes are padded to a multiple of the device count
    (the padding episodes are played and dropped), then sharded."""

    def __init__(self, compiled, episodes, padded, devices, lanes, budget, reused=False):
        self._compiled, self.episodes, self.padded = compiled, episodes, padded
        self.devices, self.lanes, self.budget = devices, lanes, budget
        self.reused = reused          # the executable was already compiled in this process

    def __call__(self, keys, params, knobs):
        if keys.shape[0] != self.episodes:
            raise ValueError(f"compiled for {self.episodes} episodes, got {keys.shape[0]}")
        keys, params = _pad(keys, params, self.padded)
        res = self._compiled(keys, params, dict(knobs, **self.budget))
        if self.padded == self.episodes:
            return res
        return jax.tree.map(lambda x: x[:self.episodes], res)


def _pad(keys, params, padded):
    extra = padded - keys.shape[0]
    if extra == 0:
        return keys, params
    rep = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])
    return rep(keys), jax.tree.map(rep, params)


def compile_batch(domain, cfg, keys, params, knobs, lanes=None, devices=None):
    """Compile the streaming runner for len(keys) episodes, sharded over ``devices``
    (default: all local devices; one device when there is one or the batch is a single
    episode). ``lanes`` is per device. Returns a :class:`CompiledBatch`.

    Budgets that share a capacity bucket share one executable: it is compiled once per
    process (and found in the persistent compilation cache by later processes)."""
    from airec_jax.xla import cpu_rng
    cpu_rng.apply()
    devices = tuple(jax.local_devices() if devices is None else devices)
    E = keys.shape[0]
    n = max(1, min(len(devices), E))
    devices = devices[:n]
    padded = -(-E // n) * n
    per_dev = padded // n
    lanes = (stream.default_lanes(per_dev, devices[0].platform) if lanes is None
             else min(lanes, per_dev))
    group = stream.default_group(lanes, devices[0].platform)
    pk, pp = _pad(keys, params, padded)
    exec_cfg, exec_knobs = capacity.shared(domain, cfg, knobs)
    budget = {k: v for k, v in exec_knobs.items() if k not in knobs}
    avals = jax.tree.map(lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)),
                         (pk, pp, exec_knobs))
    sig = (domain, exec_cfg, devices, lanes, group, jax.tree.structure(avals),
           tuple((a.shape, a.dtype) for a in jax.tree.leaves(avals)))
    with _LOCK:
        exe = _EXECUTABLES.pop(sig, None)
        if exe is not None:
            _EXECUTABLES[sig] = exe                          # most recently used last
    reused = exe is not None
    if not reused:
        fn = _sharded_fn(domain, exec_cfg, devices, lanes, group) if n > 1 else xla_options.jit(
            lambda k, p, kn: stream.run_stream.__wrapped__(domain, exec_cfg, k, p, kn,
                                                          lanes, group))
        exe = fn.lower(*avals).compile()
        with _LOCK:
            while len(_EXECUTABLES) >= _KEEP:
                _EXECUTABLES.pop(next(iter(_EXECUTABLES)))  # the least recently used
            _EXECUTABLES[sig] = exe
    return CompiledBatch(exe, E, padded, devices, lanes, budget, reused)


# Compiled executables of this process by signature (domain, capacity config, devices,
# lanes, group, argument shapes): cells of one bucket compile once. A sweep cycles through
# a few of them; _KEEP bounds the memory they hold.
_EXECUTABLES: dict = {}
_KEEP = 8
_LOCK = threading.Lock()           # airec sweep --compile-only compiles in threads


@functools.lru_cache(maxsize=None)
def _sharded_fn(domain, cfg, devices, lanes, group):
    import numpy as np
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.asarray(devices), ("batch",))

    def local(keys, params, knobs):
        return stream.run_stream.__wrapped__(domain, cfg, keys, params, knobs, lanes, group)

    return xla_options.jit(jax.shard_map(local, mesh=mesh, in_specs=(P("batch"), P("batch"), P()),
                                 out_specs=P("batch"), check_vma=False))
