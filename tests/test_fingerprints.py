"""Every shipped case still gives the numbers it gave (tests/data/fingerprints.json).

The fingerprints were written by ``python scripts/fingerprint.py`` before the run loop was
rewritten; a change that moves a shipped number on purpose regenerates them and says why.

Each case runs at full length in memory (:func:`analyzer.fingerprint.case_fingerprint`:
the loop of ``analyzer run`` without the log, metrics from the same record), one test per
case so that ``pytest -n 2`` spreads them over both workers. The logged path (MCAP
written and read back, ``metrics.json``) has its own tests: ``tests/test_api.py`` (in
memory equals logged), ``tests/test_run.py`` and ``tests/test_log.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from analyzer.case import list_cases, load_case
from analyzer.fingerprint import case_fingerprint, case_fingerprints, compare, fingerprint

DATA = Path(__file__).parent / "data" / "fingerprints.json"
EXPECTED = json.loads(DATA.read_text())
CASES = {load_case(p).name: p for p in list_cases()}


def test_compare_finds_a_moved_number_and_ignores_timings():
    from types import SimpleNamespace

    Run = lambda: SimpleNamespace(t=[0.0, 0.1], q=[[0.0], [1.0]], command=[[0.0], [2.0]], tasks={})  # noqa: E731
    base = fingerprint(Run(), {"a": {"b": 1.0}, "timing": {"median_s": 1.0}}, samples=2)
    same = fingerprint(Run(), {"a": {"b": 1.0 + 1e-12}, "timing": {"median_s": 9.0}}, samples=2)
    moved = fingerprint(Run(), {"a": {"b": 1.0 + 1e-6}}, samples=2)
    assert compare(base, same) == []
    assert compare(base, moved) == ["metrics.a.b: 1.0 -> 1.000001"]


def test_every_shipped_case_is_covered():
    assert sorted(EXPECTED) == sorted(CASES)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED, key=lambda n: -EXPECTED[n]["steps"]))
def test_case_matches_its_fingerprint(name: str):
    actual = case_fingerprint(CASES[name])
    diffs = compare(EXPECTED[name], actual, rtol=1e-9)
    assert not diffs, f"{name}: {len(diffs)} numbers moved, first: {diffs[:5]}"


def test_case_fingerprints_in_a_pool_equal_those_made_here():
    from dataclasses import replace

    short = [
        replace(load_case(n), duration=0.2) for n in ("joint_limit_hqp", "planar_insertion_idv")
    ]
    pooled = case_fingerprints(short, jobs=2, samples=5)
    assert list(pooled) == [c.name for c in short]  # in the order given, not longest first
    for case in short:
        here = case_fingerprint(case, samples=5)
        assert here["steps"] == case.steps + 1
        assert compare(here, pooled[case.name], rtol=0.0) == []
