"""Output files: checked before any work, then written atomically (a result file is
either complete or absent, never truncated).

:func:`check_output_file` and :func:`check_output_dir` raise a one-line
:class:`~airec_jax.options.ConfigError` (exit 2) for a path that cannot be written (a
folder where a file is wanted, a file where a folder is wanted, a missing parent folder,
no write permission), before a command does its work. A write that fails anyway (a full
or read-only disk) raises :class:`OutputError`, one line (exit 1), and leaves the old
file, if any, as it was.
"""
from __future__ import annotations

import errno
import json
import os
import tempfile

from airec_jax.options import ConfigError


class OutputError(OSError):
    """A result could not be written (disk full, read-only, ...); one-line message."""

    def __str__(self):
        return self.strerror or super().__str__()


def _writable_dir(folder: str) -> bool:
    return os.access(folder, os.W_OK | os.X_OK)


def check_output_file(path: str, what: str = "output") -> None:
    """ConfigError unless ``path`` can be created or replaced as a file."""
    if os.path.isdir(path):
        raise ConfigError(f"{what} {path!r} is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ConfigError(f"{what} {path!r}: folder {folder!r} does not exist")
    if not _writable_dir(folder):
        raise ConfigError(f"{what} {path!r}: folder {folder!r} is not writable")


def check_output_dir(path: str, what: str = "results folder") -> None:
    """ConfigError unless ``path`` is (or can be made as) a writable folder."""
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
        if os.path.isdir(p) and not _writable_dir(p):
            raise ConfigError(f"{what} {path!r}: {p!r} is not writable")


def write_bytes_atomic(path: str, data: bytes) -> None:
    """Write via a temporary file in the same folder, fsync, then rename over ``path``.
    OutputError (one line) when the disk refuses; nothing half-written is left."""
    tmp = None
    try:
        folder = os.path.dirname(os.path.abspath(path))
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-",
                                   suffix=os.path.basename(path))
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)           # mkstemp makes 0600; results are for sharing
        os.replace(tmp, path)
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
