"""Pool workers die with the process that started them; a second SIGINT kills them at once.

Subprocess tests of :func:`analyzer.workers.die_with_parent` (a parent that starts one
worker-like child, then is SIGKILLed), and :func:`analyzer.workers.run_stoppable` on calls
that sleep far longer than the tests wait (so only a kill ends them), with the stop
requests appended from a timer thread as the main's signal handler would.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from signal_checks import stop

from analyzer.errors import ReproductionInterrupted
from analyzer.log.reader import RECORD_ERRORS
from analyzer.log.recover import recover
from analyzer.workers import (
    DONE,
    KILLED,
    NOT_RUN,
    ORPHAN_EXIT,
    STOPPED,
    batch_stop,
    killed_by,
    mark_killed,
    run_stoppable,
    stops_at_once,
)

ROOT = Path(__file__).resolve().parents[1]
GRACE_S = 5.0  # s a worker may take to end once its parent is gone (measured: < 1 s)
CHILD = """
import sys, time
from analyzer import workers
if sys.argv[2] == "watch":  # as where prctl is unavailable
    workers._kill_me_with_parent = lambda: False
print(workers.die_with_parent(int(sys.argv[1])), flush=True)
time.sleep(60)
"""
PARENT = """
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid()), sys.argv[2]])
print(child.pid, flush=True)
time.sleep(60)
"""


def alive_after(procs: list[psutil.Process], timeout_s: float) -> list[psutil.Process]:
    """The processes of ``procs`` still running after at most ``timeout_s`` s (a zombie has
    ended: an orphan's new parent may never reap it)."""

    def running(p: psutil.Process) -> bool:
        try:
            return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False

    deadline = time.monotonic() + timeout_s
    while (alive := [p for p in procs if running(p)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive


@pytest.mark.parametrize("how", ["prctl", "watch"])
def test_a_worker_dies_when_its_parent_is_killed(how):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, CHILD, how], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        child = psutil.Process(int(parent.stdout.readline()))
        assert parent.stdout.readline().strip() == how  # the child's line: it is guarded
        assert child.ppid() == parent.pid
        parent.kill()
        parent.wait()
        assert not alive_after([child], GRACE_S), f"the {how} child outlived its parent"
    finally:
        parent.kill()
        parent.communicate()


def test_a_worker_whose_parent_died_before_the_request_exits_at_once():
    """A process is never its own parent: as if the parent had died before prctl."""
    code = "import os; from analyzer.workers import die_with_parent; die_with_parent(os.getpid())"
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60)
    assert res.returncode == ORPHAN_EXIT


def test_a_second_sigint_only_is_an_immediate_stop():
    assert not stops_at_once([])
    assert not stops_at_once([signal.SIGINT])
    assert not stops_at_once([signal.SIGTERM, signal.SIGTERM])
    assert stops_at_once([signal.SIGINT, signal.SIGINT])
    assert stops_at_once([signal.SIGTERM, signal.SIGINT])


def pool_workers(procs: list[psutil.Process] | None = None) -> list[psutil.Process]:
    """The pool workers among ``procs`` (default: this process's children), not the
    resource tracker."""
    workers = []
    for proc in psutil.Process().children() if procs is None else procs:
        try:
            if "spawn_main" in " ".join(proc.cmdline()):
                workers.append(proc)
        except psutil.Error:  # ended meanwhile
            pass
    return workers


def sigint_twice_while_stuck(proc: subprocess.Popen, children: list[psutil.Process]) -> str:
    """Suspend the pool workers among ``children`` of the batch ``proc`` (as if stuck in a
    long step: no graceful stop can end them), Ctrl-C its process group, check it waits,
    Ctrl-C again; checks it exited within :data:`GRACE_S` s of the second, with 130.

    Returns:
        Its stderr.
    """
    workers = pool_workers(children)
    assert len(workers) == 2, children
    for worker in workers:
        worker.suspend()
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(1.0)
    assert proc.poll() is None, "the batch did not wait for its runs after one SIGINT"
    start = time.monotonic()
    err = stop(proc, signal.SIGINT, group=True)
    assert time.monotonic() - start < GRACE_S, "the second SIGINT did not end it at once"
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def logged_a_chunk(mcap: Path) -> bool:
    """``mcap`` holds a whole chunk of messages (the writer streams the chunk it fills,
    which is unreadable until it is finished)."""
    try:
        with open(mcap, "rb") as f:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    return True
    except (OSError, *RECORD_ERRORS):
        pass
    return False


def check_recoverable(mcap: Path, target: Path) -> None:
    """``mcap``, the log of a killed run (no index, no metrics.json beside it), has whole
    steps ``analyzer recover`` writes to the indexed ``target``."""
    assert mcap.is_file() and not (mcap.parent / "metrics.json").exists()
    rec = recover(mcap, target)
    assert not rec.complete and rec.messages["/analyzer/state"] > 0, rec
    with open(target, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        states = sum(1 for _ in reader.iter_messages(topics=["/analyzer/state"]))
    assert states == rec.messages["/analyzer/state"]


def sigint_twice(stop: list[int], seen: dict) -> None:
    """Timer thread: once two workers run, a SIGINT stop request, a second one 1 s later
    (as the handler of :func:`analyzer.simulation.signals.stop_requests` records them);
    ``seen``: the workers, and whether they were alive before the second."""
    deadline = time.monotonic() + 30
    while len(workers := pool_workers()) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    stop.append(signal.SIGINT)
    time.sleep(1.0)
    seen["workers"] = workers
    seen["alive after one"] = len(alive_after(workers, 0)) == len(workers) == 2
    stop.append(signal.SIGINT)


def test_a_second_sigint_kills_the_workers_and_cancels_the_waiting_calls():
    """Two workers sleep 60 s each (calls that never look at their stop requests, as ones
    stuck in a long step), a third call waits: the first SIGINT cancels it and waits for
    the two, the second kills them."""
    stop: list[int] = []
    seen: dict = {}
    timer = threading.Thread(target=sigint_twice, args=(stop, seen), daemon=True)
    start = time.monotonic()
    timer.start()
    ended = {a[0]: f for a, f in run_stoppable(time.sleep, [(60.0,), (60.5,), (0.1,)], 2, stop)}
    assert time.monotonic() - start < 30
    timer.join()
    assert seen["alive after one"], "the first SIGINT killed a worker"
    assert not alive_after(seen["workers"], 0)  # killed and reaped when the generator ends
    assert sorted(ended) == [0.1, 60.0, 60.5]
    assert killed_by(ended[60.0]) == killed_by(ended[60.5]) == signal.SIGINT
    assert "second SIGINT" in str(ended[60.0].exception())
    assert ended[0.1].cancelled() and killed_by(ended[0.1]) is None


def test_a_killed_batch_says_it_stopped_at_once():
    outcomes = [
        {"status": DONE, "label": "a"},
        {"status": STOPPED, "label": "b", "signum": signal.SIGTERM, "t_stop": 1.5},
        {"status": KILLED, "label": "c", "signum": signal.SIGINT},
        {"status": NOT_RUN, "label": "d"},
    ]
    signum, stopped, not_run = batch_stop(outcomes, signal.SIGTERM)
    assert (signum, stopped, not_run) == (signal.SIGTERM, {"b": 1.5}, ["d"])  # c in neither
    stop = mark_killed(ReproductionInterrupted(signum, stopped, not_run), outcomes)
    assert isinstance(stop, ReproductionInterrupted) and stop.killed == ("c",)
    assert stop.exit_code == 130  # the signal of the immediate stop, not the first one
    assert str(stop) == (
        "reproduce stopped at once by a second SIGINT, workers killed: killed mid-run: c; "
        "stopped after their current step: b (t = 1.5 s); not run: d"
    )
    assert "analyzer recover" in stop.outcome and "REPORT.md" in stop.outcome
    graceful = ReproductionInterrupted(signal.SIGTERM, {"b": 1.5}, ["d"])
    text, outcome = str(graceful), graceful.outcome
    assert mark_killed(graceful, outcomes[:2]) is graceful and graceful.killed == ()
    assert (str(graceful), graceful.outcome, graceful.exit_code) == (text, outcome, 143)
