"""Smoke tests of the bench scripts (--quick, tiny windows): scripts/bench.py runs every
table, writes and prints results/BENCH.md's sections with every expected row and column,
and each table script (bench_hqp.py, bench_lee.py, bench_growth.py, bench_reproduce.py)
runs alone. Timings are not checked (timed tests are forbidden); the numbers are only
required to be positive and ordered (median <= p90 <= p99)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import bench_reproduce  # noqa: E402
from bench_hqp_paths import nullspace_cascade  # noqa: E402
from benchlib import STEP_COLUMNS, Settings  # noqa: E402

SCENARIOS = ("plain cascade", "insertion in progress", "swap in progress")
HQP_PATHS = (
    "qpOASES · run step (StepRunner: model + plan as one Function) — default",
    "qpOASES · controller.step (fused plan, buffer API)",
    "daqp · generated C, C loop",
    "qrqp · generated C, C loop",
    "daqp (equality rows as slack variables) · generated C, C loop",
    "qpOASES · its plan Function alone",
    "qpOASES · reading every QP's status",
    "qpOASES · one step Function (compiled model + QPs), buffer API",
    "qrqp · one step Function, generated C via casadi.external",
    "daqp · one step Function, generated C via casadi.external",
    "qpOASES · per-QP Python reference path",
    "numpy null-space cascade",
    "task model alone",
)
LEE_PATHS = ("IDV (Lee 2012)", "continuous inverse", "null-space cascade, abrupt switch")
HQP_TITLES = ("7-DoF Panda, torque level (ID)", "7-DoF Panda, velocity level")
LEE_TITLE = "Planar arm (Lee 2012 Sec. V-A)"
GROWTH_TITLE = "Growth with the number of tasks n"
WHOLE_TITLE = "Whole reproduction, memory, logging"
TABLES = {  # script run alone -> the section titles it prints
    "bench_hqp.py": (*HQP_TITLES, "Beside the paper", "Where the default path"),
    "bench_lee.py": (LEE_TITLE,),
    "bench_growth.py": (GROWTH_TITLE,),
    "bench_reproduce.py": (WHOLE_TITLE,),
}


def run_quick(script: str, *extra: str) -> str:
    """stdout of ``scripts/<script> --quick --steps 12``."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), "--quick", "--steps", "12", *extra],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return done.stdout


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[str, str]:
    out = tmp_path_factory.mktemp("bench") / "BENCH.md"
    printed = run_quick("bench.py", "--out", str(out))
    return out.read_text(), printed


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def header_and_rows(text: str, title: str) -> tuple[list[str], list[list[str]]]:
    """Header and data rows (cells) of the first table after the heading ``## title``."""
    lines = re.split(rf"^#+ {re.escape(title)}", text, maxsplit=1, flags=re.M)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    table = [cells(line) for line in lines[start:end] if not line.startswith("|---")]
    return table[0], table[1:]


def section(text: str, title: str) -> list[list[str]]:
    """The data rows (cells) of the first table after the heading ``title``."""
    return header_and_rows(text, title)[1]


def table_headers(text: str) -> list[list[str]]:
    """The header of every table of a Markdown text, in order."""
    lines = text.splitlines()
    return [
        cells(line)
        for i, line in enumerate(lines)
        if line.startswith("|") and (i == 0 or not lines[i - 1].startswith("|"))
    ]


def test_writes_and_prints_the_same_report(quick) -> None:
    written, printed = quick
    assert written.strip() == printed.strip()
    assert "Machine:" in written and "cores" in written and "noisy" in written


def test_tables_have_the_columns_of_the_committed_report(quick) -> None:
    """Same tables, same columns as results/BENCH.md (but the per-case table of the whole
    reproduction, which --quick skips)."""
    committed = (ROOT / "results" / "BENCH.md").read_text()
    expected = [h for h in table_headers(committed) if h[0] != "case"]
    assert table_headers(quick[0]) == expected
    assert expected.count(list(STEP_COLUMNS)) == 3  # the two HQP levels and Lee


@pytest.mark.parametrize("title", HQP_TITLES)
def test_hqp_tables_have_every_path_and_scenario(quick, title: str) -> None:
    header, rows = header_and_rows(quick[0], title)
    assert header == list(STEP_COLUMNS)
    for path in HQP_PATHS:
        for scenario in SCENARIOS:
            match = [r for r in rows if r[0] == scenario and r[1].startswith(path)]
            assert len(match) == 1, (title, path, scenario)
            median, p90, p99 = (float(x) for x in match[0][3:6])
            assert 0.0 < median <= p90 <= p99
    qps = {r[0]: int(r[2]) for r in rows if r[1].startswith("daqp · generated C")}
    # Kim's swap count 3n - 2k + 2 = 9, less the two reference QPs below the swapped pair
    assert qps == {"plain cascade": 3, "insertion in progress": 4, "swap in progress": 7}
    ratios = [r for r in rows if r[0] != "plain cascade"]
    assert all(float(r[7]) > 0.0 for r in ratios)


def test_lee_table_and_growth_table(quick) -> None:
    text = quick[0]
    header, rows = header_and_rows(text, LEE_TITLE)
    assert header == list(STEP_COLUMNS)
    for path in LEE_PATHS:
        assert {r[0] for r in rows if r[1].startswith(path)} == {
            "plain cascade",
            "insertion in progress",
        }
    header, growth = header_and_rows(text, GROWTH_TITLE)
    assert header[0] == "n" and header.count("cascades") == 2 and header.count("QPs") == 2
    assert [int(r[0]) for r in growth] == list(range(2, 9))
    # every task partial: the memoised IDV recursion solves 2^n - 1 cascades
    assert [int(r[4]) for r in growth] == [2**n - 1 for n in range(2, 9)]
    assert re.search(r"IDV all partial ∝ [0-9.]+\^n", text)


def test_paper_comparison_and_goals(quick) -> None:
    text = quick[0]
    assert "370 ± 130 µs" in text and "230 ± 140 µs" in text
    header, goals = header_and_rows(text, "Goals of issue 6")
    assert header == ["goal", "measured", "target", "verdict", "what limits it"]
    names = [g[0] for g in goals]
    assert "ID swap, generated C (daqp), median" in names
    assert "ID swap, default qpOASES path, median" in names
    assert any(n.startswith("IK swap in progress / plain") for n in names)
    assert names[-1] == "IDV cost grows sub-factorially with n"
    for g in goals[:-1]:
        assert g[3] == "met" or g[3].startswith("missed by")
    assert "skipped (`--quick`)" in text


@pytest.mark.parametrize("script", sorted(TABLES))
def test_each_table_runs_alone(quick, script: str) -> None:
    """A table script alone prints the sections bench.py prints for it, same columns."""
    alone = run_quick(script)
    assert "Machine:" in alone and f"python scripts/{script}" in alone
    assert "## Goals of issue 6" not in alone
    for title in TABLES[script]:
        assert re.search(rf"^#+ {re.escape(title)}", alone, flags=re.M), (script, title)
    start = alone.index("\n#", alone.index("Machine:"))  # its sections, after the preamble
    whole = quick[0]
    first = re.search(rf"^#+ {re.escape(TABLES[script][0])}", whole, flags=re.M).start()
    expected = table_headers(whole[first:])[: len(table_headers(alone))]
    assert table_headers(alone[start:]) == expected


def test_whole_reproduction_section_from_its_numbers() -> None:
    """The non-quick branch of the whole-reproduction section, on made-up numbers."""
    case = {"steps": 10001, "log_time_s": 1.0, "median_step_us": 300.0}
    cases = [
        {**case, "name": "a", "wall_time_s": 10.0, "controller_s": 4.0},
        {**case, "name": "b", "wall_time_s": 30.0, "controller_s": 8.0},
    ]
    summary = {"steps": 20002, "wall_time_s": 25.0, "steps_per_s": 800.0, "jobs": 2}
    whole = bench_reproduce.WholeRuns(
        {"run": {"wall_s": 30.0, "maxrss_kib": 2048}, "summary": summary, "cases": cases},
        {"case": "b", "steps": 10001, "wall_s": 12.0, "maxrss_kib": 1024},
    )
    text = "\n".join(bench_reproduce.render(whole, Settings()))
    header, rows = header_and_rows(text, WHOLE_TITLE)
    assert header == list(bench_reproduce.CASE_COLUMNS)
    assert rows == [
        ["a", "10001", "10.0", "4.0", "1.0", "300"],
        ["b", "10001", "30.0", "8.0", "1.0", "300"],
    ]
    # loops 40 s = controller 12 s + logging 2 s + the rest 26 s; 2 jobs x 25 s = 50 s
    assert "run loops 40 s — controller 12 s" in text and "the rest 26 s" in text
    assert "logging 2 s (RunLogger.log_time_s: 5 % of the loops" in text
    assert "the other 10 process-seconds" in text and "Peak RSS 2 MiB" in text
    assert "skipped" not in text
    assert "skipped (`--quick`)" in "\n".join(bench_reproduce.render(None, Settings()))


def test_nullspace_baseline_is_lexicographic() -> None:
    """The baseline cascade against brute force: level 1 exact, level 2 best in its null space."""
    rng = np.random.default_rng(3)
    A1, b1 = rng.normal(size=(2, 5)), rng.normal(size=2)
    A2, b2 = rng.normal(size=(4, 5)), rng.normal(size=4)
    u = nullspace_cascade([(A1, b1), (A2, b2)], 5)
    np.testing.assert_allclose(A1 @ u, b1, atol=1e-12)
    # brute force: u = x0 + Z y over the null space of A1, least squares in y
    x0 = np.linalg.lstsq(A1, b1, rcond=None)[0]
    Z = np.linalg.svd(A1)[2][2:].T
    y = np.linalg.lstsq(A2 @ Z, b2 - A2 @ x0, rcond=None)[0]
    np.testing.assert_allclose(u, x0 + Z @ y, atol=1e-10)
