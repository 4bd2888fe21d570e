"""Every shipped case still gives the numbers it gave (tests/data/fingerprints.json).

The fingerprints were written by ``python scripts/fingerprint.py`` before the run loop was
rewritten; a change that moves a shipped number on purpose regenerates them and says why.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from analyzer.case import list_cases, load_case
from analyzer.fingerprint import compare, fingerprint
from analyzer.log import read_run

DATA = Path(__file__).parent / "data" / "fingerprints.json"
EXPECTED = json.loads(DATA.read_text())


def test_compare_finds_a_moved_number_and_ignores_timings():
    from types import SimpleNamespace

    Run = lambda: SimpleNamespace(t=[0.0, 0.1], q=[[0.0], [1.0]], command=[[0.0], [2.0]], tasks={})  # noqa: E731
    base = fingerprint(Run(), {"a": {"b": 1.0}, "timing": {"median_s": 1.0}}, samples=2)
    same = fingerprint(Run(), {"a": {"b": 1.0 + 1e-12}, "timing": {"median_s": 9.0}}, samples=2)
    moved = fingerprint(Run(), {"a": {"b": 1.0 + 1e-6}}, samples=2)
    assert compare(base, same) == []
    assert compare(base, moved) == ["metrics.a.b: 1.0 -> 1.000001"]


def test_every_shipped_case_is_covered():
    assert sorted(EXPECTED) == sorted(load_case(p).name for p in list_cases())


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> Path:
    from analyzer.reproduce import reproduce

    out = tmp_path_factory.mktemp("fingerprints")
    reproduce(out, figures=False, progress=False, refine=False)
    return out


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_case_matches_its_fingerprint(reproduced: Path, name: str):
    metrics = json.loads((reproduced / name / "metrics.json").read_text())
    actual = fingerprint(read_run(reproduced / name / "run.mcap"), metrics)
    diffs = compare(EXPECTED[name], actual, rtol=1e-9)
    assert not diffs, f"{name}: {len(diffs)} numbers moved, first: {diffs[:5]}"
