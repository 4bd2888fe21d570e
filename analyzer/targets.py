"""Reference trajectories of tasks: pure functions of time returning (x_d, ẋ_d, ẍ_d).

The ``target`` key of a task table is one of

* a list of numbers: a constant target;
* the string ``"initial"``: hold the task value at the initial state, ``x0``;
* a table with a ``type`` (see :data:`TARGET_TYPES`):

  - ``{type = "constant", value = [...]}``;
  - ``{type = "relative", offset = [...], duration = T, profile = "cubic", start = t0}``:
    ``x0 + offset`` reached along the profile over ``T`` s from ``t0`` (``T = 0``: a step at
    ``t0``), e.g. "+10 cm in x from the initial pose";
  - ``{type = "line", to = [...] | offset = [...], from = [...], start, duration, profile}``:
    from ``from`` (default ``x0``) to ``to`` (or ``from + offset``);
  - ``{type = "ellipse", center = [...] | "initial", radii = [a, b], plane = "xy",
    period = P, start = t0, phase = φ}``: a closed ellipse, see :class:`Ellipse`; the
    plane letters name components 0, 1, 2 of the target vector (x, y, z of a position
    task, in its ``axes`` order; the first three entries of a joint target).

Every target is a frozen dataclass with ``reference(t, x0) -> (x, xd, xdd)`` (numpy arrays
of the task dimension, units of the task value per s^0, s^1, s^2) and ``steady_span(t)``:
the closed interval around ``t`` over which the reference does not change (None while it
moves), which lets the run loop skip evaluating it. Derivatives are analytic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analyzer.activation import PROFILE_RATES, PROFILES, profile_value
from analyzer.case_table import CaseTable, as_vector
from analyzer.errors import CaseError

Reference = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(x_d, ẋ_d, ẍ_d) of one target at one instant."""

Span = tuple[float, float]
"""A closed time interval ``(t_lo, t_hi)`` in s over which a reference is constant: every
time in it gives bit-identical numbers (``steady_span`` of a target, for caching)."""

ALWAYS: Span = (-math.inf, math.inf)


def _before(t: float) -> float:
    """The largest float below ``t``: the closed end of "every time before t"."""
    return math.nextafter(t, -math.inf)


# ------------------------------------------------------------------------------ targets


def _array(values: tuple[float, ...] | None, fallback: np.ndarray) -> np.ndarray:
    return np.array(fallback if values is None else values, dtype=float)


@dataclass(frozen=True)
class Constant:
    """A constant target; ``value = None`` holds the initial value ``x0`` ("initial")."""

    value: tuple[float, ...] | None = None

    def reference(self, t: float, x0: np.ndarray) -> Reference:
        """(x_d, 0, 0)."""
        x = _array(self.value, x0)
        return x, np.zeros_like(x), np.zeros_like(x)

    def steady_span(self, t: float) -> Span:
        """Constant at every time."""
        return ALWAYS


@dataclass(frozen=True)
class Line:
    """A straight move from ``origin`` to ``goal`` along a time profile.

    ``origin = None`` starts from ``x0``; ``goal = None`` ends at ``origin + offset``
    (that is the "relative" target). With ``s = (t - start) / duration`` and the profile
    ``h(s)``: ``x = a + (b - a) h``, ``ẋ = (b - a) h' / T``, ``ẍ = (b - a) h'' / T²``.
    ``duration = 0`` is a step at ``start`` (zero derivatives).
    """

    origin: tuple[float, ...] | None
    goal: tuple[float, ...] | None
    offset: tuple[float, ...] | None
    start: float = 0.0
    duration: float = 0.0
    profile: str = "cubic"

    def reference(self, t: float, x0: np.ndarray) -> Reference:
        """Position, velocity and acceleration of the move at time ``t`` (s)."""
        a = _array(self.origin, x0)
        b = _array(self.goal, a + np.asarray(self.offset, dtype=float))
        if self.duration <= 0.0:
            h, rate, accel = float(t >= self.start), 0.0, 0.0
        else:
            h, rate, accel = profile_value(self.profile, (t - self.start) / self.duration)
            rate, accel = rate / self.duration, accel / self.duration**2
        return a + (b - a) * h, (b - a) * rate, (b - a) * accel

    def steady_span(self, t: float) -> Span | None:
        """Before the move (h = 0) and after it (h = 1) the reference is constant.

        Decided on the same expression ``(t - start) / duration`` as :meth:`reference`
        (monotone in t under rounding), so every time of the span gives the same bits.
        """
        if self.duration <= 0.0:  # a step at start
            return (t, math.inf) if t >= self.start else (-math.inf, _before(self.start))
        s = (t - self.start) / self.duration
        if s >= 1.0:
            return (t, math.inf)
        return (-math.inf, self.start) if s <= 0.0 else None


@dataclass(frozen=True)
class Ellipse:
    """A closed ellipse in the plane of two components of the target vector.

    With ``θ(t) = phase + 2π (t - start) / period`` for ``t >= start`` (``θ = phase`` and
    zero derivatives before ``start``), ``e1``, ``e2`` the unit vectors of the two plane
    components and ``c`` the center:

        x = c + a cos θ e1 + b sin θ e2
        ẋ = ω (-a sin θ e1 + b cos θ e2),  ẍ = -ω² (a cos θ e1 + b sin θ e2),  ω = 2π/P

    Decision (the center): ``center = [...]`` is absolute (the other components of x
    are those of the center); ``center = "initial"`` puts the center at ``x0`` (the target
    then starts at ``x0 + a e1`` for phase 0: a jump of ``a`` from the initial value);
    without ``center`` the ellipse passes through ``x0`` at ``t = start``:
    ``c = x0 - (a cos φ e1 + b sin φ e2)``, so the trajectory starts exactly at ``x0``
    (continuous in position; the velocity jumps from 0 to ``ω b e2`` for φ = 0).

    Attributes:
        center: absolute center, or None (see ``mode``).
        mode: ``"absolute"``, ``"initial"`` (center = x0) or ``"start"`` (through x0).
        radii: semi-axes (a, b) along e1 and e2, in units of the target.
        plane: indices of the two components (``plane = "xz"`` -> (0, 2)).
        period: P in s (> 0).
        start: t0 in s.
        phase: φ in rad.
    """

    center: tuple[float, ...] | None
    mode: str
    radii: tuple[float, float]
    plane: tuple[int, int]
    period: float
    start: float = 0.0
    phase: float = 0.0

    def _offset(self, theta: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        cos_part, sin_part = np.zeros(n), np.zeros(n)
        cos_part[self.plane[0]] = self.radii[0] * math.cos(theta)
        sin_part[self.plane[1]] = self.radii[1] * math.sin(theta)
        return cos_part, sin_part

    def reference(self, t: float, x0: np.ndarray) -> Reference:
        """Position, velocity and acceleration on the ellipse at time ``t`` (s)."""
        x0 = np.asarray(x0, dtype=float)
        n = x0.shape[0]
        if self.mode == "absolute":
            center = np.array(self.center, dtype=float)
        elif self.mode == "initial":
            center = x0.copy()
        else:  # "start": through x0 at t = start
            cos0, sin0 = self._offset(self.phase, n)
            center = x0 - cos0 - sin0
        omega = 2.0 * math.pi / self.period if t >= self.start else 0.0
        theta = self.phase + omega * (t - self.start)
        cos_part, sin_part = self._offset(theta, n)
        # d/dθ (a cos θ e1 + b sin θ e2) = -a sin θ e1 + b cos θ e2
        tangent = np.zeros(n)
        tangent[self.plane[0]] = -self.radii[0] * math.sin(theta)
        tangent[self.plane[1]] = self.radii[1] * math.cos(theta)
        return center + cos_part + sin_part, omega * tangent, -(omega**2) * (cos_part + sin_part)

    def steady_span(self, t: float) -> Span | None:
        """At rest (θ = phase) before ``start``, moving from it on."""
        return (-math.inf, _before(self.start)) if t < self.start else None


Target = Constant | Line | Ellipse
"""Any reference trajectory: ``reference(t, x0) -> (x_d, ẋ_d, ẍ_d)``."""


# ------------------------------------------------------------------------------ parsing

_TIMING_KEYS = ("start", "duration", "profile")


def _tuple(table: CaseTable, name: str, dim: int) -> tuple[float, ...]:
    return tuple(float(x) for x in table.vector(name, dim))


def _profile(table: CaseTable) -> str:
    name = table.string("profile", choices=sorted(PROFILE_RATES), default="cubic")
    if name not in PROFILES:
        raise table.error("profile", f"one of {sorted(PROFILES)}", name)
    return name


def _parse_constant(table: CaseTable, dim: int) -> Target:
    table.check_keys(("type", "value"))
    return Constant(_tuple(table, "value", dim))


def _parse_relative(table: CaseTable, dim: int) -> Target:
    table.check_keys(("type", "offset", *_TIMING_KEYS))
    return Line(
        origin=None,
        goal=None,
        offset=_tuple(table, "offset", dim),
        start=table.number("start", 0.0),
        duration=table.number("duration", 0.0, nonnegative=True),
        profile=_profile(table),
    )


def _parse_line(table: CaseTable, dim: int) -> Target:
    table.check_keys(("type", "from", "to", "offset", *_TIMING_KEYS))
    if table.has("to") == table.has("offset"):
        raise table.error("to", "exactly one of 'to' and 'offset'", table.get("to", None))
    return Line(
        origin=_tuple(table, "from", dim) if table.has("from") else None,
        goal=_tuple(table, "to", dim) if table.has("to") else None,
        offset=_tuple(table, "offset", dim) if table.has("offset") else None,
        start=table.number("start", 0.0),
        duration=table.number("duration", 0.0, nonnegative=True),
        profile=_profile(table),
    )


def _parse_ellipse(table: CaseTable, dim: int) -> Target:
    table.check_keys(("type", "center", "radii", "plane", "period", "start", "phase"))
    letters = "xyz"[: min(dim, 3)]
    plane = table.string("plane", default="xy")
    if len(plane) != 2 or plane[0] == plane[1] or not set(plane) <= set(letters):
        raise table.error(
            "plane", f"two different letters of {letters!r} (components of the target)", plane
        )
    center, mode = None, "start"
    raw_center = table.get("center", None)
    if raw_center == "initial":
        mode = "initial"
    elif isinstance(raw_center, list):
        center, mode = _tuple(table, "center", dim), "absolute"
    elif raw_center is not None:
        raise table.error("center", f'a list of {dim} numbers or "initial"', raw_center)
    radii = table.vector("radii", 2)
    if np.any(radii < 0):
        raise table.error("radii", "two semi-axes >= 0", radii.tolist())
    return Ellipse(
        center=center,
        mode=mode,
        radii=(float(radii[0]), float(radii[1])),
        plane=(letters.index(plane[0]), letters.index(plane[1])),
        period=table.number("period", positive=True),
        start=table.number("start", 0.0),
        phase=table.number("phase", 0.0),
    )


TARGET_TYPES: dict[str, Callable[[CaseTable, int], Target]] = {
    "constant": _parse_constant,
    "relative": _parse_relative,
    "line": _parse_line,
    "ellipse": _parse_ellipse,
}
"""Parsers of the table form of ``target`` by its ``type``."""


def target_from_value(value: Any, key_path: str, case_file: Path | str | None, dim: int) -> Target:
    """Parse the ``target`` entry of a task (a list, ``"initial"`` or a typed table).

    Args:
        value: the raw TOML value.
        key_path: its key path, e.g. ``tasks[1].target`` (used in error messages).
        case_file: the case file (or None).
        dim: the task dimension every vector must have.

    Raises:
        CaseError: wrong type, wrong length, unknown target type or unknown key.
    """
    if value == "initial":
        return Constant(None)
    if isinstance(value, list):
        return Constant(tuple(float(x) for x in as_vector(value, key_path, case_file, dim)))
    if not isinstance(value, Mapping):
        raise CaseError(
            case_file,
            key_path,
            f'a list of {dim} numbers, "initial" or a table with type in {sorted(TARGET_TYPES)}',
            value,
        )
    table = CaseTable(value, key_path, case_file)
    kind = table.string("type", choices=TARGET_TYPES)
    return TARGET_TYPES[kind](table, dim)
