"""Split of a task into non-singular and singular directions (Kim 2019 Sec. IV-B).

Pure numeric functions (numpy/scipy), called by the runner on a task's evaluated rows at
every step (:func:`split_task`), and the names of the sub-tasks in the stacks
(:func:`sub_tasks`, :func:`expand_stack`). With the column-pivoted QR decomposition
``A P = Q R`` (Householder; Kim 2019 eq. (20) writes it ``J = Q R Zᵀ`` with a unimodular
Z: the permutation here), ``Q = [Q_ns  Q_s]`` with ``Q_ns`` the first r columns (the
directions of the r largest pivots) and ``Q_s`` the rest; by default ``r = m - 1``: the
one direction of the smallest pivot is the singular one.

    A_ns = Q_nsᵀ A,   A_s = Q_sᵀ A                                         # eq. (21)
    [lo_ns, up_ns] = Q_nsᵀ [lower, upper],   [lo_s, up_s] = Q_sᵀ [...]     # eq. (22)

Bounds (decision): for an equality task (lower == upper == b) the projection ``Qᵀ b`` is
exact: since Q is orthogonal, ``A u = b`` iff both ``A_ns u = Q_nsᵀ b`` and
``A_s u = Q_sᵀ b``. For an inequality task the image of the box ``[lower, upper]`` under
``Qᵀ`` is not a box, and eq. (22) applied literally can even give lower > upper (for a
negative entry of Q). We use the interval hull of that image,
``lo' = Q⁺ᵀ lower + Q⁻ᵀ upper``, ``up' = Q⁺ᵀ upper + Q⁻ᵀ lower`` (``Q⁺ = max(Q, 0)``,
``Q⁻ = min(Q, 0)``): it equals eq. (22) when Q >= 0 and ``Qᵀ b`` for an equality task, and
it is a relaxation for a true inequality task (every u satisfying the original box
satisfies the split ones, not conversely).

Continuity (decision): a QR basis is defined up to the sign of each column, and LAPACK
can flip it between two nearby matrices. Each column of Q is therefore given the sign
that makes its largest-magnitude component positive, so Q changes continuously with A
as long as that component and the pivot order do not change; a change of pivot order
(two columns of A of nearly equal residual norm) can still switch the basis.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from analyzer.controllers.base import TaskRows
from analyzer.stack import Stack

Rows = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(A, lower, upper) of one sub-task."""


_ROUTINES: dict[tuple[str, int, int], tuple[Any, int]] = {}  # routine, optimal lwork per shape


def _lapack(name: str, a: np.ndarray, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
    """LAPACK routine ``name`` (double precision) on ``a``: with the workspace size the
    routine asks for (queried once per shape, ``lwork = -1``), as ``scipy.linalg.qr``
    calls it, so the results are the same bits; raises on a negative ``info``."""
    key = (name, *a.shape)
    if key not in _ROUTINES:
        import scipy.linalg.lapack  # here: ≈ 0.25 s and 15 MiB, for the cases that split only

        routine = getattr(scipy.linalg.lapack, f"d{name}")
        work = routine(a, *args, lwork=-1)[-2]
        _ROUTINES[key] = (routine, int(np.asarray(work).ravel()[0].real))
    routine, lwork = _ROUTINES[key]
    *out, info = routine(a, *args, lwork=lwork, **kwargs)
    if info < 0:
        raise ValueError(f"LAPACK d{name}: illegal value in argument {-info}")
    return tuple(out)


def pivoted_qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q (m, m) and the column permutation of ``A P = Q R`` (Householder with column
    pivoting, LAPACK dgeqp3 and dorgqr): ``scipy.linalg.qr(A, pivoting=True)``'s Q and P,
    the same bits, without its per-call checks and workspace queries (≈ 70 µs of a
    6 x 7 split otherwise).

    Raises:
        ValueError: A holds NaN or inf (as scipy).
    """
    a = np.asarray_chkfinite(np.asarray(A, dtype=float))
    m, n = a.shape
    qr, perm, tau, _ = _lapack("geqp3", a)
    if m < n:
        head = qr[:, :m]
    else:  # Q is m x m: the reflectors in the first n columns of a square array
        head = np.empty((m, m))
        head[:, :n] = qr
    (Q, _) = _lapack("orgqr", head, tau, overwrite_a=1)
    return Q, perm - 1  # 1-based pivots


def sign_consistent_qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q (m, m) of ``A P = Q R`` with each column's largest component positive, and P.

    Returns:
        Q and the column permutation ``perm`` (``A[:, perm] = Q R``).
    """
    Q, perm = pivoted_qr(A)
    lead = np.argmax(np.abs(Q), axis=0)
    signs = np.where(Q[lead, np.arange(Q.shape[1])] < 0.0, -1.0, 1.0)
    return Q * signs, perm


def _project_bounds(
    Qk: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Interval hull of ``Qkᵀ y`` for y in [lower, upper] (infinite bounds allowed), each
    column of ``Qk`` on its own."""
    pos, neg = Qk > 0.0, Qk < 0.0
    # the four parts Q⁺ᵀ lower, Q⁻ᵀ upper, Q⁺ᵀ upper, Q⁻ᵀ lower at once; both factors are
    # zeroed outside the mask so that 0·inf is never formed
    masks = np.stack((pos, neg, pos, neg))
    bounds = np.stack((lower, upper, upper, lower))[:, :, None]
    parts = (np.where(masks, Qk, 0.0) * np.where(masks, bounds, 0.0)).sum(axis=1)
    return parts[0] + parts[1], parts[2] + parts[3]


def split_sizes(m: int, rank: int | None = None) -> tuple[int, int]:
    """Rows of the non-singular and singular sub-tasks of an m-row task: (r, m - r), with
    r = ``rank`` (default m - 1).

    Raises:
        ValueError: rank out of 0..m.
    """
    r = m - 1 if rank is None else rank
    if not 0 <= r <= m:
        raise ValueError(f"rank must be in 0..{m}, got {r}")
    return r, m - r


def split_singular(
    A: np.ndarray, lower: np.ndarray, upper: np.ndarray, rank: int | None = None
) -> tuple[Rows, Rows]:
    """Split task rows into the non-singular and singular sub-tasks (Kim 2019 eq. (20)–(22)).

    Args:
        A: (m, n) task rows.
        lower, upper: (m,) bounds.
        rank: number r of non-singular directions, 0 <= r <= m (default m - 1).

    Returns:
        ``((A_ns, lo_ns, up_ns), (A_s, lo_s, up_s))`` with r and m - r rows.

    Raises:
        ValueError: rank out of range or shapes that do not match.
    """
    A = np.asarray(A, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    m = A.shape[0]
    if lower.shape != (m,) or upper.shape != (m,):
        raise ValueError(f"lower and upper must have shape ({m},) like the rows of A")
    r, _ = split_sizes(m, rank)
    Q, _ = sign_consistent_qr(A)
    lo, up = _project_bounds(Q, lower, upper)  # column by column: both parts at once
    out = []
    for part in (slice(0, r), slice(r, m)):
        out.append((Q[:, part].T @ A, lo[part], up[part]))
    return out[0], out[1]


def manipulability(A: np.ndarray) -> float:
    """Manipulability index ``sqrt(det(A Aᵀ))`` (Kim 2019 Sec. IV-B), 0 when rank
    deficient, NaN when A holds NaN or inf."""
    A = np.asarray(A, dtype=float)
    if not np.isfinite(A).all():
        return math.nan
    return float(np.sqrt(max(np.linalg.det(A @ A.T), 0.0)))


def sub_tasks(name: str) -> tuple[str, str]:
    """The sub-tasks of a task ``name`` split by its singular directions: ``name.ns`` (the
    non-singular directions) and ``name.s`` (the singular one)."""
    return f"{name}.ns", f"{name}.s"


def expand_stack(stack: Stack, split: Mapping[str, Any]) -> Stack:
    """Replace each split task ``n`` by its sub-tasks ``n.ns`` and ``n.s`` in the same level."""
    if not split:
        return stack
    return tuple(
        tuple(x for n in level for x in (sub_tasks(n) if n in split else (n,))) for level in stack
    )


@dataclass(frozen=True)
class SplitTask:
    """A task split by its singular directions at one step (Kim 2019 Sec. IV-B).

    Attributes:
        ns, s: the rows of the sub-tasks ``n.ns`` (non-singular directions) and ``n.s``
            (the singular one), from the task's scaled rows.
        manipulability: ``sqrt(det(A Aᵀ))`` of the task's rows as the controller sees
            them (scaled by sqrt(weight)).
        activation: the activation of ``n.s`` from the manipulability.
    """

    ns: TaskRows
    s: TaskRows
    manipulability: float
    activation: float


def split_task(rows: TaskRows, spec: Any) -> SplitTask:
    """The split of a task's (scaled) rows into its sub-tasks (Kim 2019 eq. (20)-(22),
    :func:`split_singular`) and the activation of the singular one (Kim 2019 Fig. 5(b),
    between ``spec.w_min`` and ``spec.w_max``, the task's singular-split settings)."""
    from analyzer.activation import manipulability_activation

    m, n = rows.A.shape
    if not np.isfinite(rows.A).all():  # no QR: NaN sub-tasks, the step fails naming the task
        nan = [
            (np.full((k, n), np.nan), np.full(k, np.nan), np.full(k, np.nan))
            for k in split_sizes(m)
        ]
        (a_ns, l_ns, u_ns), (a_s, l_s, u_s) = nan
        w = math.nan
    else:
        (a_ns, l_ns, u_ns), (a_s, l_s, u_s) = split_singular(rows.A, rows.lower, rows.upper)
        w = manipulability(rows.A)
    ns, s = sub_tasks(rows.name)
    return SplitTask(
        TaskRows(ns, a_ns, l_ns, u_ns, rows.equality),
        TaskRows(s, a_s, l_s, u_s, rows.equality),
        w,
        float(manipulability_activation(w, spec.w_min, spec.w_max)),
    )
