"""Signal handling shared by the run's writers: a block that Ctrl-C cannot cut in half.

:func:`sigint_deferred` holds SIGINT while a file is being finished (the MCAP summary and
index) and delivers it right after, so an interrupted run still leaves a whole file.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Delay SIGINT (Ctrl-C) until the block is done; then deliver it as usual.

    Outside the main thread (where Python cannot install handlers) the block runs as is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, Any]] = []
    previous = signal.signal(signal.SIGINT, lambda sig, frame: caught.append((sig, frame)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            if callable(previous):
                previous(*caught[0])
            elif previous == signal.SIG_DFL:
                raise KeyboardInterrupt
