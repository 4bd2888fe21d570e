"""What native code (qpOASES, CasADi) prints during a run: the qpOASES banner is dropped,
the rest goes to stderr (file-descriptor redirection through the C library's stdio)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator

_QPOASES_BANNER = (
    "qpOASES -- An Implementation of the Online Active Set Strategy.",
    "Copyright (C) 2007-2015 by Hans Joachim Ferreau, Andreas Potschka,",
    "Christian Kirches et al. All rights reserved.",
    "qpOASES is distributed under the terms of the",
    "GNU Lesser General Public License 2.1 in the hope that it will be",
    "useful, but WITHOUT ANY WARRANTY; without even the implied warranty",
    "of MERCHANTABILITY or FITNESS FOR A PARTICULAR PURPOSE.",
    "See the GNU Lesser General Public License for more details.",
)
QPOASES_NOTICE = "qpOASES (LGPL-2.1), Ferreau, Potschka, Kirches et al. 2007-2015"
"""The licence notice of qpOASES, kept in the log's environment record and the README."""


@contextlib.contextmanager
def redirected_fd(fd: int, target: int) -> Iterator[None]:
    """File descriptor ``fd`` points at ``target`` inside the block (native code included).

    Python's buffered stdout and the C library's stdio buffers (qpOASES prints with
    printf) are flushed on entry and exit so that nothing crosses over.
    """
    sys.stdout.flush()
    _LIBC.fflush(None)
    saved = os.dup(fd)
    os.dup2(target, fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        _LIBC.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


_LIBC = ctypes.CDLL(None)  # the process's C library (fflush of native stdio buffers)


@contextlib.contextmanager
def native_stdout_filtered() -> Iterator[None]:
    """Capture what native code (qpOASES, CasADi) prints on file descriptor 1 during a run.

    qpOASES prints its LGPL licence banner on the first solve of a process; the banner is
    dropped (stdout carries only the analyzer's own output; the notice is in the README
    and in the log's environment record, :data:`QPOASES_NOTICE`), and everything else the
    native code printed is passed on to stderr unchanged, so nothing is hidden.
    """
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            with redirected_fd(1, tmp.fileno()):
                yield
        finally:
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            rest = "\n".join(
                ln for ln in text.splitlines() if ln.strip() and ln.strip() not in _QPOASES_BANNER
            )
            if rest:
                print(rest, file=sys.stderr)
