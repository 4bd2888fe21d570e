"""Traceability of a result: which analyzer, which commit, which solver, which compiler flags.

:func:`provenance` gives flat ``str -> str`` entries, ready for the MCAP metadata (whose
values are strings) and for ``metrics.json``.

Decisions:

* The git commit is recorded only when the ``analyzer`` package is imported from a git
  checkout, i.e. when the top level of the work tree is the package's parent folder: an
  installed copy inside some other repository (a virtualenv in a project folder) must
  not report that repository's commit. ``-dirty`` is appended when tracked files differ
  from the commit (untracked files, such as regenerated results, do not count). Without
  git, outside a checkout, or when git fails or hangs, the ``git_commit`` entry is absent.
* Versions come from the installed distributions (:mod:`importlib.metadata`);
  :func:`environment_info` gives them with the machine (the ``analyzer.environment``
  metadata of a run).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from analyzer.codegen import COMPILER, DEFAULT_FLAGS

PACKAGE_PARENT = Path(__file__).resolve().parent.parent
"""Folder holding the ``analyzer`` package (the repository root in a checkout)."""

GIT_TIMEOUT_S = 5.0  # s, per git call


def analyzer_version() -> str:
    """The installed ``analyzer`` distribution's version (``not installed`` without one)."""
    return _version("analyzer")


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def environment_info() -> dict[str, str]:
    """Versions and machine of the run (``analyzer.environment`` metadata)."""
    return {
        "python": platform.python_version(),
        "casadi": _version("casadi"),
        "pinocchio": _version("pin"),
        "numpy": _version("numpy"),
        "mcap": _version("mcap"),
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cores": str(os.cpu_count() or 0),
    }


def _git(args: Sequence[str], cwd: Path) -> str | None:
    """stdout of ``git args`` in ``cwd`` (stripped), or None on any failure."""
    try:
        done = subprocess.run(
            ["git", *args],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_commit(root: Path = PACKAGE_PARENT) -> str | None:
    """The commit of the checkout at ``root`` (+ ``-dirty``), or None when not a checkout.

    Args:
        root: the folder that must be the top level of the git work tree.
    """
    top = _git(["rev-parse", "--show-toplevel"], root)
    if top is None or Path(top).resolve() != Path(root).resolve():
        return None
    commit = _git(["rev-parse", "HEAD"], root)
    if not commit:
        return None
    status = _git(["status", "--porcelain", "--untracked-files=no"], root)
    return f"{commit}-dirty" if status else commit


def provenance(
    solver: str | None = None,
    solver_options: Mapping[str, Any] | None = None,
    flags: Sequence[str] | None = None,
) -> dict[str, str]:
    """What produced a result, as strings.

    Args:
        solver: the QP solver plugin (``qpoases``, ``qrqp``, ...), if the run has one.
        solver_options: its options (recorded as sorted JSON).
        flags: gcc flags of the generated C (default :data:`analyzer.codegen.DEFAULT_FLAGS`).

    Returns:
        ``analyzer_version``, ``python``, ``casadi``, ``compiler``, ``compiler_flags``;
        ``git_commit`` when run from a checkout; ``solver`` and ``solver_options`` when
        given.
    """
    env = environment_info()
    out = {
        "analyzer_version": analyzer_version(),
        "python": env["python"],
        "casadi": env["casadi"],
        "compiler": COMPILER,
        "compiler_flags": " ".join(DEFAULT_FLAGS if flags is None else flags),
    }
    commit = git_commit()
    if commit is not None:
        out["git_commit"] = commit
    if solver is not None:
        out["solver"] = str(solver)
    if solver_options is not None:
        out["solver_options"] = json.dumps(dict(solver_options), sort_keys=True, default=str)
    return out
