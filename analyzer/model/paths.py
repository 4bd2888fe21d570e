"""Where a robot's URDF is: the one rule every entry point (case files, ``analyzer codegen``)
uses to turn a ``robot`` string into a file."""

from __future__ import annotations

from pathlib import Path

from analyzer.errors import ModelError

REPO_ROOT = Path(__file__).resolve().parents[2]
ROBOTS_DIR = REPO_ROOT / "robots"
"""The shipped URDFs; a bare name ``planar3`` means ``robots/planar3.urdf``."""


def known_robots() -> list[str]:
    """Names of the shipped robots (``robots/*.urdf``)."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.urdf"))


def robot_candidates(robot: str, relative_to: Path | None = None) -> list[Path]:
    """The files ``robot`` may name, in the order they are tried: relative to
    ``relative_to`` (the case file's folder), to the repo root, to the working directory,
    then a shipped robot's name (``robots/<name>.urdf``)."""
    path = Path(robot).expanduser()
    out = [] if relative_to is None else [Path(relative_to) / path]
    out += [REPO_ROOT / path, Path.cwd() / path, ROBOTS_DIR / f"{robot}.urdf"]
    return out


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False also for names the OS refuses (too long, ...)."""
    try:
        return path.is_file()
    except OSError:
        return False


def resolve_robot(robot: str, relative_to: Path | None = None) -> Path:
    """The URDF that ``robot`` names (:func:`robot_candidates`), as an absolute path.

    Raises:
        ModelError: no candidate is a file (the message lists the shipped robots).
    """
    for candidate in robot_candidates(robot, relative_to):
        if _is_file(candidate):
            return candidate.resolve()
    raise ModelError(robot, "robot", f"an existing URDF file or one of the robots {known_robots()}")
