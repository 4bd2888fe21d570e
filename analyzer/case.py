"""Case files (``cases/*.toml``): loading and validation of the top-level keys.

A case is read once into a frozen :class:`Case`; everything that needs the robot model
(task tables, frames, joint names, controller options) is validated by
:func:`analyzer.simulation.prepare`, still before anything is written to disk.

Top-level keys (the contract; extend, don't rename):

=====================  =========  ===========================================================
key                    required   meaning
=====================  =========  ===========================================================
name                   yes        run name, also the output folder name
description            no         one line shown by ``analyzer list``
robot                  yes        URDF path, relative to the case file, then the repo root
level                  yes        ``velocity`` | ``acceleration`` | ``torque``
controller             yes        a key of :data:`analyzer.controllers.CONTROLLERS`
transition             no         ``abrupt`` (default) | ``linear`` | ``idv`` | ``hqp`` | ...
duration               yes        simulated time in s (> 0)
dt                     yes        control period in s (> 0, < duration)
integrator             no         ``euler`` (velocity default) | ``semi_implicit_euler``
                                  (acceleration/torque default) | ``rk4``
profile                no         default time profile of transitions (``cubic``)
on_failure             no         ``hold`` (default: keep the last good command) | ``stop``
[initial]              yes        ``q`` (nq numbers), ``dq`` (optional, zeros)
[[tasks]]              yes        task tables, see :mod:`analyzer.tasks`
[[schedule]]           yes        ``t``, ``stack`` (levels, highest first), ``duration``,
                                  ``profile``; the first entry has t = 0
[controller_options]   no         passed to the controller's constructor
[log]                  no         ``tf_rate_hz`` (default 100)
[paper]                no         free-form strings/numbers quoted by the report
=====================  =========  ===========================================================
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analyzer.activation import PROFILES
from analyzer.errors import CaseError
from analyzer.stack import Stack, as_stack

REPO_ROOT = Path(__file__).resolve().parents[1]
CASES_DIR = REPO_ROOT / "cases"
LEVELS = ("velocity", "acceleration", "torque")
INTEGRATORS = ("euler", "semi_implicit_euler", "rk4")
FAILURE_POLICIES = ("hold", "stop")

_MISSING = object()
_TOP_KEYS = {
    "name",
    "description",
    "robot",
    "level",
    "controller",
    "transition",
    "duration",
    "dt",
    "integrator",
    "profile",
    "on_failure",
    "initial",
    "tasks",
    "schedule",
    "controller_options",
    "log",
    "paper",
}


@dataclass(frozen=True)
class ScheduleEntry:
    """The stack from time ``t`` on, reached over ``duration`` seconds with ``profile``."""

    t: float
    duration: float
    stack: Stack
    profile: str


@dataclass(frozen=True)
class Case:
    """A validated case file (top-level keys only; task tables are kept raw)."""

    file: Path | None
    name: str
    description: str
    robot: Path
    level: str
    controller: str
    transition: str
    duration: float
    dt: float
    integrator: str
    on_failure: str
    initial_q: tuple[float, ...]
    initial_dq: tuple[float, ...] | None
    tasks: tuple[Mapping[str, Any], ...]
    schedule: tuple[ScheduleEntry, ...]
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    tf_rate_hz: float = 100.0
    paper: Mapping[str, Any] = field(default_factory=dict)
    raw: Mapping[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of control steps of the run."""
        return round(self.duration / self.dt)

    def error(self, key: str, expected: str, value: Any = None) -> CaseError:
        """A :class:`CaseError` about ``key`` of this case."""
        return CaseError(self.file, key, expected, value)


def resolve_case_path(name_or_path: str | Path) -> Path:
    """A case path, or a case name looked up in ``cases/`` (``planar_insertion_idv``).

    Raises:
        CaseError: no such file and no case of that name.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    for candidate in (CASES_DIR / p, CASES_DIR / f"{p}.toml"):
        if candidate.is_file():
            return candidate
    raise CaseError(p, "case", "an existing case file or the name of a case in cases/", str(p))


def list_cases() -> list[Path]:
    """Every case file shipped in ``cases/``, sorted by name."""
    return sorted(CASES_DIR.glob("*.toml"))


def load_case(path: str | Path) -> Case:
    """Read and validate a case file (top-level keys, schedule, initial state).

    Raises:
        CaseError: naming the file, the key path and what was expected.
    """
    path = resolve_case_path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(path, "<toml>", f"valid TOML ({exc})") from None
    return parse_case(raw, path)


def parse_case(raw: Mapping[str, Any], file: Path | None = None) -> Case:
    """Validate an already-parsed case table (see :func:`load_case`)."""
    v = _Validator(file)
    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise CaseError(file, unknown[0], f"one of {sorted(_TOP_KEYS)}", unknown[0])
    name = v.string(raw, "name")
    level = v.choice(raw, "level", LEVELS)
    duration = v.positive(raw, "duration")
    dt = v.positive(raw, "dt")
    if dt >= duration:
        raise CaseError(file, "dt", f"a control period smaller than duration = {duration}", dt)
    default_integrator = "euler" if level == "velocity" else "semi_implicit_euler"
    profile = v.choice(raw, "profile", tuple(PROFILES), default="cubic")

    initial = v.table(raw, "initial")
    extra = sorted(set(initial) - {"q", "dq"})
    if extra:
        raise CaseError(file, f"initial.{extra[0]}", "only keys q and dq", extra[0])
    q0 = v.numbers(initial, "q", "initial.q")
    dq0 = v.numbers(initial, "dq", "initial.dq") if "dq" in initial else None
    if dq0 is not None and len(dq0) != len(q0):
        raise CaseError(file, "initial.dq", f"{len(q0)} numbers (as initial.q)", list(dq0))

    tasks = raw.get("tasks")
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, dict) for t in tasks):
        raise CaseError(file, "tasks", "a non-empty array of tables [[tasks]]", tasks)
    names: dict[str, int] = {}
    for i, t in enumerate(tasks):
        tname = t.get("name")
        if not isinstance(tname, str) or not tname:
            raise CaseError(file, f"tasks[{i}].name", "a non-empty string", tname)
        if tname in names:
            raise CaseError(
                file, f"tasks[{i}].name", f"a unique name (tasks[{names[tname]}])", tname
            )
        names[tname] = i

    schedule = _parse_schedule(raw.get("schedule"), file, set(names), profile, duration)

    log = v.table(raw, "log", required=False)
    tf_rate = float(log.get("tf_rate_hz", 100.0))
    if not tf_rate > 0:
        raise CaseError(file, "log.tf_rate_hz", "a positive number", tf_rate)
    return Case(
        file=file,
        name=name,
        description=v.string(raw, "description", default=""),
        robot=_resolve_robot(v.string(raw, "robot"), file),
        level=level,
        controller=v.string(raw, "controller"),
        transition=v.string(raw, "transition", default="abrupt"),
        duration=duration,
        dt=dt,
        integrator=v.choice(raw, "integrator", INTEGRATORS, default=default_integrator),
        on_failure=v.choice(raw, "on_failure", FAILURE_POLICIES, default="hold"),
        initial_q=q0,
        initial_dq=dq0,
        tasks=tuple(tasks),
        schedule=schedule,
        controller_options=dict(v.table(raw, "controller_options", required=False)),
        tf_rate_hz=tf_rate,
        paper=dict(v.table(raw, "paper", required=False)),
        raw=dict(raw),
    )


def _parse_schedule(
    entries: Any, file: Path | None, task_names: set[str], profile: str, duration: float
) -> tuple[ScheduleEntry, ...]:
    if not isinstance(entries, list) or not entries:
        raise CaseError(file, "schedule", "a non-empty array of tables [[schedule]]", entries)
    out: list[ScheduleEntry] = []
    busy_until = 0.0
    for i, e in enumerate(entries):
        key = f"schedule[{i}]"
        if not isinstance(e, dict):
            raise CaseError(file, key, "a table with t, stack and optional duration", e)
        extra = sorted(set(e) - {"t", "stack", "duration", "profile"})
        if extra:
            raise CaseError(file, f"{key}.{extra[0]}", "only keys t, stack, duration, profile")
        v = _Validator(file)
        t = v.number(e, "t", f"{key}.t")
        dur = v.number(e, "duration", f"{key}.duration", default=0.0)
        if dur < 0:
            raise CaseError(file, f"{key}.duration", "a duration >= 0 s", dur)
        if i == 0 and t != 0.0:
            raise CaseError(file, f"{key}.t", "0 for the first schedule entry", t)
        if i > 0 and t < busy_until:
            raise CaseError(
                file, f"{key}.t", f"a time >= {busy_until} (end of the previous transition)", t
            )
        if t > duration:
            raise CaseError(file, f"{key}.t", f"a time within the run duration {duration} s", t)
        busy_until = t + dur
        stack = e.get("stack")
        if (
            not isinstance(stack, list)
            or not all(isinstance(level, list) and level for level in stack)
            or not all(isinstance(n, str) for level in stack for n in level)
        ):
            raise CaseError(
                file, f"{key}.stack", 'a list of levels, each a list of task names: [["ee"]]', stack
            )
        seen: set[str] = set()
        for j, level in enumerate(stack):
            for n in level:
                if n not in task_names:
                    raise CaseError(
                        file,
                        f"{key}.stack[{j}]",
                        f"names of tasks defined in [[tasks]] ({sorted(task_names)})",
                        n,
                    )
                if n in seen:
                    raise CaseError(file, f"{key}.stack[{j}]", "each task at most once", n)
                seen.add(n)
        prof = e.get("profile", profile)
        if prof not in PROFILES:
            raise CaseError(file, f"{key}.profile", f"one of {sorted(PROFILES)}", prof)
        out.append(ScheduleEntry(t=t, duration=dur, stack=as_stack(stack), profile=prof))
    return tuple(out)


def _resolve_robot(robot: str, file: Path | None) -> Path:
    candidates = []
    if file is not None:
        candidates.append(Path(file).parent / robot)
    candidates += [REPO_ROOT / robot, Path.cwd() / robot]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise CaseError(
        file,
        "robot",
        "an existing URDF file (relative to the case file, then the repo root)",
        robot,
    )


class _Validator:
    """Small typed getters that raise CaseError with the key path."""

    def __init__(self, file: Path | None) -> None:
        self.file = file

    def _get(self, table: Mapping[str, Any], key: str, path: str, default: Any) -> Any:
        if key in table:
            return table[key]
        if default is _MISSING:
            raise CaseError(self.file, path, "a value (required key is missing)")
        return default

    def string(self, table, key, path=None, default=None) -> str:
        path = path or key
        val = self._get(table, key, path, _MISSING if default is None else default)
        if not isinstance(val, str):
            raise CaseError(self.file, path, "a string", val)
        return val

    def choice(self, table, key, choices, default=None, path=None) -> str:
        path = path or key
        val = self._get(table, key, path, _MISSING if default is None else default)
        if val not in choices:
            raise CaseError(self.file, path, f"one of {list(choices)}", val)
        return val

    def number(self, table, key, path=None, default: Any = None) -> float:
        path = path or key
        val = self._get(table, key, path, _MISSING if default is None else default)
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise CaseError(self.file, path, "a finite number", val)
        return float(val)

    def positive(self, table, key, path=None) -> float:
        val = self.number(table, key, path)
        if val <= 0:
            raise CaseError(self.file, path or key, "a positive number", val)
        return val

    def numbers(self, table, key, path=None) -> tuple[float, ...]:
        path = path or key
        val = self._get(table, key, path, _MISSING)
        if (
            not isinstance(val, list)
            or not val
            or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in val
            )
        ):
            raise CaseError(self.file, path, "a non-empty list of finite numbers", val)
        return tuple(float(x) for x in val)

    def table(self, table, key, required=True) -> Mapping[str, Any]:
        if key not in table:
            if required:
                raise CaseError(self.file, key, "a table (required key is missing)")
            return {}
        val = table[key]
        if not isinstance(val, dict):
            raise CaseError(self.file, key, "a table", val)
        return val
