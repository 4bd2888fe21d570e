"""Live view: the run served over the Foxglove WebSocket protocol while it is computed.

``analyzer run CASE --live`` hands a :class:`LiveView` to the run's
:class:`~analyzer.log.RunLogger`, which opens it on its own :class:`foxglove.Context`:
the SDK's WebSocket server (:func:`foxglove.start_server`) becomes a second sink of the
channels that write ``run.mcap``, so Foxglove receives the same topics and the same
messages as the file, from the same code path.

Decisions:

* **Wait for a client.** Messages sent before a client subscribes are lost to it (the
  ``/scene`` is sent once, at t = 0), so opening the view waits until a client has
  subscribed (then :data:`SUBSCRIBE_GRACE_S` more for the rest of its subscriptions), at
  most ``wait_s`` (None: as long as it takes, the default of the command line).
* **Pacing.** Each step is sent when the wall time since the first step reaches its
  simulated time divided by ``speed`` (``speed = 0``: as fast as possible). A run slower
  than that is shown as it comes: the clock is moved on, never caught up in a burst.
* **Linger.** Closing keeps the server up for ``linger_s`` when a client is subscribed,
  so the last messages queued for it are sent before it is disconnected.
* The waits are counted in :attr:`LiveSession.waited_s`, which the logger keeps out of
  its own time.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import foxglove as fg

from analyzer.errors import AnalyzerError

DEFAULT_PORT = 8765
SUBSCRIBE_GRACE_S = 0.2  # s, after a client's first subscription, for its others
BACKLOG_MESSAGES = 16384  # outgoing messages buffered per client (the SDK drops the oldest)


class _Subscriptions(fg.websocket.ServerListener):
    """Counts the subscriptions of the server's clients; signals the first one."""

    def __init__(self) -> None:
        self.first = threading.Event()
        self.count = 0
        self._lock = threading.Lock()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.count += 1
        self.first.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._lock:
            self.count -= 1


@dataclass(frozen=True)
class LiveView:
    """How to serve a run live.

    Attributes:
        port: TCP port of the WebSocket server (0: any free port).
        speed: simulated seconds shown per wall second (1 = real time; 0 = as fast as
            possible).
        host: address to bind (loopback by default).
        wait_s: longest wait for a client in s before the run starts anyway (None: wait
            until one subscribes; 0: do not wait).
        linger_s: time in s the server stays up after the run for a subscribed client.
    """

    port: int = DEFAULT_PORT
    speed: float = 1.0
    host: str = "127.0.0.1"
    wait_s: float | None = None
    linger_s: float = 0.5

    def __post_init__(self) -> None:
        if not 0 <= int(self.port) <= 65535:
            raise AnalyzerError(f"--port: expected a TCP port in 0..65535, got {self.port!r}")
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise AnalyzerError(
                f"--speed: expected a finite factor >= 0 (0 = as fast as possible), "
                f"got {self.speed!r}"
            )

    def open(self, context: Any) -> LiveSession:
        """Serve ``context``'s channels; wait for a client as set by ``wait_s``.

        Raises:
            AnalyzerError: the server cannot be started (e.g. the port is taken).
        """
        listener = _Subscriptions()
        try:
            server = fg.start_server(
                name="analyzer",
                host=self.host,
                port=int(self.port),
                context=context,
                server_listener=listener,
                message_backlog_size=BACKLOG_MESSAGES,
            )
        except RuntimeError as exc:
            raise AnalyzerError(
                f"live view: cannot serve on {self.host}:{self.port} ({exc})"
            ) from None
        session = LiveSession(server, listener, self.speed, self.linger_s)
        try:
            session.wait_for_client(self.host, self.wait_s)
        except BaseException:
            session.close()
            raise
        return session


class LiveSession:
    """A running live view (made by :meth:`LiveView.open`).

    Attributes:
        port: the port the server listens on.
        waited_s: wall time in s spent waiting (for a client, for the run's pace).
    """

    def __init__(self, server: Any, listener: _Subscriptions, speed: float, linger_s: float):
        self._server = server
        self._listener = listener
        self._speed = float(speed)
        self._linger_s = float(linger_s)
        self._origin: float | None = None  # wall time (perf_counter, s) of simulated t = 0
        self.port = int(server.port)
        self.waited_s = 0.0

    def wait_for_client(self, host: str, wait_s: float | None) -> None:
        """Block until a client subscribes (at most ``wait_s``; None: no limit)."""
        if wait_s == 0:
            return
        print(
            f"analyzer: live view on ws://{host}:{self.port} (Foxglove: open a connection "
            f"to it); the run starts when a client subscribes",
            file=sys.stderr,
            flush=True,
        )
        t0 = time.perf_counter()
        if self._listener.first.wait(wait_s):
            time.sleep(SUBSCRIBE_GRACE_S)
        self.waited_s += time.perf_counter() - t0

    def pace(self, ns: int) -> None:
        """Wait until the step at simulated time ``ns`` is due on the wall clock."""
        if self._speed == 0:
            return
        now = time.perf_counter()
        due = ns * 1e-9 / self._speed
        if self._origin is None:
            self._origin = now - due
        delay = self._origin + due - now
        if delay > 0:
            time.sleep(delay)
            self.waited_s += time.perf_counter() - now
        else:  # late: show it now, and the next ones at the pace from here
            self._origin -= delay

    def close(self) -> None:
        """Stop the server (after ``linger_s`` when a client is subscribed); idempotent."""
        if self._server is None:
            return
        if self._listener.count > 0 and self._linger_s > 0:
            t0 = time.perf_counter()
            time.sleep(self._linger_s)
            self.waited_s += time.perf_counter() - t0
        server, self._server = self._server, None
        server.stop()
