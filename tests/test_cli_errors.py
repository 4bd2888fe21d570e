"""File errors at the command line: one line, exit 2 (issue 12)."""

from __future__ import annotations

import resource
import subprocess
import sys

from test_cli import write_case


def test_run_under_a_tiny_file_size_limit_is_one_line_exit_2(tmp_path):
    case = write_case(tmp_path, "fsize_run")
    out = tmp_path / "out"
    limit = 8 * 1024  # bytes: less than the first MCAP chunk

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    res = subprocess.run(
        [sys.executable, "-m", "analyzer.cli", "run", str(case), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=apply,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert lines[0].startswith("analyzer: error: cannot write") and "File too large" in lines[0]
    assert "run.mcap" in lines[0]  # the file that was being written
