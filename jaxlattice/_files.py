"""Output files are written whole or not at all: to a temporary name in the same folder,
then renamed into place (``os.replace`` is atomic on POSIX and Windows). A write that fails
(a full disk, an exception half-way) leaves the previous file untouched and no partial one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["atomic_open", "output_dir", "check_output_dir"]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs):
    """Open a temporary file next to ``path`` for writing; on success it replaces ``path``,
    on an exception it is removed and ``path`` is left as it was.

    Example:
      >>> import json, os, tempfile
      >>> p = os.path.join(tempfile.mkdtemp(), "result.json")
      >>> with atomic_open(p) as fh:
      ...     json.dump({"status": "converged"}, fh)
      >>> json.load(open(p))["status"]
      'converged'
    """
    if "r" in mode or "a" in mode or "+" in mode:
        raise ValueError(f"atomic_open writes new files only; mode {mode!r} is not allowed")
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp",
                               dir=folder)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates the file 0600; give it what a plain open() would (0666 & ~umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> str:
    """Check, without creating anything, that ``path`` can become the output folder: not an
    existing file, and the folder (or its nearest existing parent) writable; a ValueError
    naming ``option`` otherwise. For long jobs: fail before the work, write after."""
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{option} {path!r} exists and is a file, not a folder; give a folder "
                         f"name")
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path!r}: cannot write into {probe!r}")
    return path


def output_dir(path: str | os.PathLike, option: str = "--out") -> str:
    """Create the output folder ``path`` (and its parents) if needed; a ValueError naming
    ``option`` if it exists as a file or cannot be created."""
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{option} {path!r} exists and is a file, not a folder; give a folder "
                         f"name")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{option} {path!r}: cannot create the folder ({err})") from None
    try:  # an existing folder we cannot write into: say so now, not after the work
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=path)
        os.close(fd)
        os.remove(probe)
    except OSError as err:
        raise ValueError(f"{option} {path!r}: cannot write into the folder ({err})") from None
    return path
