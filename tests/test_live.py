"""``analyzer run --live``: a Foxglove WebSocket client receives the run as it is computed.

The client speaks the Foxglove WebSocket protocol itself (``websocket-client``): it
offers the subprotocols ``foxglove.websocket.v1`` and ``foxglove.sdk.v1`` (the only one
the SDK 0.30 server accepts; the messages are the same), subscribes to every advertised
channel, and every message it receives must be byte-identical to a message of the run's
``run.mcap`` at the same log time.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest
import websocket
from mcap.reader import make_reader
from test_cli import write_case

from analyzer.errors import AnalyzerError
from analyzer.log import TOPICS, LiveView

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01  # opcode of a binary message from the server


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client(threading.Thread):
    """Subscribes to every advertised channel; keeps (topic, log time, payload, wall time)."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.received: list[tuple[str, int, bytes, float]] = []
        self.channels: dict[int, dict] = {}
        self.error: BaseException | None = None

    def connect(self, timeout_s: float) -> websocket.WebSocket:
        end = time.monotonic() + timeout_s
        while True:
            try:
                return websocket.create_connection(
                    f"ws://127.0.0.1:{self.port}", subprotocols=SUBPROTOCOLS, timeout=5
                )
            except OSError:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)

    def run(self) -> None:
        try:
            ws = self.connect(120.0)  # the CLI prepares the case first
            assert ws.getsubprotocol() in SUBPROTOCOLS
            topics: dict[int, str] = {}
            while True:
                try:
                    opcode, data = ws.recv_data()
                except (websocket.WebSocketConnectionClosedException, OSError):
                    return
                if opcode == websocket.ABNF.OPCODE_TEXT:
                    msg = json.loads(data)
                    if msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            topics[ch["id"]] = ch["topic"]  # subscription id = channel id
                            subs.append({"id": ch["id"], "channelId": ch["id"]})
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif opcode == websocket.ABNF.OPCODE_BINARY and data[0] == MESSAGE_DATA:
                    sub, ns = struct.unpack_from("<IQ", data, 1)
                    self.received.append((topics[sub], ns, bytes(data[13:]), time.monotonic()))
                elif opcode == websocket.ABNF.OPCODE_CLOSE:
                    return
        except BaseException as exc:  # reported by the test
            self.error = exc


def file_messages(path: Path) -> dict[tuple[str, int], list[bytes]]:
    out: dict[tuple[str, int], list[bytes]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            out[(ch.topic, m.log_time)].append(m.data)
    return out


def test_live_run_serves_every_topic_as_in_the_file(tmp_path):
    port = free_port()
    case = write_case(tmp_path, "live_src")  # 0.2 s, 201 steps
    client = Client(port)
    client.start()
    cmd = [sys.executable, "-m", "analyzer.cli", "run", str(case), "--out", str(tmp_path)]
    cmd += ["--quiet", "--no-figures", "--no-codegen", "--live", "--port", str(port)]
    proc = subprocess.Popen([*cmd, "--speed", "1"], stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 300
    while proc.poll() is None and client.error is None and time.monotonic() < end:
        time.sleep(0.1)
    if proc.poll() is None:  # the client failed: the run would wait for one forever
        proc.kill()
    stderr = proc.communicate()[1]
    assert client.error is None, repr(client.error)
    assert proc.returncode == 0, stderr
    assert f"ws://127.0.0.1:{port}" in stderr
    client.join(30)
    advertised = {ch["topic"]: ch for ch in client.channels.values()}
    assert set(advertised) == {t.topic for t in TOPICS.values()}
    for t in TOPICS.values():
        assert advertised[t.topic]["schemaName"] == t.schema_name
        assert advertised[t.topic]["encoding"] == t.message_encoding
    got = {topic for topic, _, _, _ in client.received}
    assert got == set(advertised)  # at least one message of every topic
    in_file = file_messages(tmp_path / "live_src" / "run.mcap")
    for topic, ns, payload, _ in client.received:  # the same messages as the file
        assert payload in in_file[(topic, ns)], (topic, ns)
    # paced at real time: 0.2 s of simulated time takes at least about 0.2 s of wall time
    state = [(ns, wall) for topic, ns, _, wall in client.received if topic == "/analyzer/state"]
    sim_s = (state[-1][0] - state[0][0]) * 1e-9
    assert sim_s == pytest.approx(0.2, abs=0.01)
    assert state[-1][1] - state[0][1] > 0.8 * sim_s


def test_live_view_checks_its_options():
    with pytest.raises(AnalyzerError, match="--speed"):
        LiveView(speed=-1.0)
    with pytest.raises(AnalyzerError, match="--port"):
        LiveView(port=70000)
