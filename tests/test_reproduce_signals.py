"""SIGINT and SIGTERM stop ``analyzer reproduce`` cleanly, workers included.

Subprocess tests on case files of their own: ``long_*`` run far longer than the tests
wait, so the signal lands mid-run; ``short`` ends in about a second.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from signal_checks import check_no_survivors, check_stopped, stop, wait_until_ready
from test_workers import (
    GRACE_S,
    alive_after,
    check_recoverable,
    logged_a_chunk,
    sigint_twice_while_stuck,
)

from analyzer.errors import ReproductionInterrupted
from analyzer.reproduce import DONE, NOT_RUN, STOPPED, interruption
from analyzer.simulation.loop import stop_requests

ROOT = Path(__file__).resolve().parents[1]
BASE_CASE = ROOT / "cases" / "planar_insertion_idv.toml"
PREVIOUS_REPORT = "# the previous report\n"


def write_case(folder: Path, name: str, duration: float) -> Path:
    """The planar insertion at dt = 5 ms, renamed ``name``, lasting ``duration`` s."""
    text = BASE_CASE.read_text()
    for old, new in [
        ('name = "planar_insertion_idv"', f'name = "{name}"'),
        ("duration = 10.0", f"duration = {duration}"),
        ("dt = 0.0005", "dt = 0.005"),
    ]:
        assert old in text, f"{BASE_CASE} changed: {old!r} not found"
        text = text.replace(old, new)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def start(tmp_path: Path, cases: list[str], jobs: int) -> tuple[subprocess.Popen, Path]:
    """``analyzer reproduce`` of the named cases (``long_*``: 200 s, else 4.8 s) into
    ``tmp_path/out`` (holding a previous REPORT.md), in a process group of its own."""
    files = [write_case(tmp_path, c, 200.0 if c.startswith("long") else 4.8) for c in cases]
    out = tmp_path / "out"
    out.mkdir()
    (out / "REPORT.md").write_text(PREVIOUS_REPORT)
    argv = [sys.executable, "-m", "analyzer.cli", "reproduce", "--cases", *map(str, files)]
    argv += ["--no-refine", "--no-figures", "--quiet", "--out", str(out), "--jobs", str(jobs)]
    proc = subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    return proc, out


def wait_until_running(proc: subprocess.Popen, out: Path, long: list[str], done: list[str]):
    """Wait until each ``long`` case has logged a few batches and each ``done`` case has
    written its metrics.json; returns the process's children (workers) at that point."""

    def ready() -> bool:
        mcaps = [out / c / "run.mcap" for c in long]
        return all(m.is_file() and m.stat().st_size > 20_000 for m in mcaps) and all(
            (out / c / "metrics.json").is_file() for c in done
        )

    return wait_until_ready(proc, ready, "reproduce")


def check_no_report_and_no_survivors(out: Path, children: list[psutil.Process]) -> None:
    assert (out / "REPORT.md").read_text() == PREVIOUS_REPORT
    assert not (out / "reproduce.json").exists()
    check_no_survivors(children)


@pytest.mark.parametrize(
    ("sig", "code", "group"),
    [(signal.SIGTERM, 143, False), (signal.SIGINT, 130, True)],
    ids=["SIGTERM-to-main", "SIGINT-to-group"],
)
def test_pool_stops_its_running_cases_and_starts_no_other(tmp_path, sig, code, group):
    """--jobs 2: both workers are mid-run, ``short`` waits in the queue."""
    proc, out = start(tmp_path, ["long_a", "long_b", "short"], jobs=2)
    children = wait_until_running(proc, out, ["long_a", "long_b"], [])
    err = stop(proc, sig, group=group)
    assert proc.returncode == code, err
    assert f"reproduce stopped by {sig.name}" in err and "not run: short;" in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for name in ("long_a", "long_b"):
        check_stopped(out / name, sig)
    assert not (out / "short").exists(), "a case not started was started"
    check_no_report_and_no_survivors(out, children)


def test_pool_with_an_idle_worker_stops_on_a_group_sigterm(tmp_path):
    """--jobs 2: ``short`` is done and its worker idle when SIGTERM reaches every process."""
    proc, out = start(tmp_path, ["long_a", "short"], jobs=2)
    children = wait_until_running(proc, out, ["long_a"], ["short"])
    err = stop(proc, signal.SIGTERM, group=True)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "not run: none" in err, err
    check_stopped(out / "long_a", signal.SIGTERM)
    assert json.loads((out / "short" / "metrics.json").read_text())["complete"] is True
    check_no_report_and_no_survivors(out, children)


def test_a_second_sigint_kills_the_workers_and_leaves_recoverable_logs(tmp_path):
    """--jobs 2, both workers stuck mid-run (once they logged a whole chunk), ``short``
    queued: Ctrl-C twice ends it at once."""
    proc, out = start(tmp_path, ["long_a", "long_b", "short"], jobs=2)
    logs = [out / name / "run.mcap" for name in ("long_a", "long_b")]
    children = wait_until_ready(proc, lambda: all(map(logged_a_chunk, logs)), "reproduce")
    err = sigint_twice_while_stuck(proc, children)
    assert err.startswith(
        "analyzer: reproduce stopped at once by a second SIGINT, workers killed: killed "
        "mid-run: long_a, long_b; stopped after their current step: none; not run: short;"
    ), err
    for name in ("long_a", "long_b"):
        check_recoverable(out / name / "run.mcap", tmp_path / f"{name}.mcap")
    assert not (out / "short").exists()
    assert (out / "REPORT.md").read_text() == PREVIOUS_REPORT
    assert not alive_after(children, GRACE_S)


@pytest.mark.parametrize(
    ("sig", "code", "group"),
    [(signal.SIGINT, 130, False), (signal.SIGTERM, 143, True)],
    ids=["SIGINT-to-main", "SIGTERM-to-group"],
)
def test_one_process_stops_the_case_and_runs_no_other(tmp_path, sig, code, group):
    proc, out = start(tmp_path, ["long_a", "short"], jobs=1)
    wait_until_running(proc, out, ["long_a"], [])
    err = stop(proc, sig, group=group)
    assert proc.returncode == code, err
    assert f"reproduce stopped by {sig.name}" in err and "not run: short;" in err, err
    check_stopped(out / "long_a", sig)
    assert not (out / "short").exists()
    assert (out / "REPORT.md").read_text() == PREVIOUS_REPORT


def test_nested_stop_requests_share_the_outer_list():
    before = signal.getsignal(signal.SIGTERM)
    with stop_requests() as outer:
        os.kill(os.getpid(), signal.SIGTERM)  # handled at once in the main thread
        with stop_requests() as inner:
            assert inner is outer == [signal.SIGTERM]
        assert signal.getsignal(signal.SIGTERM) is not before  # still the outer block's
    assert signal.getsignal(signal.SIGTERM) is before


def test_interruption_names_the_stopped_and_the_not_run():
    done = {"status": DONE, "label": "a"}
    assert interruption([done], None) is None
    stopped = {"status": STOPPED, "label": "b", "signum": signal.SIGTERM, "t_stop": 1.5}
    skipped = {"status": NOT_RUN, "label": "c (dt/2)"}
    stop = interruption([done, stopped, skipped], None)  # a worker was signalled alone
    assert isinstance(stop, ReproductionInterrupted) and stop.exit_code == 143
    assert (stop.stopped, stop.not_run, stop.t) == ({"b": 1.5}, ("c (dt/2)",), 1.5)
    assert str(stop) == (
        "reproduce stopped by SIGTERM: stopped after their current step: b (t = 1.5 s); "
        "not run: c (dt/2)"
    )
    assert interruption([done], signal.SIGINT).exit_code == 130  # signal after the last run
