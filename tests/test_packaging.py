"""Packaging metadata: the SPDX licence expression (PEP 639), not the deprecated table."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_license_is_an_spdx_expression_with_its_file():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    license_ = project["project"]["license"]
    assert isinstance(license_, str), "license = { text = ... } is deprecated: use the SPDX id"
    assert license_ == "BSD-3-Clause"
    assert "BSD 3-Clause License" in (ROOT / "LICENSE").read_text()
    # setuptools reads SPDX license strings from version 77 on
    build = " ".join(project["build-system"]["requires"])
    match = re.search(r"setuptools>=(\d+)", build)
    assert match and int(match.group(1)) >= 77
