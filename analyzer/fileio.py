"""Writing files safely: atomic replacement and error messages that name the file.

Decisions:

* **Atomic replacement.** A result file (``REPORT.md``, ``metrics.json``, ``sweep.csv``, a
  recovered MCAP) is written to a temporary file in the same folder, flushed and
  ``fsync``-ed, then renamed over the target with :func:`os.replace` (atomic on POSIX
  within one file system). A reader sees the old file or the new one, never half of one;
  a failed write removes only its own temporary file and leaves the target untouched.
* **Permissions.** The new file keeps the mode of the file it replaces, or gets ``0o644``
  when there was none (``tempfile`` would create it ``0o600``).
* **Messages.** :func:`os_error_message` turns an :class:`OSError` into one line
  ``cannot write <file>: <reason>``; :func:`naming_file` attaches the file name to an
  ``OSError`` raised without one (``write()`` on a full disk raises ``EFBIG``/``ENOSPC``
  with ``filename = None``), so the CLI's one handler can name it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

DEFAULT_MODE = 0o644
"""Mode of a new file written by :func:`atomic_writer` (rw-r--r--)."""


def os_error_message(exc: OSError, what: str | Path | None = None, action: str = "write") -> str:
    """One line naming the file and the reason: ``cannot write results/x/run.mcap: File too large``.

    Args:
        exc: the error.
        what: the file (or thing) that was being written; default ``exc.filename``.
        action: the verb (``write``, ``read``, ``create``).

    Returns:
        The message, without a trailing newline.
    """
    target = what if what is not None else exc.filename
    reason = exc.strerror or str(exc) or type(exc).__name__
    if target is None or str(target) == "":
        return f"cannot {action}: {reason}"
    return f"cannot {action} {target}: {reason}"


@contextlib.contextmanager
def naming_file(path: str | Path) -> Iterator[None]:
    """Re-raise an ``OSError`` without a file name as the same error naming ``path``.

    Errors that already name a file pass through unchanged.
    """
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from exc


def _target_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return DEFAULT_MODE


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: some file systems refuse it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_writer(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` atomically when the block ends without error.

    Example::

        with atomic_writer(out / "run.mcap") as f:
            f.write(data)

    On an exception the temporary file is removed, ``path`` is left as it was and the
    exception propagates (an ``OSError`` without a file name is made to name ``path``).

    Raises:
        OSError: the folder is not writable, the disk is full, ... (naming ``path``).
    """
    path = Path(path)
    with naming_file(path):
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                yield f
                f.flush()
                os.fchmod(f.fileno(), _target_mode(path))
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
    _fsync_folder(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename).

    Raises:
        OSError: naming ``path`` (the target is then unchanged).
    """
    with atomic_writer(path) as f:
        f.write(data)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode(encoding))
