"""Sweeps that run: the pool and a LocalCluster give the same rows, resume, exit codes, interrupts.

The runs are the planar insertion shortened to 0.5 s at 500 Hz (250 steps), so a sweep of
four runs takes seconds; the expensive part is starting the worker processes.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import psutil
import pytest
from signal_checks import check_no_survivors, check_stopped

from analyzer.cli import main
from analyzer.log import read_run
from analyzer.sweep import engines, load_spec, run_sweep
from analyzer.sweep.table import is_timing

SHORT = [
    ("duration", (0.5,)),
    ("dt", (0.002,)),
    ("schedule.1.t", (0.2,)),
    ("controller,transition", (["idv", "idv"], ["hqp", "hqp"])),
    ("schedule.1.duration", (0.05, 0.1)),
]
SHORT_ARGS = [
    "--set=duration=0.5",
    "--set=schedule.1.t=0.2",
    "--set=schedule.1.duration=0.05",
]


def short_spec(**extra):
    return load_spec("planar_insertion_idv", [*SHORT, *extra.items()])


def comparable(row):
    return {k: v for k, v in row.items() if not is_timing(k)}


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    return run_sweep(short_spec(), out, jobs=2, progress=False)


def test_pool_rows_files_and_report(pool_sweep):
    res = pool_sweep
    assert res.exit_code == 0 and res.ran == 4 and res.kept == 0 and not res.interrupted
    rows = res.rows
    assert [r["status"] for r in rows] == ["ok"] * 4
    with (res.sweep_dir / "sweep.csv").open() as f:
        table = list(csv.DictReader(f))
    head = next(csv.reader((res.sweep_dir / "sweep.csv").open()))
    keys = ["duration", "dt", "schedule.1.t", "controller", "transition", "schedule.1.duration"]
    assert head[: 3 + len(keys) + 1] == ["run", *keys, "status", "error", "run_dir"]
    for column in (
        "steps",
        "failed_steps.count",
        "continuity.max_command_jump",
        "continuity.jump_ratio",
        "timing.median_s",
        "priority_violation.ee.max",
        "sweep.window_max_jump",
    ):
        assert column in head
    assert [r["run"] for r in table] == [r["run"] for r in rows]
    assert [r["controller"] for r in table] == ["idv", "idv", "hqp", "hqp"]
    assert all(int(r["steps"]) == 251 for r in table)
    doc = json.loads((res.sweep_dir / "sweep.json").read_text())
    assert doc["rows"] == [dict(r) for r in rows] and doc["columns"] == head
    for r in rows:
        run_dir = res.sweep_dir / r["run_dir"]
        assert (run_dir / "run.mcap").is_file() and (run_dir / "metrics.json").is_file()
        assert not list(run_dir.glob("*.png"))
        logged = read_run(run_dir / "run.mcap").case
        assert logged["schedule"][1]["duration"] == r["schedule.1.duration"]
        assert logged["controller"] == r["controller"] and logged["dt"] == 0.002
        metrics = json.loads((run_dir / "metrics.json").read_text())
        assert metrics["continuity"]["jump_ratio"] == r["continuity.jump_ratio"]
        events = metrics["continuity"]["events"]
        assert r["sweep.window_max_jump"] == max(e["max_jump"] for e in events)
    # the longer transition gives the smaller in-window jump, for both methods
    for a, b in ((rows[0], rows[1]), (rows[2], rows[3])):
        assert b["sweep.window_max_jump"] < a["sweep.window_max_jump"]
    md = (res.sweep_dir / "SWEEP.md").read_text()
    assert "## Table" in md and rows[0]["run"] in md
    assert "![schedule.1.duration](schedule.1.duration.png)" in md
    assert (res.sweep_dir / "schedule.1.duration.png").stat().st_size > 10_000


def test_run_folder_matches_analyzer_run(pool_sweep, tmp_path):
    """metrics.json of a sweep run == that of `analyzer run` on the same case (timings aside)."""
    from analyzer.simulation import run_case

    row = pool_sweep.rows[2]
    spec = short_spec()
    case = spec.case.with_values({k: row[k] for k in spec.keys})
    direct = run_case(case, tmp_path, progress=False, figures=False)
    ours = json.loads((pool_sweep.sweep_dir / row["run_dir"] / "metrics.json").read_text())
    theirs = json.loads((direct.out_dir / "metrics.json").read_text())
    drop = ("timing", "wall_time_s", "log_time_s", "environment")
    assert {k: v for k, v in ours.items() if k not in drop} == {
        k: v for k, v in theirs.items() if k not in drop
    }


@pytest.mark.slow
def test_local_cluster_rows_equal_pool_rows(pool_sweep, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        res = run_sweep(short_spec(), tmp_path, scheduler=cluster, progress=False)
    assert res.exit_code == 0 and len(res.rows) == 4
    assert [comparable(r) for r in res.rows] == [comparable(r) for r in pool_sweep.rows]
    assert any(is_timing(k) for k in pool_sweep.rows[0])


def test_resume_runs_only_missing_or_failed_rows(tmp_path):
    spec = short_spec()
    first = run_sweep(spec, tmp_path, jobs=1, progress=False, report=False)
    assert first.ran == 4
    files = {r["run"]: tmp_path / spec.name / r["run_dir"] / "metrics.json" for r in first.rows}
    stamps = {k: p.stat().st_mtime_ns for k, p in files.items()}
    again = run_sweep(spec, tmp_path, jobs=1, resume=True, progress=False, report=False)
    assert (again.ran, again.kept) == (0, 4)
    assert {k: p.stat().st_mtime_ns for k, p in files.items()} == stamps
    # one failed row and one missing row: only those two run again
    doc_path = tmp_path / spec.name / "sweep.json"
    doc = json.loads(doc_path.read_text())
    failed, missing = doc["rows"][1]["run"], doc["rows"][3]["run"]
    doc["rows"][1] = {**doc["rows"][1], "status": "error", "error": "boom"}
    del doc["rows"][3]
    doc_path.write_text(json.dumps(doc))
    third = run_sweep(spec, tmp_path, jobs=1, resume=True, progress=False, report=False)
    assert (third.ran, third.kept, third.exit_code) == (2, 2, 0)
    for run, p in files.items():
        changed = p.stat().st_mtime_ns != stamps[run]
        assert changed == (run in (failed, missing))
    assert [comparable(r) for r in third.rows] == [comparable(r) for r in first.rows]


def test_bad_spec_exits_2_and_creates_no_folder(tmp_path, capsys):
    for bad, words in (
        ("--set=tasks.link3.gain=1.0,2.0", ["tasks.link3.gain", "closest: link2"]),
        ("--set=schedule.1.duration=0.1,-1", ["schedule.1.duration", "combination", "-1"]),
        ("--set=tasks.ee.gain=1.0,fast", ["tasks.ee.gain", "fast", "tasks[0].gain"]),
        ("--set=dt", ["--set", "KEY=V1"]),
    ):
        code = main(["sweep", "planar_insertion_idv", bad, "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip()
        assert code == 2, bad
        assert err.startswith("analyzer: error:") and "\n" not in err
        for w in words:
            assert w in err, (bad, err)
        assert not (tmp_path / "o").exists()


def test_an_error_row_exits_1_and_the_others_still_run(tmp_path, monkeypatch, capsys):
    """A run that raises is an `error` row; --no-logs keeps only metrics.json."""
    prepare, run_prepared = engines.run_loop()

    def flaky(setup, out_root, **kw):
        if setup.case.schedule[1].duration == 0.05:
            raise RuntimeError("injected failure")
        return run_prepared(setup, out_root, **kw)

    monkeypatch.setattr(engines, "run_loop", lambda: (prepare, flaky))
    argv = ["sweep", "planar_insertion_idv", *SHORT_ARGS[:2], "--set=dt=0.002"]
    argv += ["--set=schedule.1.duration=0.05,0.1", "--out", str(tmp_path), "--jobs", "1"]
    code = main([*argv, "--no-logs", "--quiet"])
    assert code == 1
    rows = json.loads((tmp_path / "planar_insertion_idv" / "sweep.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["error", "ok"]
    assert rows[0]["error"] == "RuntimeError: injected failure"
    ok_dir = tmp_path / "planar_insertion_idv" / rows[1]["run_dir"]
    assert sorted(p.name for p in ok_dir.iterdir()) == ["metrics.json"]
    assert not list((tmp_path / "planar_insertion_idv").glob(".tmp-run-*"))
    monkeypatch.setattr(engines, "run_loop", lambda: (prepare, run_prepared))
    assert main([*argv, "--no-logs", "--quiet", "--resume"]) == 0


def test_sigterm_keeps_finished_rows_and_resume_completes(tmp_path):
    """SIGTERM to the main of a pool sweep of six short runs once a row is written: exit
    143, the finished rows are ok, the runs in progress stopped (error rows, their files
    written), the others never started; --resume runs exactly those and keeps the rest."""
    argv = [sys.executable, "-m", "analyzer.cli", "sweep", "planar_insertion_idv"]
    argv += [*SHORT_ARGS[:2], "--set=dt=0.002", "--set=schedule.1.duration=0.05,0.1,0.15"]
    argv += ["--set=tasks.ee.gain=4.0,5.0", "--out", str(tmp_path), "--jobs", "2"]
    sweep_dir = tmp_path / "planar_insertion_idv"
    proc = subprocess.Popen(
        [*argv, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if len(json.loads((sweep_dir / "sweep.json").read_text())["rows"]) >= 1:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, err
    assert err.startswith("analyzer: sweep stopped by SIGTERM: "), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    rows = json.loads((sweep_dir / "sweep.json").read_text())["rows"]
    with (sweep_dir / "sweep.csv").open() as f:
        assert [r["run"] for r in csv.DictReader(f)] == [r["run"] for r in rows]
    done = [r for r in rows if r["status"] == "ok"]
    assert done and len(rows) < 6, rows
    for r in rows:
        if r["status"] != "ok":
            assert "stopped by SIGTERM at t = " in r["error"], r
            check_stopped(sweep_dir / r["run_dir"], signal.SIGTERM)
    started = {p.name for p in (sweep_dir / "runs").iterdir()}
    assert started == {r["run"] for r in rows}, "a run without a row was started"
    assert not (sweep_dir / "SWEEP.md").exists()
    check_no_survivors(children)
    metrics = {r["run"]: sweep_dir / r["run_dir"] / "metrics.json" for r in done}
    stamps = {run: path.stat().st_mtime_ns for run, path in metrics.items()}
    res = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{6 - len(done)} runs in " in res.stdout, res.stdout
    assert f"({len(done)} kept), 0 errors" in res.stdout, res.stdout
    rows = {r["run"]: r for r in json.loads((sweep_dir / "sweep.json").read_text())["rows"]}
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows.values())
    assert {run: path.stat().st_mtime_ns for run, path in metrics.items()} == stamps
