"""Plans of hierarchical QP cascades, as plain hashable data.

A :class:`Plan` is everything the cascade engine (:mod:`.cascade`) needs to know about one
step's structure, and nothing about its numbers: which cascades are solved, in which order,
which task rows sit at which level, and how each row's bounds are formed from the task's own
bounds, the transition weights (β, activations h) and the solutions of other cascades.

Row bounds (Kim 2019 eq. (11), (13), (17) in one form). A :class:`Block` is one task's rows
inside one level. Its bounds are

    lower_eff = σ · lower + A (Σ_j c_j u*_j)        (finite entries of ``lower``)
    upper_eff = σ · upper + A (Σ_j c_j u*_j)        (finite entries of ``upper``)

where σ and c_j are :class:`Coef` products of weights and u*_j the final solution of the
cascade named by the offset. Infinite bounds stay infinite for every σ (decision: scaling an
infinite bound would make a one-sided task jump from one-sided to pinned at σ = 0; keeping it
infinite keeps the bounds continuous, and the endpoint proofs only need the pinned rows to be
*satisfied* by the reference solution, which a one-sided row ``A u >= A u*`` is). σ = 1 with
no offset is the task itself; σ = 0 with one offset of weight 1 pins the task to the value it
has in the referenced solution.

Final-level damping target. Every cascade's last level adds ``ε ‖D u + e − t‖²`` (D = I,
e = 0 at the velocity/acceleration levels, D = M, e = h at the torque level, so the torque is
damped) with ``t = Σ_j c_j (D u*_j + e)`` from :attr:`CascadeSpec.target`; an empty target is
the plain damping towards 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

Factor = tuple[str, bool]
"""One factor of a :class:`Coef`: (weight name, complemented) = w or (1 − w)."""


@dataclass(frozen=True)
class Coef:
    """A scalar coefficient ``const · Π f_i`` with factors ``f = w`` or ``f = 1 − w``.

    Attributes:
        const: constant multiplier.
        factors: sorted (weight name, complemented) pairs.
    """

    const: float = 1.0
    factors: tuple[Factor, ...] = ()

    def __mul__(self, other: Coef) -> Coef:
        """Product of two coefficients (factors merged and sorted, so equal products hash equal)."""
        return Coef(self.const * other.const, tuple(sorted(self.factors + other.factors)))

    @property
    def is_zero(self) -> bool:
        """True for the constant 0."""
        return self.const == 0.0

    def value(self, weights: Mapping[str, Any]) -> Any:
        """Evaluate with ``weights[name]`` (floats, or CasADi scalars for symbolic use)."""
        out: Any = self.const
        for name, complemented in self.factors:
            w = weights[name]
            out = out * ((1.0 - w) if complemented else w)
        return out


ONE = Coef()
ZERO = Coef(0.0)


def weight(name: str) -> Coef:
    """The coefficient ``w[name]``."""
    return Coef(1.0, ((name, False),))


def complement(name: str) -> Coef:
    """The coefficient ``1 − w[name]``."""
    return Coef(1.0, ((name, True),))


Offset = tuple[Coef, str]
"""(coefficient, cascade name): the term ``c · A u*_cascade`` of a row's bounds."""


@dataclass(frozen=True)
class Block:
    """One task's rows inside one level of a cascade.

    Attributes:
        task: task name (its rows come from ``StepInput.tasks[task]``).
        sigma: weight σ of the task's own bounds.
        offsets: (coefficient, cascade) terms of the reference offset; the coefficients and σ
            sum to 1 wherever the construction is an interpolation.
    """

    task: str
    sigma: Coef = ONE
    offsets: tuple[Offset, ...] = ()

    def blended(self, h: str, reference: str) -> Block:
        """This block inserted with activation ``h`` relative to the solution ``reference``.

        Kim 2019 eq. (11) applied to an already-formed block: ``h · bounds + (1 − h) A u*``.
        """
        scale = weight(h)
        offsets = tuple((scale * c, name) for c, name in self.offsets)
        return Block(self.task, scale * self.sigma, (*offsets, (complement(h), reference)))

    def renamed(self, names: Mapping[str, str]) -> Block:
        """The same block with its offset cascades renamed through ``names``."""
        return Block(self.task, self.sigma, tuple((c, names.get(n, n)) for c, n in self.offsets))


Level = tuple[Block, ...]


@dataclass(frozen=True)
class CascadeSpec:
    """One cascade of levels, highest priority first.

    Attributes:
        name: unique name inside its plan (other cascades reference it by this name).
        levels: the levels; every level but the last minimises only its slack.
        target: (coefficient, cascade) terms of the final-level damping target (see module
            docstring); empty for plain damping towards zero.
    """

    name: str
    levels: tuple[Level, ...]
    target: tuple[Offset, ...] = ()

    @property
    def tasks(self) -> tuple[str, ...]:
        """Task names of the cascade, from the highest level down."""
        return tuple(block.task for level in self.levels for block in level)

    def references(self) -> frozenset[str]:
        """Names of the cascades whose solutions this cascade uses."""
        used = {name for level in self.levels for block in level for _, name in block.offsets}
        return frozenset(used | {name for _, name in self.target})


@dataclass(frozen=True)
class Plan:
    """Every cascade of one step, in dependency order, and which one is the command.

    Attributes:
        cascades: cascades in an order where references come before their users.
        output: name of the cascade whose solution is the command u.
        weights: names of the weight parameters (``"beta"``, ``"h:<task>"``), in the order
            of the numeric weight vector.
    """

    cascades: tuple[CascadeSpec, ...]
    output: str
    weights: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Check that names are unique and references come first."""
        seen: set[str] = set()
        for cascade in self.cascades:
            if cascade.name in seen:
                raise ValueError(f"plan: cascade name {cascade.name!r} is not unique")
            missing = cascade.references() - seen
            if missing:
                raise ValueError(
                    f"plan: cascade {cascade.name!r} references {sorted(missing)} before "
                    "they are defined"
                )
            seen.add(cascade.name)
        if self.output not in seen:
            raise ValueError(f"plan: output cascade {self.output!r} is not defined")

    @property
    def tasks(self) -> tuple[str, ...]:
        """Every task used by the plan, in first-use order (the numeric input order)."""
        return tuple(dict.fromkeys(t for c in self.cascades for t in c.tasks))

    def cascade(self, name: str) -> CascadeSpec:
        """The cascade called ``name``."""
        for cascade in self.cascades:
            if cascade.name == name:
                return cascade
        raise KeyError(name)
