"""The task reference: README table, ``analyzer tasks`` and the declarations agree."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from test_markdown import assert_rows_fit

from analyzer.tasks import TASK_TYPES
from analyzer.tasks.key_table import (
    COMMON,
    README_END,
    README_START,
    reference_groups,
    render_markdown,
    render_text,
)

ROOT = Path(__file__).resolve().parents[1]


def readme_table() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert text.count(README_START) == 1 and text.count(README_END) == 1
    return text.split(README_START, 1)[1].split(README_END, 1)[0].lstrip("\n")


def cli(*args: str) -> str:
    res = subprocess.run(
        [sys.executable, "-m", "analyzer.cli", "tasks", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_readme_task_table_is_the_generated_one():
    assert readme_table() == render_markdown(), "regenerate: analyzer tasks --markdown"


def test_cli_prints_the_reference_and_the_readme_table():
    assert cli("--markdown") == readme_table()
    text = cli()
    assert text == render_text()
    for kind in TASK_TYPES:
        assert f"\n{kind}: " in text


def test_every_declared_key_has_a_row_with_its_default_unit_and_levels():
    (table,) = assert_rows_fit(readme_table())  # read as GFM renders it
    cells = table["texts"][1:]
    groups = reference_groups()
    assert [g for g, _ in groups] == [COMMON, *TASK_TYPES]
    keys = [k for _, ks in groups for k in ks]
    assert len(cells) == len(keys)
    for row, key in zip(cells, keys, strict=True):
        assert row[1] == key.name
        assert row[3] == key.default_text and row[4] == key.unit
    by_type = {}
    label = None
    for row in cells:
        label = row[0].strip("`") or label
        by_type.setdefault(label, {})[row[1]] = row
    assert by_type["joint_limit"]["velocity_limit"][5] == "velocity"
    assert by_type[COMMON]["kd"][3:6] == ["2*sqrt(kp)", "1/s", "acceleration, torque"]
    assert by_type["posture"]["target"][3] == '"initial"'
    assert by_type["joint_position"]["joints"][3] == "required"
