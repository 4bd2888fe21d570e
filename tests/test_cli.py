"""The CLI as a user calls it: one-line errors with exit 2, runs, reports, list."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def analyzer(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "analyzer.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def write_case(tmp_path: Path, name: str, **replacements: str) -> Path:
    """The planar IDV case, shortened to 0.2 s, renamed, with text replacements."""
    text = (ROOT / "cases" / "planar_insertion_idv.toml").read_text()
    text = re.sub(r"^name = .*$", f'name = "{name}"', text, count=1, flags=re.M)
    text = re.sub(
        r"^robot = .*$", f'robot = "{ROOT / "robots" / "planar3.urdf"}"', text, flags=re.M
    )
    text = re.sub(r"^duration = 10.0$", "duration = 0.2", text, flags=re.M)
    text = text.replace("t = 4.0", "t = 0.05").replace("duration = 0.5", "duration = 0.05")
    for old, new in replacements.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_list_shows_every_case():
    res = analyzer("list")
    assert res.returncode == 0
    for p in (ROOT / "cases").glob("*.toml"):
        assert p.stem in res.stdout


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('level = "velocity"', 'level = "position"', "level"),
        ('frame = "ee"', 'frame = "nose"', "tasks[0].frame"),
        ('stack = [["ee"], ["link2"]]', 'stack = [["ee"], ["elbow"]]', "schedule[1].stack"),
        ("dt = 0.0005", "dt = -0.0005", "dt"),
    ],
)
def test_bad_case_one_line_exit_2_nothing_written(tmp_path, old, new, key):
    case = write_case(tmp_path, "bad_case", **{old: new})
    out = tmp_path / "out"
    res = analyzer("run", str(case), "--out", str(out))
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in res.stderr
    assert str(case) in err[0] and key in err[0]
    assert not (out / "bad_case").exists()


def test_run_then_report_side_by_side(tmp_path):
    a = write_case(tmp_path, "cli_idv")
    b = write_case(
        tmp_path,
        "cli_abrupt",
        **{
            'controller = "idv"': 'controller = "null_space"',
            'transition = "idv"': 'transition = "abrupt"',
            # the abrupt null-space insertion at t = 0.05 s peaks at 332 rad/s (66 x the
            # limit) and grows: a divergence the envelope stops; this test is run + report
            "[initial]": "[envelope]\nvelocity_factor = 1e9\njoint_margin = 1e9\n\n[initial]",
        },
    )
    out = tmp_path / "out"
    res = analyzer("run", str(a), str(b), "--out", str(out), "--quiet", "--no-figures")
    assert res.returncode == 0, res.stderr
    assert "cli_idv" in res.stdout and "jump" in res.stdout.lower()
    rep = analyzer(
        "report", str(out / "cli_idv" / "run.mcap"), str(out / "cli_abrupt" / "run.mcap")
    )
    assert rep.returncode == 0, rep.stderr
    assert "cli_idv" in rep.stdout and "cli_abrupt" in rep.stdout


def test_report_on_missing_file_is_a_clear_error(tmp_path):
    res = analyzer("report", str(tmp_path / "nope.mcap"))
    assert res.returncode == 2 and "nope.mcap" in res.stderr and "Traceback" not in res.stderr


def test_list_has_a_header_and_one_row_per_case():
    lines = analyzer("list").stdout.splitlines()
    assert lines[0].split() == ["name", "level", "controller", "transition", "steps", "description"]
    assert set(lines[1].replace(" ", "")) == {"-"}
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == {p.stem for p in (ROOT / "cases").glob("*.toml")}
    assert rows["planar_insertion_idv"][1:5] == ["velocity", "idv", "idv", "20000"]


@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_codegen_help_exits_0_like_every_subcommand(flag):
    res = analyzer("codegen", flag)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("usage: analyzer codegen")
    assert "--out" in res.stdout and "ROBOT_OR_URDF_OR_CASE" in res.stdout


def test_codegen_without_arguments_is_a_usage_error():
    res = analyzer("codegen")
    assert res.returncode == 2
    assert "required" in res.stderr and "ROBOT_OR_URDF_OR_CASE" in res.stderr


ORDER_CRITERION = 'criterion = { op = ">=", value = 0.8, why = "J halves with dt: continuous" }'
CLOSEST_CRITERION = 'criterion = { op = "<", value = 0.001 }'


@pytest.mark.parametrize(
    ("order_criterion", "rc"),
    [
        ('criterion = { op = ">=", value = 0.8 }', 0),  # continuous IDV: holds
        ('criterion = { op = "<", value = 0.3 }', 1),  # "it jumps": does not hold
    ],
)
def test_reproduce_exit_status_judges_the_claims(tmp_path, order_criterion, rc):
    path = write_case(
        tmp_path,
        "tiny_idv",
        **{
            ORDER_CRITERION: order_criterion,
            CLOSEST_CRITERION: 'criterion = { op = "<", value = 10.0 }',  # not converged yet
        },
    )
    out = tmp_path / "out"
    res = analyzer("reproduce", "--cases", str(path), "--out", str(out), "--quiet", "--jobs", "1")
    assert res.returncode == rc, res.stderr
    report = (out / "tiny_idv" / ".." / "REPORT.md").read_text()  # written in both cases
    assert "| tiny_idv | continuity of the command" in report
    assert ("**does not hold**" in report) == (rc == 1)
    assert ("claim does not hold: tiny_idv: continuity of the command" in res.stderr) == (rc == 1)
    assert not list(out.glob("refined-*")), "the runs at dt/2 leave no folder behind"


@pytest.mark.slow
def test_stdout_carries_no_qpoases_banner(tmp_path):
    res = analyzer("run", "joint_limit_hqp", "--quiet", "--no-figures", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "qpOASES" not in res.stdout and "qpOASES" not in res.stderr
    assert res.stdout.startswith("joint_limit_hqp: ")


@pytest.mark.slow
def test_a_run_into_an_existing_folder_says_it_replaces_it(tmp_path):
    first = analyzer("run", "joint_limit_hqp", "--quiet", "--no-figures", "--out", str(tmp_path))
    assert first.returncode == 0 and "replacing" not in first.stderr
    again = analyzer("run", "joint_limit_hqp", "--quiet", "--no-figures", "--out", str(tmp_path))
    assert again.returncode == 0
    assert f"replacing the previous run in {tmp_path / 'joint_limit_hqp'}" in again.stderr
