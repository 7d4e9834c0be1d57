"""Output files: checked before any work, then written atomically (a result file is
either complete or absent, never truncated).

:func:`check_output_file` and :func:`check_output_dir` raise a one-line
:class:`~airec_jax.options.ConfigError` (exit 2) for a path that cannot be written (an
empty name, a folder where a file is wanted, a file where a folder is wanted, a missing
parent folder, no write permission, a device, FIFO or socket), before a command does its
work. A write that fails anyway (a full or read-only disk) raises :class:`OutputError`,
one line (exit 1), and leaves the old file, if any, as it was.

The atomic write renames a temporary file over the path, which would replace whatever
is there: so a symlink is written through (its target is replaced, the link stays) and
anything that is not a regular file once the links are followed (``/dev/full``, a FIFO)
is refused, never replaced (as root, a rename over ``/dev/full`` would succeed).
"""
from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from typing import Optional

from airec_jax.options import ConfigError


class OutputError(OSError):
    """A result could not be written (disk full, read-only, ...); one-line message."""

    def __str__(self):
        return self.strerror or super().__str__()


def _writable_dir(folder: str) -> bool:
    return os.access(folder, os.W_OK | os.X_OK)


def not_regular(path: str) -> Optional[str]:
    """What ``path`` is ("a folder", "a character device", ...) when it exists and is not
    a regular file once symlinks are followed; None for a regular file or nothing."""
    try:
        mode = os.stat(path).st_mode
    except OSError:                 # missing, or a dangling link: created on write
        return None
    for test, name in ((stat.S_ISREG, None), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def _nonempty(path, what):
    # '' would pass every test below (its folder is the current one) and then write
    # nowhere, or a caller's `if path:` would skip it silently.
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ConfigError(f"{what} must be a non-empty path, got {path!r}")


def check_output_file(path: str, what: str = "output", make_folder: bool = False) -> None:
    """ConfigError unless ``path`` can be created or replaced as a regular file (a symlink
    counts as its target: the write goes through it). ``make_folder``: its folder may be
    missing (the writer creates it), if the nearest existing one is writable."""
    _nonempty(path, what)
    kind = not_regular(path)
    if kind == "a folder":
        raise ConfigError(f"{what} {path!r} is a folder; give a file name")
    if kind:
        raise ConfigError(f"{what} {path!r} is {kind}, not a regular file; give a file "
                          f"name (results are written to a new file renamed over it)")
    folder = os.path.dirname(os.path.realpath(path))
    while make_folder and not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise ConfigError(f"{what} {path!r}: folder {folder!r} does not exist")
    if not _writable_dir(folder):
        raise ConfigError(f"{what} {path!r}: folder {folder!r} is not writable")


# What a sweep keeps in its results folder besides cells/: each must be a regular file
# if it is there (.lock is opened and locked before any cell plays; the others are
# rewritten as the sweep goes).
SWEEP_FILES = (".lock", "provenance.json", "summary.csv")


def check_output_dir(path: str, what: str = "results folder", sweep: bool = True) -> None:
    """ConfigError unless ``path`` is (or can be made as) a writable folder. ``sweep``:
    also check what a sweep writes there (``cells/`` a folder, its cell files and
    :data:`SWEEP_FILES` regular files), so that a bad one is found before any cell has
    played, not when its result is written."""
    _nonempty(path, what)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError(f"{what} {path!r} exists and is not a folder")
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ConfigError(f"{what} {path!r}: {probe!r} is not a folder")
    if not _writable_dir(probe):
        raise ConfigError(f"{what} {path!r}: {probe!r} is not writable")
    for sub in ("cells", "figures"):
        p = os.path.join(path, sub)
        if os.path.exists(p) and not os.path.isdir(p):
            raise ConfigError(f"{what} {path!r}: {p!r} exists and is not a folder; "
                              f"move it away")
        if os.path.isdir(p) and not _writable_dir(p):
            raise ConfigError(f"{what} {path!r}: {p!r} is not writable")
    if not sweep or not os.path.isdir(path):
        return
    cells = os.path.join(path, "cells")
    names = [os.path.join(path, f) for f in SWEEP_FILES]
    if os.path.isdir(cells):
        names += sorted(os.path.join(cells, f) for f in os.listdir(cells)
                        if f.endswith((".json", ".json.replay")))
    for p in names:
        kind = not_regular(p)
        if kind:
            # A FIFO would even hang the read that decides whether a cell is done.
            raise ConfigError(f"{what} {path!r}: {p!r} is {kind}, not a regular file; "
                              f"move it away")


def write_bytes_atomic(path: str, data: bytes) -> None:
    """Write via a temporary file in the same folder, fsync, then rename over ``path``.
    OutputError (one line) when the disk refuses; nothing half-written is left."""
    tmp = None
    kind = not_regular(path)
    if kind:                    # the rename would replace it (a device node, a FIFO)
        raise OutputError(errno.EINVAL, f"cannot write {path!r}: it is {kind}, not a "
                                        f"regular file")
    target = os.path.realpath(path)     # a symlink: replace its target, keep the link
    try:
        folder = os.path.dirname(target)
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-",
                                   suffix=os.path.basename(target))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)           # mkstemp makes 0600; results are for sharing
        os.replace(tmp, target)
        tmp = None
    except OSError as e:
        reason = e.strerror or errno.errorcode.get(e.errno, str(e))
        raise OutputError(e.errno, f"cannot write {path!r}: {reason}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: str, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=False) + "\n")
