"""Independent references of prioritised cascades for the tests (numpy/scipy, no project code).

Conventions, written from Kim 2019 eq. (5)/(8) and the README: every level minimises the
squared slack ‖w‖² of its rows ``lower <= A u + w <= upper`` while the higher levels keep
their least slack (``lower − w* <= A u <= upper − w*``); the last level adds the damping
``eps ‖u − target‖²`` (velocity level, target 0 unless a transition says otherwise).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

Rows = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(A, lower, upper) of one block of rows."""


def _level_constraints(fixed, A, lo, up, nq):
    """Rows of one level in x = [u; w] as equalities C_e x = d_e and inequalities C_i x >= d_i."""
    m = A.shape[0]
    eq_rows, eq_rhs, in_rows, in_rhs = [], [], [], []
    blocks = [(Af, lf, uf, False) for Af, lf, uf in fixed] + [(A, lo, up, True)]
    for M, low, high, with_slack in blocks:
        for i in range(M.shape[0]):
            row = np.zeros(nq + m)
            row[:nq] = M[i]
            if with_slack:
                row[nq + i] = 1.0
            if low[i] == high[i]:
                eq_rows.append(row)
                eq_rhs.append(low[i])
                continue
            if np.isfinite(low[i]):
                in_rows.append(row)
                in_rhs.append(low[i])
            if np.isfinite(high[i]):
                in_rows.append(-row)
                in_rhs.append(-high[i])
    shape = (0, nq + m)
    return (
        np.array(eq_rows).reshape(-1, nq + m) if eq_rows else np.zeros(shape),
        np.array(eq_rhs),
        np.array(in_rows).reshape(-1, nq + m) if in_rows else np.zeros(shape),
        np.array(in_rhs),
    )


def _solve_level(H, g, Ce, de, Ci, di, x0):
    """min ½ xᵀHx + gᵀx by SLSQP, then an exact KKT solve on the active set it found (kept if
    feasible and no worse)."""
    constraints = (
        [{"type": "eq", "fun": lambda x: Ce @ x - de, "jac": lambda x: Ce}] if len(de) else []
    )
    if len(di):
        constraints.append({"type": "ineq", "fun": lambda x: Ci @ x - di, "jac": lambda x: Ci})

    def cost(x):
        return 0.5 * x @ H @ x + g @ x

    res = minimize(
        cost,
        x0,
        jac=lambda x: H @ x + g,
        constraints=constraints,
        method="SLSQP",
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    x = res.x
    active = np.abs(Ci @ x - di) < 1e-7 if len(di) else np.zeros(0, bool)
    C = np.vstack([Ce, Ci[active]])
    d = np.r_[de, di[active]]
    n = len(x)
    kkt = np.block([[H, C.T], [C, np.zeros((len(d), len(d)))]])
    polished = np.linalg.lstsq(kkt, np.r_[-g, d], rcond=None)[0][:n]
    feasible = np.allclose(Ce @ polished, de, atol=1e-9) and np.all(Ci @ polished >= di - 1e-9)
    if feasible and cost(polished) <= cost(x) + 1e-12:
        return polished
    return x


def scipy_cascade(
    levels: list[list[Rows]], nq: int, eps: float, target: np.ndarray | None = None
) -> np.ndarray:
    """The cascade of ``levels`` (each a list of row blocks), one scipy problem per level."""
    fixed: list[Rows] = []
    u = np.zeros(nq)
    t = np.zeros(nq) if target is None else np.asarray(target, float)
    for k, blocks in enumerate(levels):
        A = np.vstack([b[0] for b in blocks])
        lo = np.concatenate([b[1] for b in blocks])
        up = np.concatenate([b[2] for b in blocks])
        m = A.shape[0]
        H = np.zeros((nq + m, nq + m))
        H[nq:, nq:] = 2.0 * np.eye(m)
        g = np.zeros(nq + m)
        if k == len(levels) - 1:
            H[:nq, :nq] = 2.0 * eps * np.eye(nq)
            g[:nq] = -2.0 * eps * t
        x0 = np.r_[u, np.clip(A @ u, lo, up) - A @ u]
        u = _solve_level(H, g, *_level_constraints(fixed, A, lo, up, nq), x0)[:nq]
        w = np.clip(A @ u, lo, up) - A @ u
        fixed.append((A, lo - w, up - w))
    return u


def nullspace_cascade(
    levels: list[list[tuple[np.ndarray, np.ndarray]]],
    nq: int,
    eps: float,
    target: np.ndarray | None = None,
) -> np.ndarray:
    """Equality cascade by the null-space recursion (Siciliano–Slotine form).

    Level k: ``u_k = u_{k-1} + Z (A Z)⁺ (b − A u_{k-1})`` with Z an orthonormal basis of the
    directions the higher levels leave free, then Z ← Z · null(A Z). The last level solves
    ``min ‖A u − b‖² + eps ‖u − target‖²`` over ``u_{k-1} + span Z`` in closed form.
    """
    u = np.zeros(nq)
    Z = np.eye(nq)
    t = np.zeros(nq) if target is None else np.asarray(target, float)
    for k, blocks in enumerate(levels):
        A = np.vstack([b[0] for b in blocks])
        b = np.concatenate([b[1] for b in blocks])
        AZ, r = A @ Z, b - A @ u
        if k == len(levels) - 1:
            H = AZ.T @ AZ + eps * np.eye(Z.shape[1])
            y = np.linalg.solve(H, AZ.T @ r - eps * Z.T @ (u - t))
            return u + Z @ y
        u = u + Z @ (np.linalg.pinv(AZ, rcond=1e-10) @ r)
        _, s, Vt = np.linalg.svd(AZ)
        rank = int(np.sum(s > 1e-10 * max(1.0, s.max(initial=0.0))))
        Z = Z @ Vt[rank:].T
    return u
