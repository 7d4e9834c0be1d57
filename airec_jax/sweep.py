"""Sweeps: running a grid of cells, each E seeded episodes, resumably.

This module owns execution: the lock on a results folder, which cells are finished and
which to run (:func:`plan_sweep`), the executor, the progress bar and ETA, writing each
finished cell's record and the provenance (:func:`run_sweep`, :func:`run_config`).
Configs are parsed and validated in :mod:`airec_jax.sweep_config`, cells and their files
live in :mod:`airec_jax.sweep_cells`; their public names are re-exported here, so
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

The executor is pluggable. The default, :class:`BatchedLocalExecutor`, plays cells that
differ only in setting, seed or episodes as one batch; ``run_sweep(cells, out,
executor=f)`` where ``f(cell)`` returns run_cell's summary dict runs one cell at a time
(:func:`local_executor`: ``airec sweep --no-batch-cells``); an executor object with an
``imap(cells)`` method that yields ``(cell, summary)`` pairs in any order (e.g. a process pool, or
:class:`airec_jax.ray_executor.RayExecutor` for ``--executor ray``) is used as is.
"""
from __future__ import annotations

import contextlib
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
from airec_jax.sweep_cells import (CSV_COLUMNS, EPISODE_ARRAYS, SCHEMA_VERSION,  # noqa: F401
                                   Cell, cell_path, check_cell_file, classify, collect,
                                   config_hash, describe_differences, merge_parts,
                                   order_cells, read_cell_file, read_summary_csv,
                                   write_summary_csv)
from airec_jax.sweep_config import (PROBLEM_KEYS, TOP_KEYS, cap_config,  # noqa: F401
                                    config_cells, load_config, parse_config, prepare,
                                    validate_cells)


def local_executor(cell: Cell) -> dict:
    """Run one cell in this process, in its own batch (``airec sweep --no-batch-cells``)."""
    from airec_jax.runner import run_cell
    return run_cell(**cell.run_kwargs())


def batch_groups(cells) -> list:
    """The cells grouped as :class:`BatchedLocalExecutor` plays them: equal
    :func:`airec_jax.runner.batch_signature`, in the order of each group's first cell (a
    cell whose signature cannot be built is a group of its own, to report its error)."""
    from airec_jax.runner import batch_signature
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
    (equal :func:`airec_jax.runner.batch_signature`: domain, planner, budget, options)
    play as one batch in this process, each bit-identical to its own run
    (:func:`airec_jax.runner.evaluate_cells`); their files are written when the batch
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
        from airec_jax.runner import evaluate_cells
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
    from airec_jax.runner import environment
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


class _Eta:
    """ETA from the measured compile time and run time per unit of work (sims x episodes)."""

    def __init__(self):
        self.compile = []
        self.rate = {}          # domain -> [wall seconds, work]

    def add(self, cell, summary):
        # A cell of a batch of n cells carries the batch's seconds: count 1/n of them.
        share = 1.0 / max(int(summary.get("batch_cells", 1)), 1)
        self.compile.append(share * float(summary.get("compile_seconds", 0.0)))
        w = self.rate.setdefault(cell.domain, [0.0, 0])
        w[0] += share * float(summary.get("wall_seconds", 0.0))
        w[1] += cell.work

    def remaining(self, cells) -> Optional[float]:
        if not self.compile:
            return None
        total_w = sum(w for w, _ in self.rate.values())
        total_n = sum(n for _, n in self.rate.values())
        default = total_w / max(total_n, 1)
        comp = sum(self.compile) / len(self.compile)
        t = 0.0
        for c in cells:
            w, n = self.rate.get(c.domain, (None, 0))
            t += comp + (w / n if n else default) * c.work
        return t


def batch_note(rec) -> str:
    n = int(rec.get("batch_cells", 1))
    return f"batch of {n} cells: " if n > 1 else ""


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


def plan_sweep(cells: list, out: str, log: Callable = print, force: bool = False):
    """(done, pending, finished parts, conflicts): cells reused as they are, cells (or
    parts, ``first_episode`` > 0) to run, {name: finished record} of the extended cells,
    and the [(cell, differences)] of files made for another request. Raises
    :class:`CellConflict` for those unless ``force``. Logs what happens to each cell."""
    done, pending, partial, conflicts = [], [], {}, []
    for c in cells:
        status, rec, detail = classify(out, c)
        if status == "done":
            done.append((c, rec))
        elif status == "extend":
            partial[c.name] = rec
            pending.append(c.part(detail))
        elif status == "differs":
            conflicts.append((c, detail))
            pending.append(c)
        else:
            pending.append(c)
            if status == "corrupt":
                log(f"redo {c.name}: cell file {detail}; will recompute it")
    if conflicts and not force:
        raise CellConflict(out, conflicts)
    if done:
        log(f"skip {len(done)} finished cell(s): " + ", ".join(c.name for c, _ in done))
    for c in pending:
        if c.first_episode:
            log(f"extend {c.name}: {c.first_episode} episodes finished, playing "
                f"{c.first_episode}..{c.episodes - 1}")
    for c, d in conflicts:
        log(f"replace {c.name} (--force): {describe_differences(d)}")
    return done, pending, partial, conflicts


def _set_aside(out: str, cells) -> None:
    """--force: keep each conflicting cell file as NAME.json.replaced-<time>."""
    stamp = datetime.datetime.now().strftime("%Y%m%dT%H%M%S")
    for c in cells:
        path = cell_path(out, c)
        os.replace(path, f"{path}.replaced-{stamp}")


def run_sweep(cells: list, out: str, executor=None, command: Optional[str] = None,
              config: Optional[dict] = None, progress: bool = True,
              log: Callable = print, force: bool = False) -> dict:
    """Run every cell not already finished in ``out``; returns {cell name: summary}.

    executor: ``f(cell) -> summary``, or an object with ``imap(cells)`` yielding
    ``(cell, summary)`` pairs as they finish (default :class:`BatchedLocalExecutor`).
    Cells that raise are reported and skipped; a :class:`SweepFailed` listing them is raised at the end.
    A pending cell with ``first_episode`` > 0 is a part: its summary covers episodes
    first_episode.. only and is merged with the finished record. ``force``: replace
    cells made for another request (see the module docstring) instead of refusing.
    """
    from tqdm import tqdm

    cells = order_cells(cells)
    executor = BatchedLocalExecutor(log) if executor is None else executor
    command = shlex.join(sys.argv) if command is None else command
    chash = config_hash(config) if config is not None else None
    results, failed = {}, []
    check_output_dir(out)
    with _sweep_lock(out):
        os.makedirs(os.path.join(out, "cells"), exist_ok=True)
        _remove_stale_temps(out)
        done, pending, partial, conflicts = plan_sweep(cells, out, log, force)
        _set_aside(out, [c for c, _ in conflicts])
        for c, rec in done:
            results[c.name] = rec
        path, prov = _provenance(out, command, config, cells)
        write_json_atomic(path, prov)
        write_summary_csv(out)
        if not pending:
            log(f"all {len(cells)} cell(s) already finished in {out}")
            return results
        log(f"running {len(pending)} of {len(cells)} cell(s) into {out}")

        eta = _Eta()
        t_start = time.perf_counter()
        episodes_done = 0
        remaining = list(pending)
        bar = tqdm(total=len(cells), initial=len(done), unit="cell", disable=not progress,
                   dynamic_ncols=True, file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} cells "
                              "[{elapsed}{postfix}]")
        bar.set_postfix_str(f"next {pending[0].name}")
        if hasattr(executor, "imap"):
            stream = executor.imap(pending)
        else:
            stream = _sequential(executor, pending)
        try:
            for cell, summary in stream:
                remaining = [c for c in remaining if c.name != cell.name]
                if isinstance(summary, BaseException):
                    failed.append(cell.name)
                    bar.write(f"FAILED {cell.name}: {type(summary).__name__}: {summary}")
                    bar.update(1)
                    continue
                finished = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
                part = dict(summary, finished_at=finished)     # the part's own record too
                summary = merge_parts(partial[cell.name], part) if cell.first_episode else part
                rec = dict(summary)
                rec["cell"] = cell.identity()
                rec["cell_name"] = cell.name
                rec["cell_hash"] = cell.hash
                rec["config_hash"] = chash
                rec["command"] = command
                rec["schema_version"] = SCHEMA_VERSION
                rec["finished_at"] = finished
                write_json_atomic(cell_path(out, cell), rec)
                write_summary_csv(out)
                results[cell.name] = rec
                eta.add(cell, part)
                episodes_done += cell.episodes - cell.first_episode
                elapsed = time.perf_counter() - t_start
                bar.write(f"done {cell.name}: discounted return "
                          f"{rec['discounted_return_mean']:.3f} +- "
                          f"{rec['discounted_return_se']:.3f} "
                          f"({batch_note(rec)}{rec['wall_seconds']:.1f} s run, "
                          f"{rec['compile_seconds']:.1f} s compile)")
                nxt = f", next {remaining[0].name}" if remaining else ""
                bar.set_postfix_str(f"{episodes_done / elapsed:.2f} episodes/s, "
                                    f"ETA {_fmt_seconds(eta.remaining(remaining))}{nxt}",
                                    refresh=False)
                bar.update(1)
        finally:
            bar.close()
    if failed:
        raise SweepFailed(failed)
    log(f"finished {len(cells)} cell(s); summary in {os.path.join(out, 'summary.csv')}")
    return results


def run_config(config, out: Optional[str] = None, executor=None, progress: bool = True,
               force: bool = False, **overrides) -> dict:
    """Programmatic ``airec sweep``: validate ``config`` (path or dict, e.g.
    ``presets.get("quick")``), then :func:`run_sweep` into ``out`` (default: its ``out``)."""
    from airec_jax.runner import enable_compilation_cache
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
