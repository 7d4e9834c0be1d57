"""Waiting parts: a chunk that finishes before an earlier chunk of its cell.

A cell file always holds episodes 0..have-1 (:mod:`airec_jax.experiments.sweep_chunks`), so a
chunk can merge only when it starts at ``have``. An executor that plays several chunks of
one cell at once (``--executor ray`` on more cores than the sweep has cells: see
:func:`plan_round`) can return chunk ``have+K..`` before chunk ``have..``. That chunk
*waits*: it is written at once to ``OUT/cells/NAME.json.part-A-B`` (episodes A..B-1; not
a ``*.json`` name, so plots and ``summary.csv`` never read it) and merged, and its file
removed, as soon as the chunks before it are. A sweep killed meanwhile loses none of it:
the next run of the same command finds the part files (:func:`load_waiting`), plays only
the episodes no file holds, and merges the parts in order. A part file records the hash of
the whole cell it belongs to (every identity field but ``episodes``), so a part made for
another request (another seed, options, budget) is never merged: it is left where it is
and named in the log.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime
import glob
import json
import os
import re
from typing import Callable

from airec_jax.experiments.sweep_cells import Cell, _hash, cell_path
from airec_jax.io import write_json_atomic

_PART = re.compile(r"\.part-(\d+)-(\d+)$")


def cell_key(cell: Cell) -> str:
    """The hash of ``cell``'s identity without its episode count: the chunks of one cell
    asked for with 100 or 200 episodes are the same episodes."""
    ident = dict(cell.identity())
    ident.pop("episodes")
    return _hash(ident)


def part_path(out: str, cell: Cell, first: int, end: int) -> str:
    return f"{cell_path(out, cell)}.part-{first}-{end}"


def write_waiting(out: str, cell: Cell, first: int, end: int, summary: dict) -> dict:
    """Write one waiting part (atomically); its summary, stamped with the time it was
    played (``finished_at``, which the merged record's ``parts`` keep)."""
    part = dict(summary, finished_at=datetime.datetime.now().astimezone().isoformat(
        timespec="seconds"))
    write_json_atomic(part_path(out, cell, first, end),
                      {"part_of": cell_key(cell), "first_episode": first, "episodes": end,
                       "summary": part})
    return part


def remove_waiting(out: str, cell: Cell, first: int, end: int) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(part_path(out, cell, first, end))


def load_waiting(out: str, cell: Cell, have: int, log: Callable = print,
                 tidy: bool = True) -> dict:
    """{first episode: (end, summary)} of ``cell``'s part files that can still merge:
    made for this cell, inside have..cell.episodes-1 and not overlapping each other.
    A part that ``have`` already covers (its cell file was written, then the sweep
    stopped before the part file was removed) is removed (unless not ``tidy``: a dry
    run changes nothing); any other is left on disk and named in ``log``."""
    found = {}
    for path in sorted(glob.glob(glob.escape(cell_path(out, cell)) + ".part-*")):
        m = _PART.search(path)
        if not m:
            continue
        first, end = int(m.group(1)), int(m.group(2))
        name = os.path.basename(path)
        try:
            with open(path) as f:
                part = json.load(f)
            ok = (part["part_of"] == cell_key(cell) and part["first_episode"] == first
                  and part["episodes"] == end and part["summary"]["first_episode"] == first
                  and part["summary"]["episodes"] == end - first)
        except (OSError, ValueError, KeyError, TypeError):
            log(f"ignore {name}: not a readable part file; it is left as it is")
            continue
        if not ok:
            log(f"ignore {name}: made for another request of {cell.name}; it is left as "
                f"it is")
        elif end <= have:
            if tidy:                    # merged already
                os.unlink(path)
        elif first < have or end > cell.episodes or \
                any(first < e and f < end for f, (e, _) in found.items()):
            log(f"ignore {name}: episodes {first}..{end - 1} do not fit the "
                f"{cell.episodes} asked for after the {have} finished; it is left as it is")
        else:
            found[first] = (end, part["summary"])
    return found


def describe(waiting: dict) -> str:
    """'waiting parts hold episodes 2..3, 6..7' ('' for none)."""
    if not waiting:
        return ""
    return "waiting parts hold episodes " + ", ".join(
        f"{a}..{e - 1}" for a, (e, _) in sorted(waiting.items()))


def next_chunks(cell: Cell, have: int, waiting: dict, k: int, n: int) -> list:
    """Up to ``n`` consecutive chunks of at most ``k`` episodes of ``cell`` (Cells with
    ``first_episode`` .. ``episodes``), from episode ``have`` on, skipping the episodes
    that waiting parts hold: a chunk stops where a waiting part starts."""
    chunks, start = [], have
    starts = sorted(waiting)
    while len(chunks) < n:
        while start in waiting:
            start = waiting[start][0]
        if start >= cell.episodes:
            break
        stop = min([start + k, cell.episodes] + [s for s in starts if s > start])
        chunks.append(dataclasses.replace(cell, episodes=stop, first_episode=start))
        start = stop
    return chunks


def plan_round(groups: list, sizes: list, slots: int) -> list:
    """The chunks of one round: every live run its next chunk (``sizes[i]`` episodes for
    ``groups[i]``, the runs played as one batch), then, while the executor has ``slots``
    to spare, further chunks of the runs that have episodes left, one run at a time in
    order. A run being replayed against a schema-1 file (``check``) takes one chunk a
    round: its episodes are compared in order."""
    per_run = []
    for g, k in zip(groups, sizes):
        for r in g:
            if r.live:
                more = 1 if r.check is not None else slots
                per_run.append((r, next_chunks(r.cell, r.have, r.waiting, k, more)))
    taken = [min(1, len(c)) for _, c in per_run]
    spare = slots - sum(taken)
    while spare > 0:
        grown = False
        for i, (_, c) in enumerate(per_run):
            if spare > 0 and taken[i] < len(c):
                taken[i] += 1
                spare -= 1
                grown = True
        if not grown:
            break
    return [ch for (_, c), t in zip(per_run, taken) for ch in c[:t]]
