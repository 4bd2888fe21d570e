"""Contacts in the torque-level HQP (TSID's acceleration-force formulation), as numbers.

Decision variables. Without contacts and with a fixed base the torque-level cascade is in
``u = ddq`` (:mod:`.cascade`) and this module is not used. With a floating base
(``HQPController(floating=True)``: the 6 base velocity coordinates first, unactuated) or
with contacts in the stack, it is in ``x = [v̇; f]``: v̇ the generalized acceleration (nv),
f the stacked forces of the active contacts (3 per point contact, the wrench
``[force; torque]`` about the frame origin, 6, per surface contact; world axes, the
LOCAL_WORLD_ALIGNED Jacobians), in stack order.

The contact level (:data:`CONTACT_LEVEL`, a pseudo-task above every level of every
cascade: :func:`lifted`) holds, in the rows of :meth:`ContactProblem.top_rows`:

* the unactuated rows of ``M v̇ + h = Sᵀ τ + Jᵀ f`` (S = [0 I]) as equalities,
  ``M_u v̇ − J_uᵀ f = −h_u`` (rows 0..5 with a floating base, none with a fixed one);
* each contact's motion constraint ``J_c v̇ = a_des − J̇_c v`` (:class:`ContactRows`
  ``desired``, from the contact task, :mod:`analyzer.tasks.contact`);
* each contact's force rows (:func:`force_rows`): the linearised friction pyramid
  ``|t_i·f| <= μ_p n·f`` (4 faces), ``f_min <= n·f <= f_max``, and for a surface contact
  the centre-of-pressure bounds ``|τ_x| <= (ly/2) f_n``, ``|τ_y| <= (lx/2) f_n`` and the
  yaw-torque bound below.

Friction pyramid (a decision, issue 23): μ_p = μ / √2 (:func:`pyramid_friction`), the
pyramid *inscribed* in the Coulomb cone ``‖f_t‖ <= μ n·f``, so every force the QP admits
sticks (the logged friction margin ``μ n·f − ‖f_t‖`` is ≥ 0). The circumscribed pyramid
(μ_p = μ, the previous choice) admits tangential forces up to √2 μ n·f along its edges: a
contact whose force is being brought to zero by a transition was measured at a margin of
−0.01 N with it. μ_p replaces μ in every row below (the corners of a surface contact carry
the inscribed pyramid too).

The level is one level of the cascade: its rows are met exactly when they can be (the
usual case: the dynamics rows always can, M_u has full row rank); when they cannot, its
slack is the least-squares violation of all of them together, in their own units (N for
dynamics and force rows, m/s² for motion rows), and the lower levels keep that slack.
The tasks' rows act on v̇ only (zero columns for f, :meth:`ContactProblem.padded`).

Yaw torque of a surface contact (a decision). The rows are the exact contact wrench cone
of a rectangle ``lx × ly`` whose four corners each carry the friction pyramid above
(Caron, Pham, Nakamura, ICRA 2015, "closed-form formulae of the contact wrench cone for
rectangular support areas"): with X = lx/2, Y = ly/2 and local components (f_x, f_y,
f_z, τ_x, τ_y, τ_z) on the axes (t1, t2, n),

    −μ(X+Y) f_z + |Y f_x − μ τ_x| + |X f_y − μ τ_y|  <=  τ_z
                 <=  μ(X+Y) f_z − |Y f_x + μ τ_x| − |X f_y + μ τ_y|,

eight rows. With the pyramid and centre-of-pressure rows they are the 16 faces of the cone
spanned by the corners' 16 pyramid edges (checked: tests/test_hqp_contacts.py compares
both by a linear program); so a surface contact is equivalent to its four corner contacts
with unknown force distribution, and no yaw friction coefficient is invented.

Tangents (a decision): ``t1`` is the world axis least aligned with n, made orthogonal to
n and normalised, ``t2 = n × t1`` (n = z gives t1 = x, t2 = y). A surface contact's
rectangle has its sides along t1 (lx) and t2 (ly): it does not follow the frame's yaw.

Damping of the last level (generalises the fixed-base ``ε ‖M ddq + h‖²``):
``ε (‖M v̇ + h − Jᵀ f‖² + ‖f‖²)``, i.e. D = [[M, −Jᵀ], [0, I]], e = [h; 0]
(:meth:`ContactProblem.metric`): on the contact level's solutions the first term is
``‖τ‖²`` plus the (zero) unactuated residual, the second makes the force distribution of
redundant contacts unique (the least-norm forces; for a symmetric stance, equal forces).
D is square and invertible (block triangular, M SPD), as :mod:`.cascade` requires.

Torque (:meth:`ContactProblem.torque`): ``τ = (M v̇ + h − Jᵀ f)[unactuated:]``, the
actuated rows of the dynamics, the command sent to the actuators.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from analyzer.controllers.base import ContactRows, StepInput, TaskRows
from analyzer.stack import Stack

CONTACT_LEVEL = "<contacts>"
"""Name of the contact level's pseudo-task (not a valid task name of a case stack)."""

POINT, SURFACE = "point", "surface"
KINDS = (POINT, SURFACE)
FLOATING_BASE = 6
"""Unactuated velocity coordinates of a floating base."""


def tangents(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (t1, t2) of a unit normal n: t1 from the world axis least aligned
    with n (orthogonalised), t2 = n × t1; (t1, t2, n) is right-handed."""
    n = np.asarray(normal, float)
    axis = np.eye(3)[int(np.argmin(np.abs(n)))]
    t1 = axis - (axis @ n) * n
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def pyramid_friction(mu: float) -> float:
    """μ_p = μ / √2: the friction coefficient of the pyramid inscribed in the cone of μ
    (module docstring)."""
    return float(mu) / math.sqrt(2.0)


def _local_rows(c: ContactRows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The force rows of ``c`` on its local components (t1, t2, n[, torques]):
    (matrix, lower, upper)."""
    mu = pyramid_friction(c.friction)
    rows, lower, upper = [], [], []
    width = 3 if c.kind == POINT else 6
    for i in (0, 1):  # |f_t| <= mu f_n on both tangents (4 faces)
        for s in (1.0, -1.0):
            r = np.zeros(width)
            r[i], r[2] = s, -mu
            rows.append(r)
    r = np.zeros(width)
    r[2] = 1.0  # f_min <= f_n <= f_max
    rows.append(r)
    if c.kind == SURFACE:
        X, Y = 0.5 * c.size[0], 0.5 * c.size[1]
        for s in (1.0, -1.0):  # centre of pressure inside the rectangle
            rows.append(np.array([0.0, 0.0, -Y, s, 0.0, 0.0]))
            rows.append(np.array([0.0, 0.0, -X, 0.0, s, 0.0]))
        for s1 in (1.0, -1.0):  # yaw torque (Caron 2015, module docstring)
            for s2 in (1.0, -1.0):
                base = [s1 * Y, s2 * X, -mu * (X + Y)]
                rows.append(np.array([*base, -s1 * mu, -s2 * mu, -1.0]))
                rows.append(np.array([*base, s1 * mu, s2 * mu, 1.0]))
    m = len(rows)
    lower = np.full(m, -np.inf)
    upper = np.zeros(m)
    lower[4], upper[4] = c.f_min, c.f_max
    return np.array(rows), lower, upper


def force_rows(c: ContactRows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contact ``c``'s force rows on its own force variables (world axes): (matrix
    (5 or 17, 3 or 6), lower, upper), rows as in the module docstring."""
    n = np.asarray(c.normal, float)
    t1, t2 = tangents(n)
    basis = np.column_stack([t1, t2, n])  # local -> world
    local, lower, upper = _local_rows(c)
    to_local = basis.T if c.kind == POINT else np.kron(np.eye(2), basis.T)
    return local @ to_local, lower, upper


@dataclass(frozen=True)
class ContactProblem:
    """The contact level and the extra columns of one step (module docstring).

    Attributes:
        nv: velocity coordinates (columns of v̇).
        unactuated: leading unactuated coordinates (6 floating, 0 fixed base).
        contacts: the active contacts, in stack order.
    """

    nv: int
    unactuated: int
    contacts: tuple[ContactRows, ...]

    @cached_property
    def slices(self) -> dict[str, slice]:
        """Each contact's force variables inside f."""
        offsets = np.cumsum([0, *(c.dim for c in self.contacts)])
        return {c.name: slice(offsets[i], offsets[i + 1]) for i, c in enumerate(self.contacts)}

    @property
    def nf(self) -> int:
        """Number of force variables."""
        return sum(c.dim for c in self.contacts)

    @property
    def columns(self) -> int:
        """Size of x = [v̇; f]."""
        return self.nv + self.nf

    @cached_property
    def jacobian(self) -> np.ndarray:
        """(nf, nv) the contacts' Jacobians stacked (f enters the dynamics as Jᵀ f)."""
        if not self.contacts:
            return np.zeros((0, self.nv))
        return np.vstack([np.asarray(c.jacobian, float) for c in self.contacts])

    def top_rows(self, M: np.ndarray, h: np.ndarray) -> TaskRows:
        """The contact level's rows on x (module docstring), as one pseudo-task."""
        nv, nf, u = self.nv, self.nf, self.unactuated
        JT = self.jacobian.T
        blocks = [np.hstack([M[:u], -JT[:u]])]
        lower, upper = [-h[:u]], [-h[:u]]
        for c in self.contacts:
            blocks.append(np.hstack([np.asarray(c.jacobian, float), np.zeros((c.dim, nf))]))
            lower.append(np.asarray(c.desired, float))
            upper.append(np.asarray(c.desired, float))
        for c in self.contacts:
            F, lo, up = force_rows(c)
            A = np.zeros((F.shape[0], nv + nf))
            A[:, nv + self.slices[c.name].start : nv + self.slices[c.name].stop] = F
            blocks.append(A)
            lower.append(lo)
            upper.append(up)
        return TaskRows(
            CONTACT_LEVEL, np.vstack(blocks), np.concatenate(lower), np.concatenate(upper), False
        )

    def padded(self, rows: TaskRows) -> TaskRows:
        """A task's rows on x: zero columns for the forces."""
        A = np.hstack([np.asarray(rows.A, float), np.zeros((rows.dim, self.nf))])
        return replace(rows, A=A)

    def metric(self, M: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D, e of the last level's damping ε ‖D x + e‖² (module docstring)."""
        nv, nf = self.nv, self.nf
        D = np.block([[M, -self.jacobian.T], [np.zeros((nf, nv)), np.eye(nf)]])
        return D, np.concatenate([h, np.zeros(nf)])

    def generalized_force(self, x: np.ndarray, M: np.ndarray, h: np.ndarray) -> np.ndarray:
        """``M v̇ + h − Jᵀ f`` (= Sᵀ τ where the dynamics rows hold)."""
        return M @ x[: self.nv] + h - self.jacobian.T @ x[self.nv :]

    def torque(self, x: np.ndarray, M: np.ndarray, h: np.ndarray) -> np.ndarray:
        """τ = M_a v̇ + h_a − J_aᵀ f: the actuated rows of the dynamics."""
        return self.generalized_force(x, M, h)[self.unactuated :]

    def forces(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Each contact's force or wrench in x, by name (copies)."""
        f = x[self.nv :]
        return {name: np.array(f[s]) for name, s in self.slices.items()}


def active_contacts(inp: StepInput) -> tuple[str, ...]:
    """The contact tasks of the step's stacks (old and new), in stack order."""
    names = [t for stack in (inp.new, inp.old) for level in stack for t in level]
    return tuple(t for t in dict.fromkeys(names) if t in inp.contacts)


def lifted(stack: Stack, contacts: Sequence[str]) -> Stack:
    """``stack`` with its contact tasks moved into the contact level, on top."""
    rest = tuple(tuple(t for t in level if t not in contacts) for level in stack)
    return ((CONTACT_LEVEL,), *(level for level in rest if level))


def contact_input(inp: StepInput, problem: ContactProblem) -> StepInput:
    """The step input of the cascade in x: the contact level on top of both stacks, every
    other task padded with the force columns (the contact tasks' own rows are in the
    contact level, from their :class:`ContactRows`).

    Raises:
        ValueError: the torque level's M or h is missing, or a task is named like the
            contact level.
    """
    if inp.mass_matrix is None or inp.bias is None:
        raise ValueError("step input: contacts need mass_matrix and bias (torque level)")
    if CONTACT_LEVEL in inp.tasks:
        raise ValueError(f"step input: task name {CONTACT_LEVEL!r} is reserved")
    names = tuple(c.name for c in problem.contacts)
    M, h = np.asarray(inp.mass_matrix, float), np.asarray(inp.bias, float)
    tasks: dict[str, TaskRows] = {
        t: problem.padded(r) for t, r in inp.tasks.items() if t not in names
    }
    tasks[CONTACT_LEVEL] = problem.top_rows(M, h)
    return replace(
        inp, tasks=tasks, old=lifted(inp.old, names), new=lifted(inp.new, names), contacts={}
    )


def contact_problem(inp: StepInput, nv: int, unactuated: int) -> ContactProblem:
    """The step's contact problem: the active contacts of :func:`active_contacts`."""
    return ContactProblem(nv, unactuated, tuple(inp.contacts[t] for t in active_contacts(inp)))
