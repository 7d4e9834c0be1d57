"""Sweeps: running a grid of cells, each E seeded episodes, resumably.

This module owns execution: the lock on a results folder, which cells are finished and
which to run (:func:`plan_sweep`), the executor, the progress bar and ETA, writing each
finished cell's record and the provenance (:func:`run_sweep`, :func:`run_config`).
Configs are parsed and validated in :mod:`airec_jax.experiments.sweep_config`, cells and their files
live in :mod:`airec_jax.experiments.sweep_cells`; their public names are re-exported here, so
``sweep.X`` is the one entry point.

Every finished cell is written atomically to ``OUT/cells/<name>.json``; a restarted sweep
reuses a cell file only if it parses and its identity (``cell``, ``cell_hash``: domain,
setting, planner, sims, seed, particles, options, episodes) matches, so killed, truncated
and corrupt cells are redone (said in one line each). Finished results are never lost: a
cell asked for with more episodes than its file holds is extended (only the missing
episodes are played, then merged: see :func:`sweep_cells.merge_parts`); a cell whose file
was made for any other request (another seed, options, or fewer episodes) stops the sweep
before any work with one line naming the cells and fields (:class:`CellConflict`), unless
``force``: then each old file is kept aside as ``NAME.json.replaced-<time>`` and the cell
is redone. After each cell ``OUT/summary.csv`` is rebuilt from all cell files.

Long cells play in chunks (:mod:`airec_jax.experiments.sweep_chunks`): every round of the sweep gives
each unfinished cell its next K episodes, and each chunk is merged into the cell file as
soon as it is played, so a stop loses at most the chunks in flight and the same command
resumes after the last one. An executor with spare slots plays several chunks of a cell
at once; one that finishes before the chunks ahead of it waits on disk until they are
merged (:mod:`airec_jax.experiments.sweep_parts`). A schema-1 file (older cells, without per-episode intention
metrics) that must be extended is replayed from episode 0, each episode checked against
it, so the extended cell is exact in every field.

The executor is pluggable. The default, :class:`BatchedLocalExecutor`, plays cells that
differ only in setting, seed or episodes as one batch; ``run_sweep(cells, out,
executor=f)`` where ``f(cell)`` returns run_cell's summary dict runs one cell at a time
(:func:`local_executor`: ``airec sweep --no-batch-cells``); an executor object with an
``imap(cells)`` method that yields ``(cell, summary)`` pairs in any order (e.g. a process pool, or
:class:`airec_jax.experiments.ray_executor.RayExecutor` for ``--executor ray``) is used as is; it is
called once per round of chunks, inside its ``session()`` context when it has one.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime
import glob
import json
import os
import shlex
import sys
import time
from typing import Callable, Optional

from airec_jax.io import check_output_dir, write_json_atomic
from airec_jax.options import ConfigError
from airec_jax.experiments.sweep_cells import (CSV_COLUMNS, CSV_EXTRA_COLUMNS,  # noqa: F401
                                   EPISODE_ARRAYS, EPISODE_COLUMNS,
                                   SCHEMA_VERSION,
                                   Cell, cell_differences, cell_file_name, cell_path,
                                   check_cell_file,
                                   classify, collect, config_hash, describe_differences,
                                   merge_parts, order_cells, read_cell_file,
                                   read_summary_csv, schema_of, write_summary_csv)
from airec_jax.experiments.sweep_chunks import CellRun, CompileClock, Estimator
from airec_jax.experiments.sweep_parts import describe as describe_waiting
from airec_jax.experiments.sweep_parts import (load_waiting, plan_round, remove_waiting,
                                               write_waiting)
from airec_jax.experiments.sweep_config import (PROBLEM_KEYS, TOP_KEYS, cap_config,  # noqa: F401
                                    config_cells, load_config, parse_config, prepare,
                                    validate_cells)


def local_executor(cell: Cell) -> dict:
    """Run one cell in this process, in its own batch (``airec sweep --no-batch-cells``)."""
    from airec_jax.play.runner import run_cell
    return run_cell(**cell.run_kwargs())


def batch_groups(cells) -> list:
    """The cells grouped as :class:`BatchedLocalExecutor` plays them: equal
    :func:`airec_jax.play.runner.batch_signature`, in the order of each group's first cell (a
    cell whose signature cannot be built is a group of its own, to report its error)."""
    from airec_jax.play.runner import batch_signature
    groups: dict = {}
    for c in cells:
        try:
            sig = batch_signature(**c.run_kwargs())
        except Exception:  # noqa: BLE001 - run alone, where it reports its error
            sig = ("alone", c.name)
        groups.setdefault(sig, []).append(c)
    return list(groups.values())


class BatchedLocalExecutor:
    """The default executor: cells that differ only in setting, seed or episode range
    (equal :func:`airec_jax.play.runner.batch_signature`: domain, planner, budget, options)
    play as one batch in this process, each bit-identical to its own run
    (:func:`airec_jax.play.runner.evaluate_cells`); their files are written when the batch
    ends, so a kill mid-batch loses that batch's cells only. Groups run in the order of
    their first cell; a group that fails (or whose combined batch the preflight refuses)
    is retried cell by cell, so each cell reports its own error, and ``log`` (the
    sweep's, by default) says why the batch was given up."""

    def __init__(self, log: Optional[Callable[[str], None]] = None):
        self.log = log

    def imap(self, cells):
        for group in batch_groups(cells):
            yield from self._run(group)

    def _run(self, group):
        from airec_jax.play.runner import evaluate_cells
        if len(group) > 1:
            try:
                evals = evaluate_cells([c.run_kwargs() for c in group])
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001 - retried cell by cell below
                evals = None
                if self.log is not None:
                    why = " ".join(str(e).split()) or type(e).__name__
                    self.log(f"batch of {len(group)} cells ({group[0].name} ...) not played "
                             f"together ({why}); playing them one by one")
            if evals is not None:
                for c, ev in zip(group, evals):
                    yield c, ev.summary()
                return
        yield from _sequential(local_executor, group)


@contextlib.contextmanager
def _sweep_lock(out: str):
    """One sweep per results folder at a time (released by the OS even on SIGKILL)."""
    import fcntl
    os.makedirs(out, exist_ok=True)
    fd = os.open(os.path.join(out, ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError(f"another sweep is writing {out!r}; wait for it or use "
                              f"--out elsewhere") from None
        yield
    finally:
        os.close(fd)


def _remove_stale_temps(out: str) -> None:
    """Temporary files left by a write that was killed (safe: we hold the lock)."""
    for path in glob.glob(os.path.join(out, "cells", ".tmp-*")) + \
            glob.glob(os.path.join(out, ".tmp-*")):
        with contextlib.suppress(OSError):
            os.unlink(path)


def _provenance(out, command, config, cells):
    from airec_jax.play.runner import environment
    path = os.path.join(out, "provenance.json")
    previous = []
    with contextlib.suppress(Exception):
        with open(path) as f:
            old = json.load(f)
        previous = old.pop("previous_runs", [])
        previous.append(old)
    return path, {
        "command": command,
        "config": config,
        "config_hash": config_hash(config) if config is not None else None,
        "cells": [c.name for c in cells],
        **environment(),
        "python": sys.version.split()[0],
        "start_time": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "previous_runs": previous[-20:],
    }


def batch_note(rec) -> str:
    n = int(rec.get("batch_cells", 1))
    return f"batch of {n} cells: " if n > 1 else ""


def eta_text(est: Estimator, clock: CompileClock, runs, slots: int = 1) -> str:
    """The sweep's ETA: the run time left plus the compilation left, or, before any batch
    has compiled, the run time and the compilations still to come. ``slots``: chunks the
    executor plays at once; the run time is shared among them (at most one episode
    each)."""
    to_play = sum(r.to_play for r in runs if r.live)
    run = est.remaining(runs) / max(1, min(int(slots), to_play))
    compiling = clock.remaining()
    if compiling is None:
        n = clock.waiting()
        return f"{_fmt_seconds(run)} of run time + {n} compilation{'s' if n > 1 else ''}"
    return _fmt_seconds(run + compiling)


def _fmt_seconds(s):
    if s is None:
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class CellConflict(ConfigError):
    """Finished cells made for another request; nothing was run (one line)."""

    def __init__(self, out, conflicts):
        self.conflicts = conflicts          # [(cell, {field: (finished, requested)})]
        shown = "; ".join(f"{c.name} ({describe_differences(d)})" for c, d in conflicts[:4])
        more = f"; and {len(conflicts) - 4} more" if len(conflicts) > 4 else ""
        super().__init__(
            f"{len(conflicts)} finished cell(s) in {out} were made for a different "
            f"request: {shown}{more}; nothing was run: use a new --out, or --force to "
            f"redo them (the old files are kept as NAME.json.replaced-<time>)")


def replay_path(out: str, cell: Cell) -> str:
    """Where the replay of a schema-1 cell grows (see :func:`plan_sweep`); not a
    ``*.json`` name, so plots and summary.csv keep reading the schema-1 file meanwhile."""
    return cell_path(out, cell) + ".replay"


def _replay_record(out: str, cell: Cell) -> Optional[dict]:
    """The replay an earlier sweep left for ``cell`` (the same cell, fewer episodes;
    schema 2), or None."""
    rec, _ = read_cell_file(replay_path(out, cell))
    if rec is None or schema_of(rec) != 2:
        return None
    diff = cell_differences(rec, cell)
    return rec if set(diff) == {"episodes"} and rec["episodes"] < cell.episodes else None


def plan_sweep(cells: list, out: str, log: Callable = print, force: bool = False):
    """(done, runs, conflicts): the [(cell, record)] reused as they are, a
    :class:`~airec_jax.experiments.sweep_chunks.CellRun` for every cell with episodes to play, and
    the [(cell, differences)] of files made for another request. Raises
    :class:`CellConflict` for those unless ``force``. Logs what happens to each cell.

    A cell whose file holds fewer episodes than asked is extended from it. A file of
    schema 1 (made before cells kept per-episode intention metrics, terminal and
    belief-empty flags) cannot be merged exactly: its episodes are replayed from 0, each
    checked against it. The schema-1 file stays where it is meanwhile (plots and
    summary.csv read it), the replay grows in ``NAME.json.replay`` and replaces it once
    it holds all of its episodes (see :func:`run_sweep`); then the rest are played."""
    done, runs, conflicts = [], [], []
    for c in cells:
        status, rec, detail = classify(out, c)
        if status == "done":
            done.append((c, rec))
        elif status == "extend" and schema_of(rec) == 1:
            replay = _replay_record(out, c)
            have = replay["episodes"] if replay else 0
            runs.append(CellRun(c, have, replay, check=rec))
            log(f"upgrade {c.name}: its file of {detail} episodes keeps no per-episode "
                f"intention metrics (schema 1), so it cannot be extended exactly; "
                f"replaying episodes {have}..{detail - 1} (each checked against it)"
                f"{' after the ' + str(have) + ' replayed before' if have else ''}, then "
                f"{detail}..{c.episodes - 1}")
        elif status == "extend":
            runs.append(CellRun(c, detail, rec))
            log(f"extend {c.name}: {detail} episodes finished, playing "
                f"{detail}..{c.episodes - 1}")
        elif status == "differs":
            conflicts.append((c, detail))
            runs.append(CellRun(c))
        else:
            runs.append(CellRun(c))
            if status == "corrupt":
                log(f"redo {c.name}: cell file {detail}; will recompute it")
    if conflicts and not force:
        raise CellConflict(out, conflicts)
    if done:
        log(f"skip {len(done)} finished cell(s): " + ", ".join(c.name for c, _ in done))
    for c, d in conflicts:
        log(f"replace {c.name} (--force): {describe_differences(d)}")
    return done, runs, conflicts


def _set_aside(out: str, cells) -> None:
    """--force: keep each conflicting cell file as NAME.json.replaced-<time>."""
    stamp = datetime.datetime.now().strftime("%Y%m%dT%H%M%S")
    for c in cells:
        path = cell_path(out, c)
        os.replace(path, f"{path}.replaced-{stamp}")


def executor_groups(executor, runs) -> list:
    """The runs grouped as the executor plays them in one batch (a group takes one chunk
    size): :func:`batch_groups` for :class:`BatchedLocalExecutor`, else one run each."""
    if isinstance(executor, BatchedLocalExecutor):
        by_cell = {r.cell: r for r in runs}
        return [[by_cell[c] for c in g] for g in batch_groups([r.cell for r in runs])]
    return [[r] for r in runs]


def executor_slots(executor) -> int:
    """How many chunks the executor plays at once (its ``slots()``; 1 without one)."""
    slots = getattr(executor, "slots", None)
    return max(1, int(slots())) if callable(slots) else 1


def _session(executor):
    """The executor's own context for the whole sweep (Ray keeps one connection over
    every round of chunks), or a no-op."""
    session = getattr(executor, "session", None)
    return session() if callable(session) else contextlib.nullcontext()


def run_sweep(cells: list, out: str, executor=None, command: Optional[str] = None,
              config: Optional[dict] = None, progress: bool = True,
              log: Callable = print, force: bool = False,
              chunk_episodes: Optional[int] = None) -> dict:
    """Run every cell not already finished in ``out``; returns {cell name: record} of the
    finished cells.

    executor: ``f(cell) -> summary``, or an object with ``imap(cells)`` yielding
    ``(cell, summary)`` pairs as they finish (default :class:`BatchedLocalExecutor`).
    Cells play in chunks (:mod:`airec_jax.experiments.sweep_chunks`): every round gives each cell
    with episodes left its next chunk (a Cell with ``first_episode`` = the episodes its
    file holds), the executor plays the round, and each chunk is merged into its cell's
    file as it comes back. ``chunk_episodes``: episodes per cell per chunk (default: the
    config's ``chunk_episodes``, else sized from the measured time per episode).
    Cells that raise are reported and skipped; a :class:`SweepFailed` listing them is
    raised at the end. ``force``: replace cells made for another request (see the
    module docstring) instead of refusing.
    """
    from tqdm import tqdm

    cells = order_cells(cells)
    if chunk_episodes is None and config is not None:
        chunk_episodes = config.get("chunk_episodes")
    executor = BatchedLocalExecutor(log) if executor is None else executor
    command = shlex.join(sys.argv) if command is None else command
    chash = config_hash(config) if config is not None else None
    results, failed = {}, []
    check_output_dir(out)
    with _sweep_lock(out):
        os.makedirs(os.path.join(out, "cells"), exist_ok=True)
        _remove_stale_temps(out)
        done, runs, conflicts = plan_sweep(cells, out, log, force)
        for r in runs:
            if r.check is None:     # a schema-1 replay is compared in order: no parts
                r.waiting = load_waiting(out, r.cell, r.have, log)
            if r.waiting:
                log(f"resume {r.name}: {describe_waiting(r.waiting)}; they merge once "
                    f"the episodes before them are played")
        _set_aside(out, [c for c, _ in conflicts])
        for c, rec in done:
            results[c.name] = rec
        path, prov = _provenance(out, command, config, cells)
        write_json_atomic(path, prov)
        write_summary_csv(out)
        if not runs:
            log(f"all {len(cells)} cell(s) already finished in {out}")
            return results
        est = Estimator(collect(out))
        left = sum(r.to_play for r in runs)
        groups = executor_groups(executor, runs)
        clock = CompileClock(groups)
        log(f"running {len(runs)} of {len(cells)} cell(s) into {out}: {left} episodes "
            f"to play, ETA {eta_text(est, clock, runs)}"
            + (" (a compilation takes seconds to a minute on a CPU)"
               if clock.remaining() is None else ""))
        by_name = {r.name: r for r in runs}
        total = sum(c.episodes for c in cells)
        bar = tqdm(total=total, initial=total - left, unit="ep", disable=not progress,
                   dynamic_ncols=True, file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} episodes "
                              "[{elapsed}{postfix}]")
        t_start, played, slots = time.perf_counter(), 0, 1

        def merge(r, chunk, summary) -> bool:
            """Merge one chunk that starts at r.have; False when the cell failed."""
            try:
                rec = _finish_chunk(out, r, chunk, summary, chash, command)
            except ValueError as e:     # parts that cannot be merged
                r.failed = True
                failed.append(r.name)
                bar.write(f"FAILED {r.name}: {e}; its file is kept")
                return False
            if rec is None:
                failed.append(r.name)
                bar.write(f"FAILED {r.name}: a replayed episode differs "
                          f"from its schema-1 file ({r.problem}); both "
                          f"{os.path.basename(cell_path(out, r.cell))} and "
                          f"the replay so far ("
                          f"{os.path.basename(replay_path(out, r.cell))}) are kept")
                return False
            est.add(rec)
            clock.add(r.name, summary.get("compile_seconds"))
            if r.check is not None and r.have >= int(r.check["episodes"]):
                bar.write(f"upgraded {r.name}: episodes "
                          f"0..{int(r.check['episodes']) - 1} replayed, equal "
                          f"to its schema-1 file")
                r.check = None
            what = "done" if r.left == 0 else "chunk"
            eta = eta_text(est, clock, runs, slots)
            bar.write(f"{what} {r.name}: episodes {r.have}/{r.cell.episodes}, "
                      f"discounted return {rec['discounted_return_mean']:.3f} +- "
                      f"{rec['discounted_return_se']:.3f} ({batch_note(summary)}"
                      f"{summary['wall_seconds']:.1f} s run, "
                      f"{summary['compile_seconds']:.1f} s compile; ETA {eta})")
            if r.left == 0:
                results[r.name] = rec
            bar.set_postfix_str(f"{played / (time.perf_counter() - t_start):.2f} "
                                f"episodes/s, ETA {eta}", refresh=False)
            return True

        def drain(r) -> None:
            """Merge every waiting part that now starts at r.have, removing its file."""
            while r.live and r.have in r.waiting:
                first = r.have
                end, part = r.waiting.pop(first)
                if merge(r, dataclasses.replace(r.cell, episodes=end, first_episode=first),
                         part):
                    remove_waiting(out, r.cell, first, end)

        try:
            for r in runs:          # a stop between a merge and the parts after it
                drain(r)
            with _session(executor):
                while any(r.live for r in runs):
                    # The least advanced groups first (stable: cheap cells first among
                    # equals), so sweeps stopped and resumed again and again still
                    # advance every group alike; an executor with more slots than the
                    # round has cells plays further chunks of them (sweep_parts).
                    order = [g for g in sorted(groups, key=_progress)
                             if any(r.live for r in g)]
                    sizes = [est.chunk_episodes([r for r in g if r.live], chunk_episodes)
                             for g in order]
                    slots = executor_slots(executor)
                    chunks = plan_round(order, sizes, slots)
                    if not chunks:      # cannot be: a live cell has episode `have` to play
                        raise RuntimeError("internal: live cells but no chunk to play")
                    bar.set_postfix_str(f"ETA {eta_text(est, clock, runs, slots)}, "
                                        f"next {chunks[0].name}", refresh=True)
                    stream = executor.imap(chunks) if hasattr(executor, "imap") \
                        else _sequential(executor, chunks)
                    # closed even when a write fails mid-round: the executor's own
                    # cleanup (Ray cancels its tasks, restores its signal handlers)
                    with contextlib.closing(stream) if hasattr(stream, "close") \
                            else contextlib.nullcontext():
                        for chunk, summary in stream:
                            r = by_name[chunk.name]
                            n = chunk.episodes - chunk.first_episode
                            if isinstance(summary, BaseException):
                                if not r.failed:
                                    r.failed = True
                                    failed.append(r.name)
                                bar.write(f"FAILED {r.name}: {type(summary).__name__}: "
                                          f"{summary}")
                                continue
                            if chunk.first_episode != r.have or r.failed:
                                # an earlier chunk of this cell is still out (or failed):
                                # kept on disk until the chunks before it are merged
                                r.waiting[chunk.first_episode] = (
                                    chunk.episodes, write_waiting(out, r.cell,
                                                                  chunk.first_episode,
                                                                  chunk.episodes, summary))
                                played += n
                                bar.update(n)
                                bar.write(f"wait {r.name}: episodes {chunk.first_episode}.."
                                          f"{chunk.episodes - 1} played, merged once "
                                          f"{r.have}..{chunk.first_episode - 1} are")
                                continue
                            played += n
                            bar.update(n)
                            if merge(r, chunk, summary):
                                drain(r)
        finally:
            bar.close()
    if failed:
        raise SweepFailed(failed)
    log(f"finished {len(cells)} cell(s); summary in {os.path.join(out, 'summary.csv')}")
    return results


def _progress(group) -> float:
    """The share of episodes finished by the least advanced live cell of a group."""
    return min((r.have / r.cell.episodes for r in group if r.live), default=1.0)


def _finish_chunk(out, run, chunk, summary, chash, command):
    """Merge one played chunk into its cell's file (atomically) and update ``run``;
    the written record, or None when a replayed episode differs from the schema-1 file
    (nothing is written then)."""
    finished = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    # the part's own record too (a waiting part keeps the time it was played)
    part = dict(summary, finished_at=summary.get("finished_at") or finished)
    merged = merge_parts(run.rec, part) if run.have else part
    run.problem = run.replay_mismatch(merged)
    if run.problem:
        run.failed = True
        return None
    cell = dataclasses.replace(run.cell, episodes=chunk.episodes, first_episode=0)
    replaying = run.check is not None and chunk.episodes < int(run.check["episodes"])
    rec = dict(merged)
    rec["cell"] = cell.identity()
    rec["cell_name"] = cell.name
    rec["cell_hash"] = cell.hash
    rec["config_hash"] = chash
    rec["command"] = command
    rec["schema_version"] = SCHEMA_VERSION
    rec["finished_at"] = finished
    if replaying:               # the schema-1 file stays readable until passed
        write_json_atomic(replay_path(out, cell), rec)
    else:
        write_json_atomic(cell_path(out, cell), rec)
        if run.check is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(replay_path(out, cell))
        write_summary_csv(out)
    run.rec, run.have = rec, chunk.episodes
    batch = summary.get("batch_episodes") or (chunk.episodes - chunk.first_episode)
    if summary.get("wall_seconds"):
        run.measured = float(summary["wall_seconds"]) / max(int(batch), 1)
    return rec


def run_config(config, out: Optional[str] = None, executor=None, progress: bool = True,
               force: bool = False, **overrides) -> dict:
    """Programmatic ``airec sweep``: validate ``config`` (path or dict, e.g.
    ``presets.get("quick")``), then :func:`run_sweep` into ``out`` (default: its ``out``)."""
    from airec_jax.play.runner import enable_compilation_cache
    enable_compilation_cache()
    cells, cfg = prepare(config, **overrides)
    out = out or cfg.get("out")
    if not out:
        raise ConfigError("no results folder: pass out=... or set 'out' in the config")
    cfg = dict(cfg, out=out)
    return run_sweep(cells, out, executor=executor, config=cfg, progress=progress,
                     force=force)


def _sequential(executor, cells):
    for c in cells:
        try:
            summary = executor(c)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as e:  # noqa: BLE001 - reported, the sweep goes on
            summary = e
        yield c, summary


class SweepFailed(RuntimeError):
    def __init__(self, names):
        self.names = list(names)
        super().__init__(f"{len(self.names)} cell(s) failed: {', '.join(self.names)}; "
                         f"rerun the same command to retry them")
