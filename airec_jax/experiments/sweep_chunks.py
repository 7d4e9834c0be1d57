"""Chunks: how a sweep cuts a long cell so that a stop loses minutes, not the cell.

A cell's pending episodes play in *chunks* of K episodes per cell (cells that play as
one batch take one chunk each per batch). Each finished chunk is merged into the cell's
file at once (:func:`airec_jax.experiments.sweep_cells.merge_parts`), so the file always holds a
finished cell of episodes 0..have-1 and the next run of the same command goes on from
there; episode i depends only on (seed, i), so the merged cell equals one uninterrupted
run in every per-episode list and statistic.

K is ``chunk_episodes`` when given (``airec sweep --chunk-episodes K``, or the config's
``chunk_episodes``); otherwise it is sized so that one batch is at most about
:data:`CHUNK_SECONDS` of run time, from the best estimate of the seconds per episode at
hand (:class:`Estimator`): what this sweep measured for the cell, else the cell file's
own parts, else the nearest budget of a finished cell of the same domain and planner in
the folder (scaled by the budget), else a conservative guess from the domain's
``max_steps`` and the budget. K is sized for the largest budget of the cell's capacity
bucket (:mod:`airec_jax.search.capacity`; the cell's own with the default buckets) and
rounded down to a power of two, so the budgets of one bucket play chunks of one shape and
share one executable, and a long cell plays through few distinct batch shapes (each
compiles once, then comes from the persistent compilation cache).

:class:`CellRun` is one cell's state in a running sweep: its finished episodes, its
record and, while a schema-1 file is replayed to gain per-episode intention metrics,
that old record, against which every replayed episode is checked.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

from airec_jax.experiments.sweep_cells import SCHEMA1_ARRAYS, Cell, seconds_per_episode
from airec_jax.experiments.sweep_parts import next_chunks

CHUNK_SECONDS = 600.0          # about 10 minutes of run time per batch by default
# Before anything is measured: seconds per simulation of one real step. Maintenance
# takes 1-25 us per simulation on one core (POMCP .. RAGE) and Assembly more; this
# errs towards smaller chunks, which only costs an extra batch shape.
GUESS_SECONDS_PER_SIMULATION = 2e-5


def floor_pow2(x: float) -> int:
    """The largest power of two <= x (1 for x < 2)."""
    k = 1
    while k * 2 <= x:
        k *= 2
    return k


@dataclasses.dataclass
class CellRun:
    """A cell in a running sweep: ``cell`` is the whole request (``episodes`` wanted),
    ``have`` the episodes its file holds (``rec``, None when 0). ``check``: a schema-1
    record being replayed (upgrade), compared episode by episode."""
    cell: Cell
    have: int = 0
    rec: Optional[dict] = None
    check: Optional[dict] = None
    measured: Optional[float] = None      # seconds per episode measured in this sweep
    failed: bool = False
    problem: Optional[str] = None         # why a replay stopped (a differing episode)
    # chunks played but not yet merged, {first episode: (end, summary)}: an earlier
    # chunk of the cell is still out (airec_jax.experiments.sweep_parts)
    waiting: dict = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.cell.name

    @property
    def left(self) -> int:
        return self.cell.episodes - self.have

    @property
    def to_play(self) -> int:
        """The episodes left that no waiting part holds."""
        return self.left - sum(end - first for first, (end, _) in self.waiting.items())

    @property
    def live(self) -> bool:
        return self.left > 0 and not self.failed

    def next_chunk(self, k: int) -> Cell:
        """The part of episodes have .. have + min(k, left) - 1 (a Cell whose identity is
        the cell's once that chunk is merged); it stops where a waiting part starts."""
        return next_chunks(self.cell, self.have, self.waiting, k, 1)[0]

    def replay_mismatch(self, merged: dict) -> Optional[str]:
        """Where the merged record's episodes differ from the schema-1 record being
        replayed (None: equal wherever both have the episode)."""
        if self.check is None:
            return None
        n = min(merged["episodes"], int(self.check["episodes"]))
        for k in SCHEMA1_ARRAYS:
            for i in range(n):
                if merged[k][i] != self.check[k][i]:
                    return (f"episode {i}: {k} {merged[k][i]!r}, the schema-1 file has "
                            f"{self.check[k][i]!r}")
        return None


class Estimator:
    """Seconds per episode of a cell, from the best source at hand (see the module
    docstring); ``add`` feeds it every record written during the sweep."""

    def __init__(self, records=()):
        self.rates = {}                   # (domain, planner) -> {sims: seconds/episode}
        for r in records:
            self.add(r)

    def add(self, rec: dict) -> None:
        s = seconds_per_episode(rec)
        if s is not None and isinstance(rec.get("sims"), int) and rec["sims"] > 0:
            self.rates.setdefault((rec.get("domain"), rec.get("planner")), {})[
                rec["sims"]] = s

    def seconds(self, run: CellRun) -> tuple:
        """(seconds per episode, where the figure comes from)."""
        if run.measured:
            return run.measured, "measured"
        for rec in (run.rec, run.check):
            s = seconds_per_episode(rec) if rec else None
            if s:
                return s, "the cell file"
        c = run.cell
        near = self.rates.get((c.domain, c.planner))
        if near:
            sims = min(near, key=lambda s: abs(s - c.sims))
            return near[sims] * c.sims / sims, f"{c.domain} {c.planner} at {sims} sims"
        return _max_steps(c) * c.sims * GUESS_SECONDS_PER_SIMULATION, "a guess"

    def chunk_episodes(self, runs, explicit: Optional[int] = None) -> int:
        """K for one batch of ``runs`` (the cells played together)."""
        if explicit is not None:
            return int(explicit)
        per_batch_episode = sum(self.seconds(r)[0] * _bucket_scale(r.cell) for r in runs)
        return floor_pow2(CHUNK_SECONDS / per_batch_episode) if per_batch_episode > 0 \
            else max(r.to_play for r in runs)

    def remaining(self, runs) -> float:
        """Run seconds left for ``runs`` (their episodes still to play)."""
        return sum(r.to_play * self.seconds(r)[0] for r in runs if r.live)


class CompileClock:
    """The compilation still ahead of a sweep, for its ETA. Each batch of cells (an
    executor group: ``groups``, lists of :class:`CellRun`) compiles its program when its
    first chunk plays, unless a cache holds it (then its compile is short). What is left
    is the mean compile seconds of the groups started so far times the live groups not yet
    started; before any group has played it is unknown (None), and the ETA says how many
    compilations are still to come. On a CPU a compilation takes seconds to a minute,
    which in a short sweep (the quickstart's smoke preset) is most of the wall time.

    A lower bound, added up as if one batch ran after another (as run time is): a group
    compiles again for a chunk of another size (the first, guessed, chunk, then the
    measured size, then a smaller last one), and a parallel executor compiles several
    groups at once."""

    def __init__(self, groups):
        self.groups = [list(g) for g in groups]
        self.group_of = {r.name: i for i, g in enumerate(self.groups) for r in g}
        self.started, self.seconds = set(), []

    def add(self, name: str, compile_seconds) -> None:
        """A chunk of run ``name`` played, its batch compiling for ``compile_seconds``."""
        i = self.group_of.get(name)
        if i is not None and i not in self.started:
            self.started.add(i)
            if compile_seconds is not None:      # unknown: no figure to average
                self.seconds.append(float(compile_seconds))

    def waiting(self) -> int:
        """Live groups that have not played a chunk yet (each still to compile)."""
        return sum(1 for i, g in enumerate(self.groups)
                   if i not in self.started and any(r.live for r in g))

    def remaining(self) -> Optional[float]:
        """Compile seconds still ahead (0.0: none), None while nothing was measured."""
        n = self.waiting()
        if n == 0:
            return 0.0
        return n * sum(self.seconds) / len(self.seconds) if self.seconds else None


def _bucket_scale(cell: Cell) -> float:
    """The largest budget of the cell's capacity bucket over its own (1.0 with the
    default factor-2 buckets and a power-of-two budget): the chunk is sized as if the cell
    cost what the bucket's top budget costs, so every budget of one bucket gets the same K
    and plays on one executable."""
    from airec_jax.search import capacity
    dom = _domain(cell)
    if dom is None or not isinstance(cell.sims, int) or cell.sims <= 0:
        return 1.0
    return capacity.sims_capacity(dom, cell.sims) / cell.sims


def _max_steps(cell: Cell) -> int:
    dom = _domain(cell)
    return 100 if dom is None else int(dom.max_steps)      # None: only a guess


def _domain(cell: Cell):
    """The cell's domain instance, None if it cannot be resolved here (an unknown domain
    fails where the cell runs; these are estimates)."""
    try:
        from airec_jax.model import registry
        return registry.get(cell.domain, cell.setting).domain
    except Exception:  # noqa: BLE001 - only estimates depend on it
        return None
