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
robot                  yes        URDF path (relative to the case file, then the repo root),
                                  a name in ``robots/``, or ``example-robot-data:<name>``
                                  (analyzer.model.paths)
level                  yes        ``velocity`` | ``acceleration`` | ``torque``
controller             yes        a key of :data:`analyzer.controllers.CONTROLLERS`
transition             no         ``abrupt`` (default) | ``linear`` | ``idv`` | ``hqp`` | ...
duration               yes        simulated time in s (> 0)
dt                     yes        control period in s (> 0, < duration)
integrator             no         ``euler`` (velocity default) | ``semi_implicit_euler``
                                  (acceleration/torque default) | ``rk4``
profile                no         default time profile of transitions (``cubic``)
on_failure             no         ``brake`` (default: a command that stops the joints) | ``hold``
                                  (the last good command) | ``stop`` (analyzer.simulation.fallback)
[envelope]             no         ``joint_margin`` (rad or m beyond the URDF range, default 0.2),
                                  ``velocity_factor`` (x the URDF velocity limit, default 10): a
                                  state outside it ends the run as diverged
                                  (analyzer.simulation.envelope)
base                   no         ``fixed`` (default: the root link welded to the world) |
                                  ``floating`` (a free-flyer base, analyzer.model.robot_model)
[initial]              yes        ``q`` (nq numbers), ``dq`` (optional, zeros); ``posture``,
                                  ``base_position``, ``base_rpy``: analyzer.initial
[[tasks]]              yes        task tables, see :mod:`analyzer.tasks`
[[schedule]]           yes        ``t``, ``stack`` (levels, highest first), ``duration``,
                                  ``profile``; the first entry has t = 0
[controller_options]   no         passed to the controller's constructor
[log]                  no         ``tf_rate_hz`` (default 100)
[paper]                no         free-form strings/numbers quoted by the report
=====================  =========  ===========================================================
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analyzer.activation import PROFILES
from analyzer.case_table import CaseTable
from analyzer.errors import CaseError, ModelError, did_you_mean
from analyzer.initial import read_initial
from analyzer.model.paths import REPO_ROOT
from analyzer.stack import Stack, as_stack

CASES_DIR = REPO_ROOT / "cases"
LEVELS = ("velocity", "acceleration", "torque")
INTEGRATORS = ("euler", "semi_implicit_euler", "rk4")
BASES = ("fixed", "floating")
"""Values of ``base``, the default first."""
FAILURE_POLICIES = ("brake", "hold", "stop")
"""Values of ``on_failure``, the default first (:mod:`analyzer.simulation.fallback`)."""
DEFAULT_JOINT_MARGIN = 0.2
"""``envelope.joint_margin``: how far beyond its URDF range a joint may go, rad (or m)."""
DEFAULT_VELOCITY_FACTOR = 10.0
"""``envelope.velocity_factor``: how many times its URDF velocity limit a joint may move."""
MAX_STEPS = 10**9
"""Most control steps a case may have (duration / dt): 5.8 days of simulated time at 2 kHz."""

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
    "envelope",
    "initial",
    "base",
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
    joint_margin: float = DEFAULT_JOINT_MARGIN
    velocity_factor: float = DEFAULT_VELOCITY_FACTOR
    paper: Mapping[str, Any] = field(default_factory=dict)
    raw: Mapping[str, Any] = field(default_factory=dict)
    base: str = "fixed"
    initial_posture: str | None = None
    initial_base_position: tuple[float, ...] | None = None
    initial_base_rpy: tuple[float, ...] | None = None

    @property
    def floating(self) -> bool:
        """True for a floating-base case (``base = "floating"``)."""
        return self.base == "floating"

    @property
    def steps(self) -> int:
        """Number of control steps of the run."""
        return round(self.duration / self.dt)

    def error(self, key: str, expected: str, value: Any = None) -> CaseError:
        """A :class:`CaseError` about ``key`` of this case."""
        return CaseError(self.file, key, expected, value)

    def with_controller_options(self, **options: Any) -> Case:
        """This case with its ``[controller_options]`` updated by ``options``.

        For sweeps and comparisons, e.g. ``case.with_controller_options(solver="daqp")``;
        the options are validated when the case is prepared.
        """
        merged = {**dict(self.controller_options), **options}
        return dataclasses.replace(self, controller_options=merged)

    def with_values(self, values: Mapping[str, Any]) -> Case:
        """This case with dotted keys set in its raw table, re-read like a case file.

        Keys (the grammar of ``analyzer sweep --set``): a top-level key (``dt``,
        ``duration``, ``controller``, ``transition``, ...), a key inside a top-level table
        (``controller_options.<option>``, ``initial.q``, ``log.tf_rate_hz``),
        ``tasks.<task name>.<key>`` (the task chosen by its ``name``; deeper keys walk nested
        tables: ``tasks.jl1.activation.buffer``), ``schedule.<i>.<key>`` (0-based entry)
        and ``schedule.*.<key>`` (every entry after the first). Example::

            case.with_values({"dt": 0.001, "tasks.ee.gain": 10.0})

        The values are applied to a deep copy of :attr:`raw`, which is validated again by
        :func:`parse_case` (the reader of case files), so the result logs the applied
        values in its ``analyzer.case`` metadata. The name and the file are kept. Keys that
        need the robot model (task keys, controller options) are checked when the case is
        prepared (:func:`analyzer.simulation.prepare`).

        Args:
            values: dotted key -> TOML value (number, string, bool, list or table).

        Returns:
            A new, validated case; this one is left unchanged.

        Raises:
            CaseError: an unknown key (naming the closest existing names) or a value the
                case reader refuses (naming the key path).
        """
        raw = copy.deepcopy(dict(self.raw))
        for key, value in values.items():
            _set_dotted(raw, key, value, self.file)
        return parse_case(raw, self.file)


def _closest(word: str, names: list[str]) -> str:
    close = difflib.get_close_matches(word, names, n=3, cutoff=0.5)
    return f"closest: {', '.join(close)}; " if close else ""


def _set_dotted(raw: dict[str, Any], key: str, value: Any, file: Path | None) -> None:
    """Set dotted ``key`` (grammar of :meth:`Case.with_values`) in ``raw`` in place."""
    parts = key.split(".")
    head = parts[0]
    if not all(parts) or head not in _TOP_KEYS:
        names = sorted(_TOP_KEYS)
        raise CaseError(file, key, f"a case key ({_closest(head, names)}one of {names})", key)
    if head == "tasks":
        tasks = [t for t in raw.get("tasks", []) if isinstance(t, dict)]
        names = [str(t.get("name")) for t in tasks]
        if len(parts) < 3:
            raise CaseError(file, key, "tasks.<task name>.<key>", key)
        if parts[1] not in names:
            raise CaseError(
                file, key, f"the name of a task ({_closest(parts[1], names)}tasks: {names})", key
            )
        _set_nested(tasks[names.index(parts[1])], parts[2:], value, key, file)
        return
    if head == "schedule":
        entries = raw.get("schedule", [])
        n = len(entries) if isinstance(entries, list) else 0
        if len(parts) < 3 or not (parts[1] == "*" or parts[1].isdigit()):
            raise CaseError(file, key, "schedule.<i>.<key> or schedule.*.<key>", key)
        chosen = range(1, n) if parts[1] == "*" else [int(parts[1])]
        if not chosen or max(chosen) >= n or not all(isinstance(entries[i], dict) for i in chosen):
            raise CaseError(file, key, f"an entry of the schedule (0 to {n - 1}; * = 1 on)", key)
        for i in chosen:
            _set_nested(entries[i], parts[2:], value, key, file)
        return
    _set_nested(raw, parts, value, key, file)


def _set_nested(table: dict[str, Any], parts: list[str], value: Any, key: str, file) -> None:
    """``table[parts[0]][parts[1]]... = value``, creating missing intermediate tables."""
    for i, part in enumerate(parts[:-1]):
        sub = table.setdefault(part, {})
        if not isinstance(sub, dict):
            path = ".".join(parts[: i + 1])
            raise CaseError(file, key, f"{path} to be a table to set a key in", sub)
        table = sub
    table[parts[-1]] = copy.deepcopy(value)


def resolve_case_path(name_or_path: str | Path) -> Path:
    """A case path, or a case name looked up in ``cases/`` (``planar_insertion_idv``).

    Raises:
        CaseError: no such file and no case of that name.
    """
    p = Path(name_or_path)
    for candidate in (p, CASES_DIR / p, CASES_DIR / f"{p}.toml"):
        if _is_file(candidate):
            return candidate
    hint = did_you_mean(p.stem, (c.stem for c in list_cases()))
    expected = "an existing case file or the name of a case in cases/ (see analyzer list)"
    raise CaseError(p, "case", f"{expected}{f'; {hint}' if hint else ''}", str(p))


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False also for names the OS refuses (too long, ...)."""
    try:
        return path.is_file()
    except OSError:
        return False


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
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CaseError(path, "<toml>", f"valid UTF-8 TOML ({exc})") from None
    except OSError as exc:
        raise CaseError(path, "<file>", f"a readable case file ({exc.strerror})") from None
    return parse_case(raw, path)


def parse_case(raw: Mapping[str, Any], file: Path | None = None) -> Case:
    """Validate an already-parsed case table (see :func:`load_case`)."""
    top = CaseTable(raw, "", file)
    top.check_keys(_TOP_KEYS)
    name = top.string("name")
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,255}", name) or name in {".", ".."}:
        raise top.error("name", "a folder-safe name (letters, digits, _ . -; <= 255)", name)
    level = top.string("level", LEVELS)
    duration = top.number("duration", positive=True)
    dt = top.number("dt", positive=True)
    if dt >= duration:
        raise top.error("dt", f"a control period smaller than duration = {duration}", dt)
    steps = duration / dt
    if not steps <= MAX_STEPS:  # also catches inf (1e308 s / 5e-4 s): round() would raise
        raise top.error("dt", f"at most {MAX_STEPS:.0e} steps (duration / dt)", dt)
    if abs(steps - round(steps)) > 1e-6:
        raise top.error("dt", f"a period that divides duration = {duration} s", dt)
    default_integrator = "euler" if level == "velocity" else "semi_implicit_euler"
    profile = top.string("profile", PROFILES, default="cubic")

    base = top.string("base", BASES, default=BASES[0])
    initial = read_initial(top.table("initial"), base)

    tasks = raw.get("tasks")
    if not isinstance(tasks, list) or not tasks or not all(isinstance(t, dict) for t in tasks):
        raise top.error("tasks", "a non-empty array of tables [[tasks]]", tasks)
    names: dict[str, int] = {}
    for i, t in enumerate(tasks):
        tname = CaseTable(t, f"tasks[{i}]", file).string("name")
        if tname in names:
            raise CaseError(
                file, f"tasks[{i}].name", f"a unique name (tasks[{names[tname]}])", tname
            )
        names[tname] = i

    schedule = _parse_schedule(raw.get("schedule"), file, set(names), profile, duration, dt)
    log = _optional_table(top, "log")
    log.check_keys({"tf_rate_hz"})
    envelope = _optional_table(top, "envelope")
    envelope.check_keys({"joint_margin", "velocity_factor"})
    return Case(
        file=file,
        name=name,
        description=top.string("description") if top.has("description") else "",
        robot=_resolve_robot(top.string("robot"), file),
        level=level,
        controller=top.string("controller"),
        transition=top.string("transition", default="abrupt"),
        duration=duration,
        dt=dt,
        integrator=top.string("integrator", INTEGRATORS, default=default_integrator),
        on_failure=top.string("on_failure", FAILURE_POLICIES, default=FAILURE_POLICIES[0]),
        initial_q=initial.q,
        initial_dq=initial.dq,
        tasks=tuple(tasks),
        schedule=schedule,
        controller_options=dict(_optional_table(top, "controller_options").data),
        tf_rate_hz=log.number("tf_rate_hz", 100.0, positive=True),
        joint_margin=envelope.number("joint_margin", DEFAULT_JOINT_MARGIN, positive=True),
        velocity_factor=envelope.number("velocity_factor", DEFAULT_VELOCITY_FACTOR, positive=True),
        paper=dict(_optional_table(top, "paper").data),
        raw=dict(raw),
        base=base,
        initial_posture=initial.posture,
        initial_base_position=initial.base_position,
        initial_base_rpy=initial.base_rpy,
    )


def _optional_table(top: CaseTable, name: str) -> CaseTable:
    return top.table(name) if top.has(name) else CaseTable({}, top.key(name), top.file)


def _parse_schedule(
    entries: Any,
    file: Path | None,
    task_names: set[str],
    profile: str,
    duration: float,
    dt: float,
) -> tuple[ScheduleEntry, ...]:
    if not isinstance(entries, list) or not entries:
        raise CaseError(file, "schedule", "a non-empty array of tables [[schedule]]", entries)
    out: list[ScheduleEntry] = []
    busy_until = 0.0
    for i, e in enumerate(entries):
        key = f"schedule[{i}]"
        if not isinstance(e, dict):
            raise CaseError(file, key, "a table with t, stack and optional duration", e)
        entry = CaseTable(e, key, file)
        entry.check_keys({"t", "stack", "duration", "profile"})
        t = entry.number("t", nonnegative=True)
        dur = entry.number("duration", 0.0, nonnegative=True)
        if i == 0 and t != 0.0:
            raise entry.error("t", "0 for the first schedule entry", t)
        if i > 0 and (t < busy_until or t <= out[-1].t):
            raise entry.error(
                "t", f"a time > {out[-1].t} and >= {busy_until} (end of the previous transition)", t
            )
        if t >= duration:
            raise entry.error("t", f"a time before the end of the run ({duration} s)", t)
        if 0.0 < dur < dt:
            raise entry.error("duration", f"0 (abrupt) or at least one period dt = {dt} s", dur)
        busy_until = t + dur
        stack = e.get("stack")
        if (
            not isinstance(stack, list)
            or not stack
            or not all(isinstance(level, list) and level for level in stack)
            or not all(isinstance(n, str) for level in stack for n in level)
        ):
            raise entry.error(
                "stack", 'a list of levels, each a list of task names: [["ee"]]', stack
            )
        seen: set[str] = set()
        for j, level in enumerate(stack):
            for n in level:
                if n not in task_names:
                    hint = did_you_mean(n, task_names)
                    raise CaseError(
                        file,
                        f"{key}.stack[{j}]",
                        f"names of tasks defined in [[tasks]] ({sorted(task_names)})"
                        + (f" ({hint})" if hint else ""),
                        n,
                    )
                if n in seen:
                    raise CaseError(file, f"{key}.stack[{j}]", "each task at most once", n)
                seen.add(n)
        prof = entry.string("profile", PROFILES, default=profile)
        out.append(ScheduleEntry(t=t, duration=dur, stack=as_stack(stack), profile=prof))
    return tuple(out)


def _resolve_robot(robot: str, file: Path | None) -> Path:
    """The case's URDF (:func:`analyzer.model.paths.resolve_robot`), or a CaseError."""
    from analyzer.model.paths import resolve_robot

    try:
        return resolve_robot(robot, None if file is None else Path(file).parent)
    except ModelError:
        raise CaseError(
            file,
            "robot",
            "an existing URDF file (relative to the case file, then the repo root, then the "
            "working directory), the name of a robot in robots/, or "
            "'example-robot-data:<solo12|go2|g1|talos or a path in its robots folder>'",
            robot,
        ) from None


def check_unique_names(cases: list[Case]) -> None:
    """Two cases of one run must not write the same result folder ``<out>/<name>``.

    Raises:
        CaseError: on the second case with a name already taken.
    """
    seen: dict[str, Path | None] = {}
    for c in cases:
        if c.name in seen:
            raise c.error("name", f"a name not used by {seen[c.name]} in the same run", c.name)
        seen[c.name] = c.file
