"""Benchmark of the whole run loop: per-step cost of `analyzer run`, memory, reproduction.

    python scripts/bench_run.py [--out results/BENCH_RUN.md] [--quick] [--long]
                                [--before-python PATH]

Rows (all measured in this one run, side by side):

* **bare cascade**: a 3-level qpOASES cascade (tasks of 3, 2 and 2 rows on 7 variables,
  each level min |J_k x - b_k|^2 + 1e-6 |x|^2 s.t. the higher levels' values kept and
  -1 <= x <= 1; 3 QPs in ONE CasADi Function) called through the buffer API with a new b
  every call: the median per call is the unit of the ratios. It is measured again just
  before each run row (shown in the row: on this shared machine one measurement can be
  2x another minutes apart), and the ratios use the median of those measurements, so
  that neither one slow measurement nor the machine's drift over the bench sets them;
* **whole-process runs**: ``analyzer run CASE --quiet --no-figures`` as a subprocess
  (start-up, compile-cache hits, log and metrics included), wall time per step and its
  ratio to the bare cascade, the mean controller call of the run's ``metrics.json`` and
  the rest of the step (loop, log, start-up), peak RSS of the process; for every shipped 7-DoF
  torque-level HQP case, a 20 000-step version of each, and the planar velocity cases;
* **memory growth**: peak RSS of ``swap_three_tasks_hqp`` at 20 000 and 60 000 steps,
  the growth per step and the extrapolation to 1 200 000 steps (10 min at 2 kHz);
  ``--long`` also runs the 1 200 000-step case;
* **reproduction**: wall time of ``analyzer reproduce --no-refine`` (every case at its own
  dt, figures included: the work the recorded run before the rewrite did); with
  ``--before-python`` also ``analyzer reproduce`` of the code before the rewrite, run by
  that interpreter (a venv with a checkout of commit 1000cd7 installed), side by side.

The goals (issue 10) are checked in a table at the end.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from analyzer.report.markdown import table

ROOT = Path(__file__).resolve().parents[1]
ANALYZER = [sys.executable, "-m", "analyzer.cli"]
BEFORE_COMMIT = "1000cd7"  # the last commit before the run-loop rewrite
KIM_CASES = ("joint_limit_hqp", "obstacle_hqp", "singularity_hqp", "swap_three_tasks_hqp")
PLANAR_CASES = ("planar_insertion_abrupt", "planar_insertion_idv", "planar_insertion_hqp")
# `analyzer reproduce` of the code before the rewrite (commit 5d72380), on this machine
# kind (2-core AMD EPYC VM), the same day: "reproduce: 14 cases, 294014 steps in 174.4 s"
REPRODUCE_BEFORE_S = 174.4
GOALS = {"ratio": 3.0, "growth_kib": 1.0, "swap_peak_mib": 250.0, "reproduce_speedup": 4.0}


def bare_cascade_us(calls: int) -> float:
    """Median µs per call of the bare 3-level qpOASES cascade (module docstring)."""
    import casadi as ca

    rng = np.random.default_rng(0)
    n, rows = 7, (3, 2, 2)
    J = [rng.standard_normal((m, n)) for m in rows]
    b = [ca.MX.sym(f"b{k}", m) for k, m in enumerate(rows)]
    x_prev: list[ca.MX] = []
    opts = {"printLevel": "none", "error_on_fail": False}
    for k in range(3):
        H = ca.DM(J[k].T @ J[k] + 1e-6 * np.eye(n))
        g = -ca.mtimes(ca.DM(J[k]).T, b[k])
        if k:
            A = ca.DM(np.vstack(J[:k]))
            fixed = ca.vertcat(*[ca.mtimes(ca.DM(J[i]), x_prev[-1]) for i in range(k)])
        else:
            A, fixed = ca.DM.zeros(0, n), ca.MX.zeros(0, 1)
        qp = ca.conic(f"bare{k}", "qpoases", {"h": H.sparsity(), "a": A.sparsity()}, opts)
        sol = qp(h=H, g=g, a=A, lba=fixed, uba=fixed, lbx=-np.ones(n), ubx=np.ones(n))
        x_prev.append(sol["x"])
    f = ca.Function("bare_cascade", b, [x_prev[-1]])
    buf, run = f.buffer()
    args = [np.zeros(m) for m in rows]
    out = np.zeros(n)
    for i, a in enumerate(args):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(out))
    times = []
    for c in range(calls + 200):
        for a in args:
            a[:] = rng.uniform(-1.0, 1.0, a.size)
        t0 = time.perf_counter_ns()
        run()
        if c >= 200:
            times.append(time.perf_counter_ns() - t0)
    del buf
    return float(np.median(times)) * 1e-3


def case_copy(name: str, steps: int | None, folder: Path) -> Path:
    """A copy of ``cases/<name>.toml`` lasting ``steps`` control steps (None: as shipped).

    Schedule entries at or after the new end are dropped; the robot path is made absolute.
    """
    src = ROOT / "cases" / f"{name}.toml"
    raw = tomllib.loads(src.read_text())
    if steps is None:
        return src
    duration = (steps - 1) * raw["dt"]
    text = src.read_text()
    text = re.sub(r"(?m)^duration\s*=.*$", f"duration = {duration!r}", text, count=1)
    kept = [e for e in raw["schedule"] if e["t"] < duration - 1e-9]
    if len(kept) != len(raw["schedule"]):  # rewrite the schedule tables
        head = text.split("[[schedule]]")[0]
        body = "".join(_schedule_table(e) for e in kept)
        tail = text.split("[[schedule]]")[-1]
        rest = tail[tail.find("\n[") :] if "\n[" in tail else ""
        text = head + body + rest
    out = folder / f"{name}_{steps}.toml"
    robot = (src.parent / raw["robot"]).resolve()
    robot = robot if robot.is_file() else (ROOT / raw["robot"]).resolve()
    text = re.sub(r"(?m)^robot\s*=.*$", f'robot = "{robot}"', text, count=1)
    text = re.sub(r"(?m)^name\s*=.*$", f'name = "{name}_{steps}"', text, count=1)
    out.write_text(text)
    return out


def _schedule_table(entry: dict) -> str:
    lines = ["[[schedule]]"]
    for key, value in entry.items():
        if isinstance(value, str):
            lines.append(f'{key} = "{value}"')
        elif key == "stack":
            levels = ", ".join("[" + ", ".join(f'"{n}"' for n in lv) + "]" for lv in value)
            lines.append(f"stack = [{levels}]")
        else:
            lines.append(f"{key} = {value!r}")
    return "\n".join(lines) + "\n\n"


def run_case(path: Path, out: Path) -> dict:
    """One whole-process run of a case file: wall time, steps, per-step µs, peak RSS, and
    the mean controller call per step (``metrics.json`` timing: what the loop around it
    does not include)."""
    wall, rss, stdout = _measured(["run", str(path), "--quiet", "--no-figures", "--out", str(out)])
    found = re.search(r"(?m)^(\S+): (\d+) steps", stdout)
    name, steps = found.group(1), int(found.group(2))
    timing = json.loads((out / name / "metrics.json").read_text())["timing"]
    return {
        "wall_s": wall,
        "steps": steps,
        "us_per_step": 1e6 * wall / steps,
        "rss_mib": rss,
        "controller_us": 1e6 * float(timing["mean_s"]),
    }


def _measured(args: list[str], python: str = sys.executable) -> tuple[float, float, str]:
    """Wall time in s, peak RSS in MiB and stdout of ``analyzer ARGS``.

    The analyzer runs as the only child of a small wrapper process, so the wrapper's
    ``RUSAGE_CHILDREN`` peak RSS is the analyzer's own.
    """
    code = (
        "import resource, subprocess, sys, time\n"
        "t0 = time.perf_counter()\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True)\n"
        "wall = time.perf_counter() - t0\n"
        "sys.stdout.buffer.write(p.stdout)\n"
        "sys.stderr.buffer.write(p.stderr)\n"
        "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
        "print(f'@@ {wall} {rss} {p.returncode}')\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, python, "-m", "analyzer.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT if python == sys.executable else Path(python).resolve().parents[2],
    )
    wall, rss, rc = p.stdout.strip().splitlines()[-1].split()[1:]
    if int(rc) not in (0, 1):  # 1: `reproduce` judged a claim not holding (still timed)
        raise RuntimeError(f"analyzer {' '.join(args)} failed: {p.stderr[-2000:]}")
    return float(wall), int(rss) / 1024.0, p.stdout


RUN_HEADER = (
    "case",
    "steps",
    "wall s",
    "µs/step",
    "controller call µs (mean)",
    "rest µs",
    "bare cascade µs (before the row)",
    "ratio to bare cascade",
    "peak RSS MiB",
)


def _met(ok: bool) -> str:
    return "yes" if ok else "no"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "BENCH_RUN.md")
    parser.add_argument("--quick", action="store_true", help="fewer cases, no reproduce")
    parser.add_argument("--long", action="store_true", help="also the 1 200 000-step run")
    parser.add_argument(
        "--before-python",
        default=None,
        help=f"interpreter of a venv holding the code before the rewrite ({BEFORE_COMMIT})",
    )
    args = parser.parse_args()
    lines = ["# Run-loop benchmark (python scripts/bench_run.py)", ""]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # warm the compile cache so that every measured run is a cache hit
        for name in KIM_CASES + PLANAR_CASES:
            _measured(
                [
                    "run",
                    str(case_copy(name, 50, tmp)),
                    "--quiet",
                    "--no-figures",
                    "--out",
                    str(tmp / "warm"),
                ]
            )
        calls = 2000 if args.quick else 5000
        rows, units = [], []
        ratios = {}
        kim = KIM_CASES[:2] if args.quick else KIM_CASES
        planar = PLANAR_CASES[:1] if args.quick else PLANAR_CASES
        for name, steps in (
            [(n, None) for n in kim] + [(n, 20000) for n in kim] + [(n, None) for n in planar]
        ):
            units.append(bare_cascade_us(calls))  # measured just before the row's run
            r = run_case(case_copy(name, steps, tmp), tmp / "runs")
            label = name if steps is None else f"{name} ({steps} steps)"
            rows.append((name, steps, label, r, units[-1]))
            print(f"{label}: {r['us_per_step']:.0f} µs/step", file=sys.stderr, flush=True)
        cascade = float(np.median(units))  # the unit of every ratio
        run_rows = []
        for name, steps, label, r, unit in rows:
            ratio = r["us_per_step"] / cascade
            ratios[(name, steps)] = ratio
            rest = r["us_per_step"] - r["controller_us"]
            run_rows.append(
                [
                    label,
                    r["steps"],
                    f"{r['wall_s']:.1f}",
                    f"{r['us_per_step']:.0f}",
                    f"{r['controller_us']:.0f}",
                    f"{rest:.0f}",
                    f"{unit:.1f}",
                    f"{ratio:.2f}",
                    f"{r['rss_mib']:.0f}",
                ]
            )
        lines += [
            "Bare 3-level qpOASES cascade (3 QPs, 7 variables, buffer API), measured before "
            f"each row (column 7): **{cascade:.1f} µs** per call, the median over the rows "
            f"({min(units):.1f}–{max(units):.1f} µs), the unit of the ratios.",
            "",
            *table(RUN_HEADER, run_rows).splitlines(),
        ]
        rss = {}
        for steps in (20000, 60000):
            rss[steps] = run_case(case_copy("swap_three_tasks_hqp", steps, tmp), tmp / "m")
        growth = (rss[60000]["rss_mib"] - rss[20000]["rss_mib"]) * 1024 / 40000
        extrapolated = rss[60000]["rss_mib"] + growth * (1_200_000 - 60000) / 1024
        swap = run_case(case_copy("swap_three_tasks_hqp", None, tmp), tmp / "m")
        memory = [
            ["20 000 steps", f"{rss[20000]['rss_mib']:.0f}"],
            ["60 000 steps", f"{rss[60000]['rss_mib']:.0f}"],
            [f"shipped ({swap['steps']} steps)", f"{swap['rss_mib']:.0f}"],
            ["growth per step", f"{growth:.3f} KiB"],
            ["1 200 000 steps, extrapolated", f"{extrapolated:.0f}"],
        ]
        if args.long:
            long = run_case(case_copy("swap_three_tasks_hqp", 1_200_000, tmp), tmp / "m")
            memory.append(
                [f"1 200 000 steps, measured ({long['wall_s']:.0f} s)", f"{long['rss_mib']:.0f}"]
            )
        header = ["memory (swap_three_tasks_hqp)", "peak RSS MiB"]
        lines += ["", *table(header, memory).splitlines()]
        reproduce_s = None
        before_s, before_label = REPRODUCE_BEFORE_S, "recorded before the rewrite, same day"
        if not args.quick:
            if args.before_python:  # the old code, side by side (it has no refinement runs)
                wall_b, _, out_b = _measured(
                    ["reproduce", "--out", str(tmp / "before"), "--quiet"], args.before_python
                )
                m = re.search(r"in ([\d.]+) s", out_b)
                before_s = float(m.group(1)) if m else wall_b
                before_label = f"commit {BEFORE_COMMIT}, this run (wall {wall_b:.1f} s)"
            wall, _, stdout = _measured(
                ["reproduce", "--out", str(tmp / "rep"), "--quiet", "--no-refine"]
            )
            m = re.search(r"in ([\d.]+) s", stdout)
            reproduce_s = float(m.group(1)) if m else wall
            reproduction = [
                [f"`analyzer reproduce` before the rewrite ({before_label})", f"{before_s:.1f}"],
                [f"`analyzer reproduce --no-refine` now (wall {wall:.1f} s)", f"{reproduce_s:.1f}"],
            ]
            header = ["reproduction (294 014 steps, figures)", "s"]
            lines += ["", *table(header, reproduction).splitlines()]
    worst = max(ratios.items(), key=lambda kv: kv[1])
    kim_ratios = {k: v for k, v in ratios.items() if k[0] in KIM_CASES}
    worst_kim = max(kim_ratios.values())
    goals = [
        [
            "whole-process µs/step over the bare cascade, 7-DoF HQP cases",
            f"≤ {GOALS['ratio']}",
            f"{worst_kim:.2f} (worst)",
            _met(worst_kim <= GOALS["ratio"]),
        ],
        [
            "same, every row",
            f"≤ {GOALS['ratio']}",
            f"{worst[1]:.2f} ({worst[0][0]})",
            _met(worst[1] <= GOALS["ratio"]),
        ],
        [
            "RSS growth per step (20 k -> 60 k steps)",
            f"≤ {GOALS['growth_kib']} KiB",
            f"{growth:.3f} KiB",
            _met(growth <= GOALS["growth_kib"]),
        ],
        [
            "swap_three_tasks_hqp peak RSS",
            f"≤ {GOALS['swap_peak_mib']:.0f} MiB",
            f"{swap['rss_mib']:.0f} MiB",
            _met(swap["rss_mib"] <= GOALS["swap_peak_mib"]),
        ],
    ]
    if reproduce_s:
        speedup = before_s / reproduce_s
        goals.append(
            [
                "`analyzer reproduce` speed-up",
                f"≥ {GOALS['reproduce_speedup']}x",
                f"{speedup:.2f}x",
                _met(speedup >= GOALS["reproduce_speedup"]),
            ]
        )
    header = ["goal", "target", "measured", "met"]
    lines += ["", "## Goals (issue 10)", "", *table(header, goals).splitlines()]
    text = "\n".join(lines) + "\n"
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
