"""Where a robot's URDF is: the one rule every entry point (case files, ``analyzer codegen``)
uses to turn a ``robot`` string into a file.

A ``robot`` string is a path (relative to the case file, the repo root or the working
directory), the name of a shipped robot (``planar3`` = ``robots/planar3.urdf``), or a robot
of the ``example-robot-data`` package (a dependency: its URDFs, meshes and SRDFs are used
where pip installed them, nothing is copied):

* ``example-robot-data:<name>`` with a short name of :data:`EXAMPLE_ROBOTS` (``solo12``,
  ``go2``, ``g1``, ``talos``), or
* ``example-robot-data:<path>`` with a URDF path inside its ``robots`` folder
  (``example-robot-data:solo_description/robots/solo12.urdf``).
"""

from __future__ import annotations

from pathlib import Path

from analyzer.errors import ModelError

REPO_ROOT = Path(__file__).resolve().parents[2]
ROBOTS_DIR = REPO_ROOT / "robots"
"""The shipped URDFs; a bare name ``planar3`` means ``robots/planar3.urdf``."""


EXAMPLE_ROBOT_DATA = "example-robot-data:"
"""Prefix of a robot of the ``example-robot-data`` package."""

EXAMPLE_ROBOTS: dict[str, str] = {
    "solo12": "solo_description/robots/solo12.urdf",
    "go2": "go2_description/urdf/go2.urdf",
    "g1": "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
}
"""Short names of ``example-robot-data`` robots: their URDF inside its ``robots`` folder."""


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` package.

    Raises:
        ModelError: the package is not installed.
    """
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ModelError(
            "example-robot-data", "package", "installed (pip install example-robot-data)"
        ) from None
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def known_robots() -> list[str]:
    """Names of the shipped robots (``robots/*.urdf``)."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.urdf"))


def robot_candidates(robot: str, relative_to: Path | None = None) -> list[Path]:
    """The files ``robot`` may name, in the order they are tried: relative to
    ``relative_to`` (the case file's folder), to the repo root, to the working directory,
    then a shipped robot's name (``robots/<name>.urdf``)."""
    if robot.startswith(EXAMPLE_ROBOT_DATA):
        name = robot[len(EXAMPLE_ROBOT_DATA) :]
        return [example_robot_data_dir() / EXAMPLE_ROBOTS.get(name, name)]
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
    if robot.startswith(EXAMPLE_ROBOT_DATA):
        raise ModelError(
            robot,
            "robot",
            f"{EXAMPLE_ROBOT_DATA}<name> with a name of {sorted(EXAMPLE_ROBOTS)} or a URDF path "
            f"inside {example_robot_data_dir()}",
        )
    raise ModelError(robot, "robot", f"an existing URDF file or one of the robots {known_robots()}")
