"""SIGINT and SIGTERM stop a run after the current step and lose nothing (subprocess tests)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from log_helpers import decoded_messages
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
ANALYZER = [sys.executable, "-m", "analyzer.cli"]


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_finishes_the_step_and_writes_log_and_partial_metrics(tmp_path, sig, code):
    proc = subprocess.Popen(
        [
            *ANALYZER,
            "run",
            "planar_insertion_idv",
            "--quiet",
            "--no-figures",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    mcap = tmp_path / "planar_insertion_idv" / "run.mcap"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if mcap.is_file() and mcap.stat().st_size > 20_000:  # a few batches of steps are in
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be stopped"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err.decode()
    assert signal.Signals(sig).name in err.decode()
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # finished and indexed
        states = sum(1 for _ in reader.iter_messages(topics=["/analyzer/state"]))
    events = [m for _, _, m in decoded_messages(mcap, ["/analyzer/events"])]
    last = events[-1]
    assert last["level"] == 4 and signal.Signals(sig).name in last["message"]  # ERROR
    metrics = json.loads((mcap.parent / "metrics.json").read_text())
    assert metrics["complete"] is False and signal.Signals(sig).name in metrics["stop_reason"]
    assert 0 < metrics["steps"] == states < 20001
