"""The log writer's cost per step and the file size, old code against new, one shipped case.

Usage::

    git worktree add /tmp/oldtree HEAD      # the code to compare against
    python scripts/bench_log.py --old /tmp/oldtree [--case planar_insertion_idv] [--repeats 3]

Each side runs in its own process with its own ``analyzer`` package first on
``sys.path`` (this tree, or ``--old``): the case is prepared once (generated C), then run
at full length ``--repeats`` times into a fresh ``run.mcap`` through
``analyzer.simulation.simulate_logged``; the logger's own time
(``RunResult.log_time_s``: setup, steps, events, finishing) per step and the file size
are reported, medians over the repeats, as a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def worker(case_name: str, repeats: int) -> dict:
    """Run the case ``repeats`` times with the ``analyzer`` first on sys.path."""
    from analyzer.case import load_case
    from analyzer.simulation import prepare, simulate_logged

    setup = prepare(load_case(case_name), codegen=True)
    out = {"log_us_per_step": [], "bytes": [], "steps": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            path = Path(tmp) / f"{r}" / "run.mcap"
            res = simulate_logged(setup, path, progress=False)
            out["log_us_per_step"].append(res.log_time_s / res.steps * 1e6)
            out["bytes"].append(path.stat().st_size)
            out["steps"] = res.steps
    return out


def side(tree: Path, case_name: str, repeats: int) -> dict:
    code = (
        f"import sys, json; sys.path.insert(0, {str(tree)!r}); sys.path.insert(1, {str(ROOT)!r})\n"
        "sys.argv = ['bench_log']\n"
        "import importlib.util\n"
        f"spec = importlib.util.spec_from_file_location('bench_log', {str(Path(__file__))!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        f"print('RESULT ' + json.dumps(m.worker({case_name!r}, {repeats})))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tree, check=True
    )
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def render(case_name: str, repeats: int, results: dict[str, dict]) -> str:
    try:
        from analyzer.report.markdown import table
    except ImportError:  # before the Markdown helper exists
        table = None
    header = ("code", "steps", "writer µs/step (median)", "min-max µs/step", "file MiB")
    rows = []
    for name, r in results.items():
        us = r["log_us_per_step"]
        rows.append(
            (
                name,
                str(r["steps"]),
                f"{statistics.median(us):.2f}",
                f"{min(us):.2f}-{max(us):.2f}",
                f"{statistics.median(r['bytes']) / 2**20:.2f}",
            )
        )
    title = f"# Log writer: {case_name}, full length, {repeats} repeats each\n\n"
    if table is not None:
        return title + table(header, rows, align=("l", "r", "r", "r", "r"))
    return title + "\n".join(" | ".join(row) for row in (header, *rows)) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", type=Path, required=True, help="work tree of the old code")
    p.add_argument("--case", default="planar_insertion_idv")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    results = {
        "old (JSON /tf, /scene, events)": side(args.old.resolve(), args.case, args.repeats),
        "new (SDK protobuf /tf, /scene, events)": side(ROOT, args.case, args.repeats),
    }
    print(render(args.case, args.repeats, results), end="")


if __name__ == "__main__":
    main()
