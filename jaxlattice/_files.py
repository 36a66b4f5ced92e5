"""Output files are written whole or not at all: to a temporary name in the same folder,
then renamed into place (``os.replace`` is atomic on POSIX and Windows). A write that fails
(a full disk, an exception half-way) leaves the previous file untouched and no partial one.

A command's outputs are written as one set (:func:`output_set`): into a temporary folder
next to the output folder, moved in place when every file is written. An earlier run's files
in that folder are replaced as a whole, never mixed with a new run's; an error or Ctrl-C
before the move leaves the folder as it was.

Progress lines on stderr are an output too: where stderr is a log file or a pipe (neither a
terminal nor a notebook) they are written as plain lines (:func:`plain_lines`), not as one
line rewritten in place with carriage returns.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import shutil
import signal
import tempfile
import threading

__all__ = ["atomic_open", "output_dir", "check_output_dir", "output_set", "earlier_files",
           "plain_lines"]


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
    if not os.path.isdir(probe):
        raise ValueError(f"{option} {path!r}: cannot create the folder: "
                         f"{os.path.relpath(probe)!r} is a file, not a folder")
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


def _probe_writable(path: str, option: str) -> None:
    """An existing folder we cannot create a file in: a ValueError naming ``option`` now,
    before the work (``os.access`` misses read-only mounts and immutable folders)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=path)
        os.close(fd)
        os.remove(probe)
    except OSError as err:
        raise ValueError(f"{option} {path!r}: cannot write into the folder ({err})") from None


def _staging_dir(path: str, option: str) -> str:
    """A new empty temporary folder next to ``path`` (in its parent, created if needed), or
    inside ``path`` where the parent cannot be written."""
    parent = os.path.dirname(os.path.abspath(path))
    prefix = f".{os.path.basename(os.path.abspath(path))}.partial-"
    try:
        os.makedirs(parent, exist_ok=True)
        return tempfile.mkdtemp(prefix=prefix, dir=parent)
    except OSError as err:
        if os.path.isdir(path):
            return tempfile.mkdtemp(prefix=prefix, dir=path)
        raise ValueError(f"{option} {path!r}: cannot create the folder ({err})") from None


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C (SIGINT) back until the block ends, then raise it: a move of files
    that is interrupted half-way would mix two runs. Outside the main thread: nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *_: caught.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def earlier_files(folder: str, patterns) -> list[str]:
    """The names in ``folder`` that match one of the glob ``patterns`` (an earlier run's
    set), sorted."""
    if not os.path.isdir(folder):
        return []
    return sorted(n for n in os.listdir(folder)
                  if os.path.isfile(os.path.join(folder, n))
                  and any(fnmatch.fnmatchcase(n, p) for p in patterns))


def _move_set(staging: str, path: str, patterns, option: str) -> None:
    """Move every file of ``staging`` into ``path`` and remove the files of an earlier set
    (names matching ``patterns``) that the new set does not have."""
    new = sorted(os.listdir(staging))
    try:
        with _sigint_deferred():
            if not os.path.exists(path) and os.path.dirname(os.path.abspath(staging)) == \
                    os.path.dirname(os.path.abspath(path)):
                umask = os.umask(0)  # mkdtemp made it 0700: give what os.makedirs would
                os.umask(umask)
                os.chmod(staging, 0o777 & ~umask)
                os.rename(staging, path)  # the whole set at once
                return
            stale = [n for n in earlier_files(path, patterns) if n not in new]
            for name in new:
                os.replace(os.path.join(staging, name), os.path.join(path, name))
            for name in stale:
                os.remove(os.path.join(path, name))
            os.rmdir(staging)
    except OSError as err:
        raise ValueError(f"{option} {path!r}: cannot move the finished files into the folder "
                         f"({err})") from None


@contextlib.contextmanager
def output_set(path: str | os.PathLike, patterns=("*",), option: str = "--out"):
    """Write a command's files as one set: yields an empty temporary folder next to ``path``
    to write into; when the block ends without an exception its files are moved into
    ``path`` (created if needed) and the files of an earlier run there (the names matching
    the glob ``patterns``) that the new set lacks are removed; other files are left alone.
    On an exception (Ctrl-C included) the temporary folder is removed and ``path`` is left
    as it was. ``path`` is checked first: a ValueError naming ``option`` if it is a file or
    cannot be written.

    Example:
      >>> import os, tempfile
      >>> out = os.path.join(tempfile.mkdtemp(), "run")
      >>> with output_set(out, patterns=("*.txt",)) as tmp:
      ...     _ = open(os.path.join(tmp, "a.txt"), "w").write("first")
      >>> with output_set(out, patterns=("*.txt",)) as tmp:
      ...     _ = open(os.path.join(tmp, "b.txt"), "w").write("second")
      >>> sorted(os.listdir(out))
      ['b.txt']
    """
    path = check_output_dir(path, option)
    if os.path.isdir(path):
        _probe_writable(path, option)
    staging = _staging_dir(path, option)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        _move_set(staging, path, patterns, option)
    finally:
        if os.path.isdir(staging) and os.path.abspath(staging) != os.path.abspath(path):
            shutil.rmtree(staging, ignore_errors=True)


def plain_lines(stream) -> bool:
    """Whether progress on ``stream`` is written as plain newline-terminated lines (at a
    lower rate, no carriage returns) rather than one line rewritten in place: True unless
    ``stream`` is a terminal or a Jupyter notebook's output stream (ipykernel's, which
    renders the carriage return). One rule for the command line and Python.

    Example:
      >>> import io
      >>> plain_lines(io.StringIO())  # a log file, a pipe, a redirected stderr
      True
    """
    if type(stream).__module__.split(".")[0] == "ipykernel":
        return False
    try:
        return not stream.isatty()
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return True
