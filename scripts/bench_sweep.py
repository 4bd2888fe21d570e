"""Benchmark of the sweep engines: sequential, process pool (2 jobs), 2-worker LocalCluster.

One command regenerates ``results/BENCH_SWEEP.md`` and prints its table::

    python scripts/bench_sweep.py [--runs 8] [--duration 10] [--out results/BENCH_SWEEP.md]

The sweep is the Lee 2012 planar insertion (IDV) at 2 kHz, ``--runs`` transition durations
(one run each, ``--duration`` s simulated). Every engine runs the same sweep into its own
temporary folder (logs kept, as by default). The wall time of an engine is the dispatch of
``run_sweep`` (validation and the compile cache excluded, both done before): for the pool
it includes starting its worker processes; the LocalCluster is started before and its start
time is printed apart (a cluster is normally up before a sweep), but its workers import the
analyzer on their first run, inside the measured time.

    speed-up            = T_sequential / T_engine
    per-run overhead_ms = (T_engine * workers - T_sequential) / runs * 1000

i.e. the process-time an engine spends beyond the sequential work, per run (start-up,
pickling, scheduling, imports of the workers); 0 for the sequential engine by definition.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analyzer.report.markdown import table  # noqa: E402
from analyzer.sweep import load_spec, run_sweep  # noqa: E402

WORKERS = 2


def spec(runs: int, duration: float):
    """The benchmark sweep: ``runs`` transition durations of the planar IDV insertion."""
    durations = tuple(round(0.1 + 0.1 * i, 3) for i in range(runs))
    return load_spec(
        "planar_insertion_idv",
        [("duration", (duration,)), ("schedule.1.duration", durations)],
        name="bench_sweep",
    )


def timed(engine: str, runs: int, duration: float) -> tuple[float, float]:
    """(dispatch wall time in s, cluster start time in s) of one engine."""
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        s = spec(runs, duration)
        if engine == "sequential":
            res = run_sweep(s, Path(tmp), jobs=1, progress=False, report=False)
            start_s = 0.0
        elif engine == "pool":
            res = run_sweep(s, Path(tmp), jobs=WORKERS, progress=False, report=False)
            start_s = 0.0
        else:
            from distributed import LocalCluster

            t0 = time.perf_counter()
            with LocalCluster(
                n_workers=WORKERS, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster:
                start_s = time.perf_counter() - t0
                res = run_sweep(s, Path(tmp), scheduler=cluster, progress=False, report=False)
        bad = [r for r in res.rows if r.get("status") != "ok"]
        if bad or len(res.rows) != runs:
            raise SystemExit(f"{engine}: {len(bad)} failed rows: {bad[:1]}")
        return res.wall_time_s, start_s


HEADER = ("engine", "workers", "wall time [s]", "speed-up", "per-run overhead [ms]", "start [s]")


def main() -> int:
    """Run the three engines and write the Markdown table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs in the sweep (>= 8)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "BENCH_SWEEP.md")
    args = ap.parse_args()
    import logging

    logging.getLogger("distributed").setLevel(logging.WARNING)
    results = {}
    for engine in ("sequential", "pool", "dask"):
        results[engine] = timed(engine, args.runs, args.duration)
        print(f"{engine}: {results[engine][0]:.1f} s", file=sys.stderr)
    seq = results["sequential"][0]
    rows = []
    for engine, label in (
        ("sequential", "sequential (this process)"),
        ("pool", "process pool (spawn), --jobs 2"),
        ("dask", "Dask LocalCluster, 2 workers x 1 thread"),
    ):
        wall, start = results[engine]
        workers = 1 if engine == "sequential" else WORKERS
        overhead = (wall * workers - seq) / args.runs * 1e3
        rows.append(
            [label, workers, f"{wall:.1f}", f"{seq / wall:.2f}x", f"{overhead:.0f}", f"{start:.1f}"]
        )
    steps = round(args.duration / 0.0005)
    text = "\n".join(
        [
            "# Sweep engines",
            "",
            f"`python scripts/bench_sweep.py --runs {args.runs} --duration {args.duration}`: "
            f"a sweep of {args.runs} runs of `planar_insertion_idv` ({steps} steps at 2 kHz "
            "each, `schedule.1.duration` swept), on "
            f"{os.cpu_count()} cores ({platform.processor() or platform.machine()}, "
            f"Python {platform.python_version()}). Targets of issue 11: speed-up >= 1.8x "
            "(pool) and >= 1.6x (Dask) with 2 workers on 2 cores.",
            "",
            *table(HEADER, rows).splitlines(),
            "",
            "Wall time: `run_sweep` dispatch (validation and compile cache before it). "
            "Per-run overhead = (wall x workers - sequential wall) / runs: process time beyond "
            "the sequential work per run (worker start-up and imports, pickling, scheduling). "
            "The LocalCluster's start ('start') is outside its wall time. The machine is "
            "shared: numbers drift by a few percent between invocations.",
            "",
        ]
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
