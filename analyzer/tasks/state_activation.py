"""State-driven activations declared in a task table, and the singular-split request.

``activation = {type = "joint_limit_buffer", buffer = 0.2}`` (Lee 2012 eq. (34)–(35)),
``{type = "distance", d_ref = 0.15, buffer = 0.05}`` (Kim 2019 Sec. IV-C) or
``{type = "manipulability", w_min = ..., w_max = ...}`` (Kim 2019 Sec. IV-B, Fig. 5(b)).
The functions themselves live in :mod:`analyzer.activation`; this module only parses,
validates and binds their parameters. No table means the task is always active
(``Task.activation is None``), whatever its type.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from analyzer.activation import distance_buffer, joint_limit_buffer, manipulability_activation
from analyzer.case_table import REQUIRED, CaseTable

ACTIVATION_KINDS: dict[str, tuple[Callable[..., float], tuple[str, ...]]] = {
    "joint_limit_buffer": (joint_limit_buffer, ("lower", "upper", "buffer")),
    "distance": (distance_buffer, ("d_ref", "buffer")),
    "manipulability": (manipulability_activation, ("w_min", "w_max")),
}
"""Activation kind -> (function of (signal, **params) from analyzer.activation, its
parameter names)."""

TASK_PROVIDED = frozenset({"lower", "upper"})  # always the task's own limits, never keys
_NONNEGATIVE = frozenset({"w_min", "d_ref"})  # may be 0; every other parameter must be > 0


@dataclass(frozen=True)
class Activation:
    """A state-driven activation ``h(signal)`` in [0, 1] with its bound parameters.

    Attributes:
        kind: a key of :data:`ACTIVATION_KINDS`.
        params: ``(name, value)`` pairs in the order of the kind's parameter names
            (a tuple so that the dataclass stays hashable).
    """

    kind: str
    params: tuple[tuple[str, float], ...]

    @property
    def as_dict(self) -> dict[str, float]:
        """The parameters by name."""
        return dict(self.params)

    def value(self, signal: float) -> float:
        """Activation in [0, 1] for the task's signal (rad, m or manipulability)."""
        function, _ = ACTIVATION_KINDS[self.kind]
        return float(function(signal, **self.as_dict))


@dataclass(frozen=True)
class Singular:
    """Request to split a frame task into ``<name>.ns`` and ``<name>.s`` (Kim 2019 IV-B).

    The runner splits the task's rows with
    :func:`analyzer.tasks.singular_split.split_singular` and activates the singular part
    with :func:`analyzer.activation.manipulability_activation` of ``sqrt(det(A Aᵀ))``.

    Attributes:
        w_min: manipulability at and below which the singular part is off (>= 0).
        w_max: manipulability at and above which it is fully on (> w_min).
    """

    w_min: float
    w_max: float


def _read_parameters(
    table: CaseTable, names: tuple[str, ...], defaults: Mapping[str, float]
) -> dict[str, float]:
    """Parameters ``names`` of an activation-like table, validated.

    ``lower``/``upper`` always come from ``defaults`` (the task's limits); other names are
    read from the table (falling back to ``defaults``), > 0 except ``w_min``/``d_ref``
    (>= 0); ``w_max`` must exceed ``w_min``.
    """
    values: dict[str, float] = {}
    for name in names:
        if name in TASK_PROVIDED:
            values[name] = float(defaults[name])
        else:
            values[name] = table.number(
                name,
                defaults.get(name, REQUIRED),
                positive=name not in _NONNEGATIVE,
                nonnegative=name in _NONNEGATIVE,
            )
    if "w_max" in values and not values["w_max"] > values["w_min"]:
        raise table.error("w_max", f"a number > w_min = {values['w_min']}", values["w_max"])
    return values


def parse_singular(parent: CaseTable) -> Singular | None:
    """The optional ``singular = {w_min, w_max}`` table of a frame task."""
    if not parent.has("singular"):
        return None
    table = parent.table("singular")
    names = ("w_min", "w_max")
    table.check_keys(names)
    return Singular(**_read_parameters(table, names, {}))


def parse_activation(
    parent: CaseTable, kinds: Iterable[str], defaults: Mapping[str, float] | None = None
) -> Activation | None:
    """The optional ``activation`` table of a task.

    Args:
        parent: the task table.
        kinds: the activation kinds this task type can drive with its signal.
        defaults: values provided by the task: ``lower``/``upper`` (its joint limits, always
            used) and defaults of keys (``buffer``, ``d_ref``) when the table omits them.

    Raises:
        CaseError: kind not allowed for this task type, unknown key, missing or
            non-positive parameter, buffer larger than half the joint range, w_max <= w_min.
    """
    if not parent.has("activation"):
        return None
    table = parent.table("activation")
    allowed = sorted(kinds)
    if not allowed:
        raise parent.error(
            "activation", "no activation table: this task type has no state signal", table.data
        )
    kind = table.string("type", choices=allowed)
    names = ACTIVATION_KINDS[kind][1]
    table.check_keys(("type", *(n for n in names if n not in TASK_PROVIDED)))
    values = _read_parameters(table, names, defaults or {})
    if kind == "joint_limit_buffer":
        half = 0.5 * (values["upper"] - values["lower"])
        if values["buffer"] > half:
            raise table.error(
                "buffer", f"a buffer <= half the joint range ({half:g} rad)", values["buffer"]
            )
    return Activation(kind, tuple((n, values[n]) for n in names))
