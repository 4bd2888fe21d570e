"""One writer per run folder: an exclusive, non-blocking lock on ``<folder>/.lock``.

Two ``analyzer run`` of one case into one ``--out`` would otherwise interleave one
``run.mcap``. The run loop holds :func:`run_folder_lock` while it writes the folder; a
second process (or thread) that asks for the same folder gets an
:class:`~analyzer.errors.AnalyzerError` naming the folder and the holder's pid at once,
before it has opened, truncated or deleted anything in the folder.

Decisions:

* ``fcntl.flock`` on an open file description: released by the kernel when the holder
  exits, however it exits (SIGKILL included), so a stale ``.lock`` file never blocks a
  later run. Two threads of one process contend too (each opens its own description).
* The lock file is opened without ``O_TRUNC``; the holder's pid is written only after the
  lock is held. On release the holder removes the file *while still holding the lock*,
  and a process that locked a file some holder has just removed (its inode is no longer
  the one at ``<folder>/.lock``) retries on the new file, so two holders can never each
  hold a different inode.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from analyzer.errors import AnalyzerError

LOCK_NAME = ".lock"
"""Name of the lock file inside a run folder."""

_RETRIES = 100  # attempts when the lock file is replaced under us (a holder released it)


class FolderLockedError(AnalyzerError):
    """A run folder is being written by another analyzer process.

    Attributes:
        folder: the run folder.
        pid: the holder's process id (None when it had not written it yet).
    """

    def __init__(self, folder: Path, pid: int | None) -> None:
        self.folder = folder
        self.pid = pid
        who = "pid unknown" if pid is None else f"pid {pid}"
        super().__init__(f"{folder} is being written by another analyzer process ({who})")


def _holder_pid(fd: int) -> int | None:
    """The pid written in the lock file (None when empty or unreadable)."""
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _same_file(fd: int, path: Path) -> bool:
    """True when ``path`` still names the file open as ``fd``."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _acquire(path: Path) -> int:
    """Open and lock ``path``; return the descriptor. Raises FolderLockedError."""
    for _ in range(_RETRIES):
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _holder_pid(fd)
            os.close(fd)
            raise FolderLockedError(path.parent, pid) from None
        except BaseException:
            os.close(fd)
            raise
        if _same_file(fd, path):
            return fd
        os.close(fd)  # the previous holder removed it after we opened it: try the new one
    raise FolderLockedError(path.parent, None)


@contextlib.contextmanager
def run_folder_lock(folder: str | Path) -> Iterator[Path]:
    """Hold the exclusive lock of run folder ``folder`` (created if missing).

    Example::

        with run_folder_lock(out / case.name):
            ...  # write run.mcap, metrics.json, figures

    Yields:
        The lock file ``<folder>/.lock`` (it holds this process's pid).

    Raises:
        FolderLockedError: (an :class:`~analyzer.errors.AnalyzerError`) another process or
            thread holds the lock; nothing in the folder was changed.
        OSError: the folder cannot be created or the lock file cannot be opened.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = _acquire(path)
    try:
        os.ftruncate(fd, 0)  # ours now: an earlier holder's pid must not be read as ours
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield path
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # still locked: nobody else can be holding this inode
        os.close(fd)  # releases the lock
