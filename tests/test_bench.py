"""Smoke test of scripts/bench.py (--quick, tiny windows): it runs, writes and prints the
tables with every expected row. Timings are not checked (timed tests are forbidden); the
numbers are only required to be positive and ordered (median <= p90 <= p99)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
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


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[str, str]:
    out = tmp_path_factory.mktemp("bench") / "BENCH.md"
    script = str(ROOT / "scripts" / "bench.py")
    done = subprocess.run(
        [sys.executable, script, "--quick", "--steps", "12", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return out.read_text(), done.stdout


def section(text: str, title: str) -> list[list[str]]:
    """The data rows (cells) of the first table after the heading ``title``."""
    lines = text.split(f"## {title}", 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    rows = [line for line in lines[start:end] if not line.startswith("|---")][1:]  # no header
    return [[c.strip() for c in line.strip("|").split("|")] for line in rows]


def test_writes_and_prints_the_same_report(quick) -> None:
    written, printed = quick
    assert written.strip() == printed.strip()
    assert "Machine:" in written and "cores" in written and "noisy" in written


@pytest.mark.parametrize("title", ["7-DoF Panda, torque level (ID)", "7-DoF Panda, velocity level"])
def test_hqp_tables_have_every_path_and_scenario(quick, title: str) -> None:
    rows = section(quick[0], title)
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
    rows = section(text, "Planar arm (Lee 2012 Sec. V-A)")
    for path in LEE_PATHS:
        assert {r[0] for r in rows if r[1].startswith(path)} == {
            "plain cascade",
            "insertion in progress",
        }
    growth = section(text, "Growth with the number of tasks n")
    assert [int(r[0]) for r in growth] == list(range(2, 9))
    # every task partial: the memoised IDV recursion solves 2^n - 1 cascades
    assert [int(r[4]) for r in growth] == [2**n - 1 for n in range(2, 9)]
    assert re.search(r"IDV all partial ∝ [0-9.]+\^n", text)


def test_paper_comparison_and_goals(quick) -> None:
    text = quick[0]
    assert "370 ± 130 µs" in text and "230 ± 140 µs" in text
    goals = section(text, "Goals of issue 6")
    names = [g[0] for g in goals]
    assert "ID swap, generated C (daqp), median" in names
    assert "ID swap, default qpOASES path, median" in names
    assert any(n.startswith("IK swap in progress / plain") for n in names)
    assert names[-1] == "IDV cost grows sub-factorially with n"
    for g in goals[:-1]:
        assert g[3] == "met" or g[3].startswith("missed by")
    assert "skipped (`--quick`)" in text


def test_nullspace_baseline_is_lexicographic() -> None:
    """The baseline cascade against brute force: level 1 exact, level 2 best in its null space."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from bench import nullspace_cascade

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
