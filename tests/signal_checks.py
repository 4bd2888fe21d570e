"""Checks shared by the signal tests of ``analyzer reproduce`` and ``analyzer sweep``.

A command runs as a subprocess in a process group of its own; :func:`stop` sends it a
signal (to the main process or to the whole group), :func:`check_stopped` reads the run
folder a stop left behind, :func:`check_no_survivors` looks for worker processes left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import psutil
from log_helpers import decoded_messages
from mcap.reader import make_reader

ERROR = 4  # foxglove Log level of an ERROR event
MAX_STEPS = 40001  # more steps than any run of these tests has


def stop(proc: subprocess.Popen, sig: int, *, group: bool) -> str:
    """Send ``sig`` to the process (or its whole group); its stderr once it exited."""
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return err.decode() if isinstance(err, bytes) else err


def wait_until_ready(
    proc: subprocess.Popen, ready: Callable[[], bool], what: str
) -> list[psutil.Process]:
    """Wait (at most 120 s) until ``ready()`` while ``proc`` runs; its child processes then.

    Args:
        what: the command's noun in the failure messages (``reproduce``, ``the sweep``).
    """
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not ready():
        time.sleep(0.05)
    assert proc.poll() is None, f"{what} ended before it could be stopped"
    assert ready(), f"the runs of {what} did not start in time"
    return psutil.Process(proc.pid).children(recursive=True)


def check_stopped(folder: Path, sig: int) -> dict:
    """The run in ``folder`` has an indexed run.mcap whose last event is the ERROR naming
    ``sig``, and a metrics.json that says incomplete, why, and the steps logged.

    Returns:
        The run's metrics.
    """
    with open(folder / "run.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{folder}: run.mcap not indexed"
        states = sum(1 for _ in reader.iter_messages(topics=["/analyzer/state"]))
    events = [m for _, _, m in decoded_messages(folder / "run.mcap", ["/analyzer/events"])]
    last = events[-1]
    assert last["level"] == ERROR and f"run stopped by {sig.name} at t = " in last["message"]
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["complete"] is False and sig.name in metrics["stop_reason"]
    assert 0 < metrics["steps"] == states < MAX_STEPS
    return metrics


def check_no_survivors(children: list[psutil.Process]) -> None:
    """Every process of ``children`` (taken while the command ran) has ended."""
    assert children, "the command started no process"
    _, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, f"processes left alive: {[p.pid for p in alive]}"
