"""Preflight: will a cell fit? Index limits and peak memory, checked before any work.

Every array of the streaming runner has a static size, so a cell's peak memory follows
from its sizes alone (no compile needed, so ``airec sweep --dry-run`` can check hundreds
of cells in a second). :func:`cell_bytes` adds up what one device holds at once:

* per lane: its tree (N + 1 nodes: visits, child visits and values, a hash table of at
  least 2(N + 1) slots, virtual visits when W > 1), its search's depth-1 records
  (N particles), its episode carry (belief of P + K particles, trace rows of T steps) and
  its W simulation lanes (paths of depth D);
* per real-step group (up to 4 trees at once): the gathered trees, their records and
  three belief-sized buffers;
* per episode of the device's share: its key, parameters and result row (T steps) on
  the device, and on the host the numpy copy and the summary's Python lists;
* the initial belief draw (P particles and keys);
* and a fixed allowance for the JAX runtime.

XLA's ``memory_analysis()`` of the compiled runner is the ground truth this is tested
against (``tests/play/test_preflight.py``: never below it, at most a small factor above).
:func:`check_cell` raises one :class:`ConfigError` line when a cell cannot run.
"""
from __future__ import annotations

import os

from airec_jax.search.capacity import KEY_SPACE, max_simulations  # noqa: F401 - checked here
from airec_jax.config import ConfigError

GiB = 1 << 30
RUNTIME_BYTES = 400 << 20     # the JAX runtime and compiled code, measured ~300 MB
MARGIN = 1.25                 # loop-carry copies and XLA temporaries beyond the carry
HOST_BYTES_PER_EPISODE = 200  # summary lists (3 floats/ints per episode as Python objects)


def _hash_slots(capacity):
    return 1 << max(1, (2 * capacity - 1).bit_length())


def cell_bytes(domain, cfg, episodes: int, lanes: int, devices: int = 1,
               num_params: int = 4, traces: bool = False) -> dict:
    """Peak bytes of a cell, by part: {"device": per device, "host": for the whole cell,
    "total": what this machine must hold when the devices are its CPU cores}."""
    N, S, A, T = cfg.num_simulations, domain.state_size, domain.num_actions, domain.max_steps
    M, W, D = N + 1, cfg.parallel_sims, cfg.depth(domain.discount)
    P, C = cfg.particles, cfg.belief_capacity
    F = max(int(getattr(domain, "num_features", 0)), 1)
    E = len(getattr(domain, "entry_action", ())) or 1
    per_dev = -(-episodes // max(devices, 1))
    L = max(1, min(lanes, per_dev))
    G = min(L, 4)

    tree = M * 4 + M * A * 8 + 2 * _hash_slots(M) * 4 + 4
    if W > 1:
        tree += M * 4 + M * A * 4
    records = N * (4 + 4 + 4 * S + 1)
    V = len(getattr(domain, "intention_variables", ()))
    K = max((len(v[1]) for v in getattr(domain, "intention_variables", ())), default=0)
    # Per-step records (episode.StepRecords): actions, observations, rewards, activity,
    # belief size, reinvigorated; root visits and Q-values per action; the intention
    # posteriors and truths.
    step_rec = T * (24 + 8 * A + 4 * V * (K + 1) + 4 * V)
    carry = C * S * 4 + step_rec + 8 * E + F + 64
    sim_lane = 2 * S * 4 + 4 * D * 4 + 96
    group = G * (2 * tree + records + 2 * carry + 3 * C * S * 4)
    init = P * (S * 4 + 8)
    episode_rows = per_dev * (8 + 4 * num_params + step_rec + 24) * 2   # inputs + results
    device = int(MARGIN * (L * (tree + records + carry + W * sim_lane) + group + init)
                 + episode_rows)
    host = episodes * (step_rec + 24 + HOST_BYTES_PER_EPISODE
                       + (T * (80 + 40 * A + 20 * V * (K + 2)) if traces else 0))
    return {"device": device, "host": host,
            "total": device * max(devices, 1) + host + RUNTIME_BYTES}


def available_bytes(platform: str | None = None) -> int | None:
    """Memory the cell may use: the GPU's limit on an accelerator, else the host's
    available memory (MemAvailable; None where it cannot be read)."""
    if platform not in (None, "cpu"):
        import jax
        stats = jax.local_devices()[0].memory_stats() or {}
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"])
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_cell(domain, cfg, episodes: int, lanes: int, devices: int = 1,
               platform: str = "cpu", num_params: int = 4, traces: bool = False,
               available: int | None = None, what: str = "this cell") -> dict:
    """Raise ConfigError (one line) if the cell breaks an index limit or cannot fit in
    memory; return its :func:`cell_bytes` otherwise."""
    cap = max_simulations(domain)
    if cfg.num_simulations > cap:
        raise ConfigError(
            f"sims must be at most {cap} for domain {domain.name!r} (child keys "
            f"(sims+1)*{domain.num_actions} actions*{domain.num_obs} observations must stay "
            f"below 2^31), got {cfg.num_simulations}")
    from airec_jax.search import capacity      # the arrays are those of the budget's bucket
    need = cell_bytes(domain, capacity.exec_config(domain, cfg), episodes, lanes, devices,
                      num_params, traces)
    have = available_bytes(platform) if available is None else available
    if platform == "cpu":
        used, where = need["total"], "this machine has"
    else:
        used, where = need["device"] + RUNTIME_BYTES, "the device has"
        if have is not None and need["host"] > (available_bytes("cpu") or need["host"]):
            have, used, where = available_bytes("cpu"), need["host"], "this machine has"
    if have is not None and used > have:
        raise ConfigError(
            f"{what} needs about {used / GiB:.1f} GiB, {where} {have / GiB:.1f} GiB "
            f"available; lower --sims, --episodes or --lanes")
    return need


def check_spec(spec, cfg, episodes: int, lanes=None, traces: bool = False,
               what: str = "this cell") -> dict:
    """:func:`check_cell` for a resolved cell (``runner.build``'s spec and config), with
    the devices, platform and default lanes this process would use."""
    import jax

    from airec_jax.play import stream
    platform = jax.default_backend()
    devices = max(1, min(jax.local_device_count(), episodes))
    per_dev = -(-episodes // devices)
    lanes = stream.default_lanes(per_dev, platform) if lanes is None else lanes
    num_params = len(spec.domain.make_params(**spec.params))
    return check_cell(spec.domain, cfg, episodes, lanes, devices, platform, num_params,
                      traces, what=what)
