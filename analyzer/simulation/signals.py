"""Stop requests: SIGINT and SIGTERM end a run (or a batch) after its current step."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

from analyzer.errors import STOP_SIGNALS


class _StopHandler:
    """The SIGINT/SIGTERM handler of a :func:`stop_requests` block: records the signal."""

    def __init__(self) -> None:
        self.caught: list[int] = []

    def __call__(self, signum: int, frame: Any) -> None:
        self.caught.append(signum)


@contextlib.contextmanager
def stop_requests() -> Iterator[list[int]]:
    """SIGINT and SIGTERM append their number to the yielded list instead of stopping.

    The loop checks the list after each step. A block inside another one (``analyzer
    reproduce`` around its runs, a pool worker for its whole life) yields the outer
    block's list, so a signal caught before a run starts (or between two runs) still
    stops it. Outside the main thread (where Python cannot install handlers) the list
    stays empty and signals act as usual.
    """
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    outer = signal.getsignal(signal.SIGINT)
    if isinstance(outer, _StopHandler):
        yield outer.caught
        return
    handler = _StopHandler()
    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield handler.caught
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
