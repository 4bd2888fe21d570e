"""A sweep against a real `dask scheduler` + `dask worker` pair started as subprocesses.

Both listen on 127.0.0.1 on a free port, every wait is bounded and both processes are
always terminated. The rows must equal those of the sequential engine (timings aside).
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analyzer.cli import main
from analyzer.sweep import load_spec, run_sweep
from analyzer.sweep.engines import wait_for_workers
from analyzer.sweep.table import is_timing, read_rows

DASK = Path(sys.executable).parent / "dask"
GRID = [
    ("duration", (0.5,)),
    ("dt", (0.002,)),
    ("schedule.1.t", (0.2,)),
    ("schedule.1.duration", (0.05, 0.1)),
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=15)


@pytest.mark.slow
@pytest.mark.skipif(not (DASK.is_file() or shutil.which("dask")), reason="dask CLI missing")
def test_scheduler_and_worker_subprocesses(tmp_path):
    dask = str(DASK) if DASK.is_file() else "dask"
    address = f"tcp://127.0.0.1:{free_port()}"
    log = (tmp_path / "scheduler.log").open("w"), (tmp_path / "worker.log").open("w")
    host, port = address.removeprefix("tcp://").split(":")
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", host, "--port", port, "--no-dashboard"],
        stdout=log[0],
        stderr=subprocess.STDOUT,
    )
    worker = None
    try:
        time.sleep(0.5)
        worker = subprocess.Popen(
            [dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
            stdout=log[1],
            stderr=subprocess.STDOUT,
        )
        wait_for_workers(address, 1, timeout_s=60)
        out = tmp_path / "dask"
        argv = ["sweep", "planar_insertion_idv", "--out", str(out), "--scheduler", address]
        argv += [f"--set={k}={','.join(map(str, v))}" for k, v in GRID]
        assert main([*argv, "--quiet"]) == 0
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                stop(proc)
        for f in log:
            f.close()
    dask_rows = read_rows(out / "planar_insertion_idv")
    local = run_sweep(load_spec("planar_insertion_idv", GRID), tmp_path / "seq", jobs=1)
    assert len(dask_rows) == 2 and all(r["status"] == "ok" for r in dask_rows.values())
    for row in local.rows:
        theirs = dask_rows[row["run"]]
        assert {k: v for k, v in theirs.items() if not is_timing(k)} == {
            k: v for k, v in row.items() if not is_timing(k)
        }
        assert (out / "planar_insertion_idv" / theirs["run_dir"] / "run.mcap").is_file()
