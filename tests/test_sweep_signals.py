"""SIGINT and SIGTERM stop ``analyzer sweep`` cleanly, workers included; ``--resume`` then
runs exactly the stopped and the not-run rows.

Subprocess sweeps of the planar insertion at dt = 5 ms: a signal is sent once the
runs of ``duration`` 12 or 12.5 s (2400 or 2500 steps, 2.5 to 4 s each) have written
their first batches (about 1000 steps), so it lands mid-run; the short runs end at once.
"""

from __future__ import annotations

import csv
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

from analyzer.errors import SweepInterrupted
from analyzer.sweep import expand, load_spec, parse_set, run_sweep, runner

ROOT = Path(__file__).resolve().parents[1]
CASE = "planar_insertion_idv"
BASE_SETS = ["dt=0.005", "schedule.1.t=0.2"]
LONG_ENOUGH = 20_000  # bytes of run.mcap: its first batches are written (6.5 kB before)


def run_ids(durations: str) -> list[str]:
    """The run ids of the sweep of ``durations`` (as ``--set duration=...`` gives them)."""
    spec = load_spec(CASE, [parse_set(s) for s in [*BASE_SETS, f"duration={durations}"]])
    return [c.run for c in expand(spec)]


def sweep_argv(out: Path, durations: str, jobs: int) -> list[str]:
    """The command line of the sweep of ``durations`` into ``out`` on ``jobs`` workers."""
    sets = [f"--set={s}" for s in [*BASE_SETS, f"duration={durations}"]]
    argv = [sys.executable, "-m", "analyzer.cli", "sweep", CASE, *sets, "--out", str(out)]
    return [*argv, "--jobs", str(jobs)]


def start(out: Path, durations: str, jobs: int) -> subprocess.Popen:
    """``analyzer sweep`` in a process group of its own (so a group signal reaches only it)."""
    return subprocess.Popen(
        [*sweep_argv(out, durations, jobs), "--quiet"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def wait_until_running(
    proc: subprocess.Popen, sweep_dir: Path, running: list[str], finished: list[str]
) -> list[psutil.Process]:
    """Wait until the runs ``running`` have logged a few batches (and not ended) and the
    runs ``finished`` have their row; returns the sweep's child processes then."""

    def ready() -> bool:
        folders = [sweep_dir / "runs" / r / CASE for r in running]
        logging = all(
            (f / "run.mcap").is_file()
            and (f / "run.mcap").stat().st_size > LONG_ENOUGH
            and not (f / "metrics.json").exists()
            for f in folders
        )
        return logging and set(finished) <= set(table_rows(sweep_dir))

    return wait_until_ready(proc, ready, "the sweep")


def table_rows(sweep_dir: Path) -> dict[str, dict]:
    """The rows of sweep.json by run id ({} before the file exists or while it is replaced)."""
    try:
        return {r["run"]: r for r in json.loads((sweep_dir / "sweep.json").read_text())["rows"]}
    except (OSError, ValueError, KeyError):
        return {}


def check_table(sweep_dir: Path, ok: list[str], stopped: list[str], sig: int) -> None:
    """sweep.json and sweep.csv hold exactly the ``ok`` rows and the ``stopped`` ones (an
    error naming the signal); the stopped runs' files are those of a stopped run."""
    rows = table_rows(sweep_dir)
    assert sorted(rows) == sorted(ok + stopped)
    with (sweep_dir / "sweep.csv").open() as f:
        assert sorted(r["run"] for r in csv.DictReader(f)) == sorted(rows)
    for run in ok:
        assert rows[run]["status"] == "ok"
    for run in stopped:
        row = rows[run]
        assert row["status"] == "error" and f"stopped by {sig.name} at t = " in row["error"]
        metrics = check_stopped(sweep_dir / row["run_dir"], sig)
        assert f"steps logged: {metrics['steps']} " in row["error"]
    assert not (sweep_dir / "SWEEP.md").exists() and not list(sweep_dir.glob("*.png"))


def check_message(err: str, sig: int, stopped: list[str], not_run: list[str]) -> None:
    """One stderr line naming the signal, the runs stopped and the runs not run."""
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"analyzer: sweep stopped by {sig.name}: "), err
    for run in stopped:
        assert f"{run} (t = " in err, err
    assert f"not run: {', '.join(not_run) or 'none'};" in err, err


def resume(out: Path, durations: str, jobs: int) -> subprocess.CompletedProcess:
    argv = [*sweep_argv(out, durations, jobs), "--resume"]
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(
    ("sig", "code", "group", "then_resume"),
    [(signal.SIGTERM, 143, False, True), (signal.SIGINT, 130, True, False)],
    ids=["SIGTERM-to-main", "SIGINT-to-group"],
)
def test_pool_stops_its_runs_starts_no_other_and_resume_runs_the_rest(
    tmp_path, sig, code, group, then_resume
):
    """--jobs 2: a short run is done, two long runs are mid-way, a short one waits in the
    queue (resume: the two long runs again, side by side, and the short one)."""
    durations = "0.4,12.0,12.5,0.5"
    short, long_a, long_b, queued = run_ids(durations)
    sweep_dir = tmp_path / CASE
    proc = start(tmp_path, durations, jobs=2)
    children = wait_until_running(proc, sweep_dir, [long_a, long_b], [short])
    err = stop(proc, sig, group=group)
    assert proc.returncode == code, err
    check_message(err, sig, [long_a, long_b], [queued])
    check_table(sweep_dir, [short], [long_a, long_b], sig)
    assert not (sweep_dir / "runs" / queued).exists(), "a run not started was started"
    check_no_survivors(children)
    if not then_resume:
        return
    kept = sweep_dir / "runs" / short / CASE / "metrics.json"
    stamp = kept.stat().st_mtime_ns
    res = resume(tmp_path, durations, jobs=2)
    assert res.returncode == 0, res.stderr
    assert f"{CASE}: 3 runs in " in res.stdout and "(1 kept), 0 errors" in res.stdout, res.stdout
    assert kept.stat().st_mtime_ns == stamp, "a finished run was run again"
    rows = table_rows(sweep_dir)
    assert sorted(rows) == sorted([short, long_a, long_b, queued])
    for row in rows.values():
        assert row["status"] == "ok", row
        assert json.loads((sweep_dir / row["run_dir"] / "metrics.json").read_text())["complete"]
    assert (sweep_dir / "SWEEP.md").is_file()


def test_a_killed_sweep_leaves_no_worker(tmp_path):
    """SIGKILL to the sweep (a batch system's hard kill) mid-run: its two workers and the
    resource tracker end within GRACE_S s (before: alive, idle, deaf to SIGTERM)."""
    durations = "12.0,12.5"
    proc = start(tmp_path, durations, jobs=2)
    children = wait_until_running(proc, tmp_path / CASE, run_ids(durations), [])
    assert len(children) == 3, children  # two workers and the resource tracker
    proc.kill()
    proc.communicate()
    assert not alive_after(children, GRACE_S), "processes outlived the killed sweep"


def test_a_second_sigint_kills_the_workers_and_leaves_recoverable_logs(tmp_path):
    """--jobs 2, both workers stuck mid-run (once they logged a whole chunk), a run queued:
    Ctrl-C twice ends the sweep at once; the two runs are error rows with a truncated
    run.mcap analyzer recover reads (runs of 60 s: they would take about 15 s)."""
    durations = "60.0,60.5,0.5"
    long_a, long_b, queued = run_ids(durations)
    sweep_dir = tmp_path / CASE
    proc = start(tmp_path, durations, jobs=2)
    logs = [sweep_dir / "runs" / r / CASE / "run.mcap" for r in (long_a, long_b)]
    children = wait_until_ready(proc, lambda: all(map(logged_a_chunk, logs)), "the sweep")
    err = sigint_twice_while_stuck(proc, children)
    assert err.startswith(
        f"analyzer: sweep stopped at once by a second SIGINT, workers killed: killed mid-run: "
        f"{long_a}, {long_b}; stopped after their current step: none; not run: {queued};"
    ), err
    assert "analyzer recover" in err, err
    rows = table_rows(sweep_dir)
    assert sorted(rows) == [long_a, long_b]
    for run, row in rows.items():
        assert row["status"] == "error" and "killed at once by a second SIGINT" in row["error"]
        check_recoverable(sweep_dir / row["run_dir"] / "run.mcap", tmp_path / f"{run}.mcap")
    assert not (sweep_dir / "runs" / queued).exists() and not (sweep_dir / "SWEEP.md").exists()
    assert not alive_after(children, GRACE_S)


def test_one_process_stops_its_run_and_starts_no_other(tmp_path):
    """--jobs 1, SIGINT to the whole group (Ctrl-C)."""
    durations = "12.0,0.4"
    running, queued = run_ids(durations)
    sweep_dir = tmp_path / CASE
    proc = start(tmp_path, durations, jobs=1)
    wait_until_running(proc, sweep_dir, [running], [])
    err = stop(proc, signal.SIGINT, group=True)
    assert proc.returncode == 130, err
    check_message(err, signal.SIGINT, [running], [queued])
    check_table(sweep_dir, [], [running], signal.SIGINT)
    assert not (sweep_dir / "runs" / queued).exists()


def test_dask_cancels_the_runs_not_finished(tmp_path, monkeypatch):
    """A SIGTERM to this process after the first row: the Dask futures not finished are
    cancelled, the row stays, no SWEEP.md, exit 143 (in-process cluster, one thread)."""
    from distributed import LocalCluster

    spec = load_spec(CASE, [parse_set(s) for s in [*BASE_SETS, "duration=0.4,0.5,3.0"]])
    runs = [c.run for c in expand(spec)]
    write_table = runner.write_table

    def signal_after_the_first_row(sweep_dir, header, keys, rows):
        if rows and not getattr(signal_after_the_first_row, "sent", False):
            signal_after_the_first_row.sent = True
            os.kill(os.getpid(), signal.SIGTERM)  # caught by run_sweep's stop requests
        return write_table(sweep_dir, header, keys, rows)

    monkeypatch.setattr(runner, "write_table", signal_after_the_first_row)
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        res = run_sweep(spec, tmp_path, scheduler=cluster, progress=False)
    assert res.exit_code == 143 and isinstance(res.stop, SweepInterrupted)
    done = [r["run"] for r in res.rows]  # the first, or the first two if they ended together
    assert done == runs[: len(done)] and all(r["status"] == "ok" for r in res.rows)
    cancelled = runs[len(done) :]
    assert cancelled and res.stop.engine == "dask" and res.stop.not_run == tuple(cancelled)
    assert f"cancelled on the Dask cluster: {', '.join(cancelled)}" in str(res.stop)
    assert "is not interrupted" in res.stop.outcome
    assert not (res.sweep_dir / "SWEEP.md").exists()
