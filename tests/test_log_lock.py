"""analyzer.log.lock: one writer per run folder, across threads and processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from analyzer.errors import AnalyzerError
from analyzer.log.lock import LOCK_NAME, FolderLockedError, run_folder_lock

HOLDER = """
import sys
from analyzer.log.lock import run_folder_lock
with run_folder_lock(sys.argv[1]):
    print("locked", flush=True)
    sys.stdin.read()  # hold until the parent closes stdin (or kills us)
print("released", flush=True)
"""


def start_holder(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_lock_holds_the_pid_and_is_removed_on_release(tmp_path):
    folder = tmp_path / "out" / "case"
    with run_folder_lock(folder) as lock:
        assert lock == folder / LOCK_NAME
        assert lock.read_text().strip() == str(os.getpid())
    assert not lock.exists()
    with run_folder_lock(folder):  # reusable after release
        pass


def test_second_holder_in_another_thread_is_refused(tmp_path):
    folder = tmp_path / "case"
    got: list[BaseException] = []
    with run_folder_lock(folder):
        t = threading.Thread(target=lambda: got.append(_try_lock(folder)))
        t.start()
        t.join()
    assert len(got) == 1 and isinstance(got[0], FolderLockedError)
    assert isinstance(got[0], AnalyzerError)
    assert str(got[0]) == (
        f"{folder} is being written by another analyzer process (pid {os.getpid()})"
    )


def _try_lock(folder: Path) -> BaseException | None:
    try:
        with run_folder_lock(folder):
            return None
    except BaseException as exc:
        return exc


def test_second_process_is_refused_and_touches_nothing(tmp_path):
    folder = tmp_path / "case"
    folder.mkdir()
    mcap = folder / "run.mcap"
    mcap.write_bytes(b"being written by the holder")
    holder = start_holder(folder)
    try:
        before = {p.name: p.read_bytes() for p in folder.iterdir()}
        with pytest.raises(FolderLockedError) as info, run_folder_lock(folder):
            mcap.write_bytes(b"must not happen")
        assert info.value.pid == holder.pid
        assert f"(pid {holder.pid})" in str(info.value) and str(folder) in str(info.value)
        assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    finally:
        holder.communicate("", timeout=30)
    assert holder.returncode == 0
    with run_folder_lock(folder):
        pass
    assert mcap.read_bytes() == b"being written by the holder"


def test_a_killed_holder_releases_the_lock(tmp_path):
    folder = tmp_path / "case"
    holder = start_holder(folder)
    with pytest.raises(FolderLockedError), run_folder_lock(folder):
        pass
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    assert (folder / LOCK_NAME).exists()  # a stale file is left behind ...
    with run_folder_lock(folder) as lock:  # ... and does not block the next run
        assert lock.read_text().strip() == str(os.getpid())


def test_contending_threads_never_hold_the_lock_together(tmp_path):
    folder = tmp_path / "case"
    holders = 0
    peak = 0
    wins = 0
    refusals = 0
    guard = threading.Lock()
    start = threading.Barrier(4)

    def worker() -> None:
        nonlocal holders, peak, wins, refusals
        start.wait()
        deadline = time.monotonic() + 1.0  # s
        while time.monotonic() < deadline:
            try:
                with run_folder_lock(folder):
                    with guard:
                        holders += 1
                        peak = max(peak, holders)
                        wins += 1
                    time.sleep(0.0005)
                    with guard:
                        holders -= 1
            except FolderLockedError:
                with guard:
                    refusals += 1

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    print(f"lock contention: {wins} acquisitions, {refusals} refusals")
    assert wins > 0 and refusals > 0
    assert peak == 1
