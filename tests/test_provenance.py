"""analyzer.provenance: versions, git commit (checked against git itself), solver, flags."""

from __future__ import annotations

import importlib.metadata
import json
import platform
import shutil
import subprocess
from pathlib import Path

import casadi
import pytest

from analyzer import provenance as prov
from analyzer.codegen import DEFAULT_FLAGS

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def git(*args: str, cwd: Path) -> str:
    return subprocess.run(
        ["git", *args], cwd=cwd, check=True, capture_output=True, text=True
    ).stdout.strip()


def test_versions_solver_and_flags():
    p = prov.provenance("qpoases", {"printLevel": "none", "max_iter": 100})
    assert p["analyzer_version"] == importlib.metadata.version("analyzer")
    assert p["python"] == platform.python_version()
    assert p["casadi"] == casadi.__version__
    assert p["compiler_flags"] == " ".join(DEFAULT_FLAGS) and p["compiler"] == "gcc"
    assert p["solver"] == "qpoases"
    assert json.loads(p["solver_options"]) == {"printLevel": "none", "max_iter": 100}
    assert all(isinstance(v, str) for v in p.values())
    assert "solver" not in prov.provenance()
    assert prov.provenance(flags=["-O3", "-march=native"])["compiler_flags"] == "-O3 -march=native"


@needs_git
def test_commit_of_a_checkout_and_dirty(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git("init", "-q", cwd=repo)
    (repo / "a.txt").write_text("1")
    git("add", "a.txt", cwd=repo)
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c", cwd=repo)
    head = git("rev-parse", "HEAD", cwd=repo)
    assert prov.git_commit(repo) == head
    (repo / "untracked.txt").write_text("results")
    assert prov.git_commit(repo) == head  # untracked files do not make it dirty
    (repo / "a.txt").write_text("2")
    assert prov.git_commit(repo) == f"{head}-dirty"
    sub = repo / "site-packages"
    sub.mkdir()
    assert prov.git_commit(sub) is None  # inside a checkout, but not its top level


@needs_git
def test_this_checkout_matches_git():
    top = subprocess.run(
        ["git", "rev-parse", "--show-toplevel"],
        cwd=prov.PACKAGE_PARENT,
        capture_output=True,
        text=True,
    )
    if top.returncode != 0 or Path(top.stdout.strip()).resolve() != prov.PACKAGE_PARENT:
        pytest.skip("the analyzer package is not imported from a git checkout")
    commit = prov.provenance()["git_commit"]
    assert commit.removesuffix("-dirty") == git("rev-parse", "HEAD", cwd=prov.PACKAGE_PARENT)


def test_no_checkout_or_no_git_is_quiet(tmp_path, monkeypatch):
    assert prov.git_commit(tmp_path) is None
    monkeypatch.setenv("PATH", str(tmp_path))  # no git on the PATH
    assert prov.git_commit() is None
    assert "git_commit" not in prov.provenance()
