"""Tests of analyzer.simulation.integrators against closed-form updates and ODE solutions.

Every level and integrator of a case is checked on one step written out by hand, then on
ODEs with a known solution: a constant acceleration (where each scheme's error has a
closed form) and the harmonic oscillator q'' = -w^2 q (orders of convergence, and what
each Euler scheme does to the energy, also in closed form).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from analyzer.simulation.integrators import integrate

W = 3.0  # rad/s, angular frequency of the oscillator
Q0, V0 = 0.4, -0.2  # rad, rad/s: initial state of the oscillator


def plant(level: str, integrator: str, dynamics=None) -> SimpleNamespace:
    """The part of a run setup :func:`integrate` reads (``case.level``,
    ``case.integrator``, ``dynamics(q, dq) -> (M, h)``)."""

    def no_dynamics(q, dq):
        raise AssertionError("setup.dynamics called")

    case = SimpleNamespace(level=level, integrator=integrator)
    return SimpleNamespace(case=case, dynamics=no_dynamics if dynamics is None else dynamics)


def spring(q, dq):
    """M = 1, h = W^2 q: with a zero torque, q'' = -W^2 q."""
    return np.eye(q.size), W**2 * q


def exact_oscillator(t: float) -> tuple[float, float]:
    """(q, dq) of q'' = -W^2 q from (Q0, V0) at time t (s)."""
    c, s = math.cos(W * t), math.sin(W * t)
    return Q0 * c + V0 / W * s, -Q0 * W * s + V0 * c


def oscillate(level: str, integrator: str, dt: float, steps: int) -> np.ndarray:
    """(steps + 1, 2) states (q, dq) of the oscillator: the acceleration level commands
    u = -W^2 q at each step (the torque level a zero torque with the spring dynamics)."""
    setup = plant(level, integrator, spring)
    q, dq = np.array([Q0]), np.array([V0])
    out = [(Q0, V0)]
    for _ in range(steps):
        u = -(W**2) * q if level == "acceleration" else np.zeros(1)
        q, dq = integrate(setup, q, dq, u, u, dt)
        out.append((q[0], dq[0]))
    return np.array(out)


def final_error(level: str, integrator: str, dt: float, t_end: float = 1.0) -> float:
    """|(q, dq) - exact| at t_end (s) of the oscillator integrated with step dt (s)."""
    steps = round(t_end / dt)
    q, dq = oscillate(level, integrator, dt, steps)[-1]
    eq, edq = exact_oscillator(steps * dt)
    return math.hypot(q - eq, dq - edq)


# --- one step, written out -------------------------------------------------------------

Q = np.array([0.3, -1.2])  # rad
DQ = np.array([0.5, 2.0])  # rad/s
U = np.array([-1.0, 3.0])  # rad/s (velocity level) or rad/s^2
DT = 0.1  # s


def test_velocity_level_integrates_the_command():
    u = U.copy()
    q1, dq1 = integrate(plant("velocity", "euler"), Q, DQ, u, u, DT)
    np.testing.assert_allclose(q1, [0.3 - 0.1, -1.2 + 0.3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dq1, U)  # dq of the next state is the command itself
    dq1[0] = 99.0
    assert u[0] == -1.0  # ... as a copy


@pytest.mark.parametrize(
    ("integrator", "q1", "dq1"),
    [
        # explicit Euler: q + dt dq, dq + dt u
        ("euler", [0.3 + 0.05, -1.2 + 0.2], [0.5 - 0.1, 2.0 + 0.3]),
        # semi-implicit Euler: dq1 = dq + dt u first, then q + dt dq1 = q + dt dq + dt^2 u
        ("semi_implicit_euler", [0.3 + 0.05 - 0.01, -1.2 + 0.2 + 0.03], [0.4, 2.3]),
        # rk4 of a held acceleration: q + dt dq + dt^2 u / 2
        ("rk4", [0.3 + 0.05 - 0.005, -1.2 + 0.2 + 0.015], [0.4, 2.3]),
    ],
)
def test_acceleration_level_one_step(integrator, q1, dq1):
    got_q, got_dq = integrate(plant("acceleration", integrator), Q, DQ, U, U, DT)
    np.testing.assert_allclose(got_q, q1, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got_dq, dq1, rtol=0, atol=1e-14)


def test_torque_level_solves_the_forward_dynamics_before_the_step():
    # M = [[2, 1], [1, 1]] (det 1, inverse [[1, -1], [-1, 2]]), h = (1, -2), tau = (2, 0):
    # u = M^-1 (tau - h) = M^-1 (1, 2) = (-1, 3) = U
    mass, bias, tau = np.array([[2.0, 1.0], [1.0, 1.0]]), np.array([1.0, -2.0]), np.array([2.0, 0])
    calls = []

    def dynamics(q, dq):
        calls.append((q.copy(), dq.copy()))
        return mass, bias

    accel = integrate(plant("acceleration", "semi_implicit_euler"), Q, DQ, U, U, DT)
    torque = integrate(plant("torque", "semi_implicit_euler", dynamics), Q, DQ, None, tau, DT)
    for a, b in zip(accel, torque, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0][0], Q)
    # M, h given by the caller: the setup's dynamics are not evaluated again
    given = integrate(plant("torque", "semi_implicit_euler"), Q, DQ, None, tau, DT, (mass, bias))
    np.testing.assert_allclose(given[0], accel[0], rtol=0, atol=1e-14)


# --- constant acceleration: the error of each scheme in closed form --------------------

A = 2.0  # rad/s^2


@pytest.mark.parametrize(
    ("integrator", "coefficient"),
    [
        # q_N = q0 + v0 T + A dt^2 sum_{n=1..N} n = ... + A T^2 / 2 + A T dt / 2
        ("semi_implicit_euler", 0.5),
        # q_N = q0 + v0 T + A dt^2 sum_{n=0..N-1} n = ... + A T^2 / 2 - A T dt / 2
        ("euler", -0.5),
        ("rk4", 0.0),  # exact for a constant acceleration
    ],
)
@pytest.mark.parametrize("dt", [0.1, 0.05, 0.025])
def test_constant_acceleration_error_is_known(integrator, coefficient, dt):
    t_end = 1.0  # s
    setup = plant("acceleration", integrator)
    q, dq, u = np.array([0.1]), np.array([-0.3]), np.array([A])
    for _ in range(round(t_end / dt)):
        q, dq = integrate(setup, q, dq, u, u, dt)
    exact_q = 0.1 - 0.3 * t_end + 0.5 * A * t_end**2
    assert q[0] - exact_q == pytest.approx(coefficient * A * t_end * dt, abs=1e-12)
    assert dq[0] == pytest.approx(-0.3 + A * t_end, abs=1e-12)  # exact in every scheme


# --- harmonic oscillator: orders of convergence and energy -----------------------------


@pytest.mark.parametrize(
    ("level", "integrator", "order"),
    [
        ("acceleration", "semi_implicit_euler", 1.0),
        ("acceleration", "euler", 1.0),
        ("torque", "semi_implicit_euler", 1.0),
        ("torque", "euler", 1.0),
        ("torque", "rk4", 4.0),
    ],
)
def test_order_of_convergence_on_the_oscillator(level, integrator, order):
    errors = [final_error(level, integrator, dt) for dt in (0.01, 0.005, 0.0025)]
    observed = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(observed, order, atol=0.1)


def test_semi_implicit_euler_conserves_its_modified_energy():
    # one step maps (q, v) by [[1 - h^2 W^2, h], [-h W^2, 1]], which keeps
    # W^2 q^2 + v^2 - h W^2 q v exactly (and has determinant 1); as |h W^2 q v| <=
    # h W / 2 (W^2 q^2 + v^2), the energy stays within a factor (1 + h W / 2) /
    # (1 - h W / 2) of its initial value over any number of periods
    h = 0.05
    q, v = oscillate("acceleration", "semi_implicit_euler", h, 20_000).T  # 1000 s
    modified = W**2 * q**2 + v**2 - h * W**2 * q * v
    np.testing.assert_allclose(modified, modified[0], rtol=1e-10)
    energy = W**2 * q**2 + v**2
    bound = (1.0 + 0.5 * h * W) / (1.0 - 0.5 * h * W)
    assert np.all((energy / energy[0] <= bound) & (energy / energy[0] >= 1.0 / bound))


def test_explicit_euler_energy_grows_by_a_known_factor():
    # (q + h v, v - h W^2 q): W^2 q1^2 + v1^2 = (1 + h^2 W^2) (W^2 q^2 + v^2)
    h, steps = 0.01, 2000
    q, v = oscillate("acceleration", "euler", h, steps).T
    energy = W**2 * q**2 + v**2
    growth = (1.0 + h**2 * W**2) ** np.arange(steps + 1)
    np.testing.assert_allclose(energy / energy[0], growth, rtol=1e-10)


def test_torque_rk4_is_accurate_over_many_periods():
    dt, t_end = 0.01, 20.0  # s, about ten periods
    q, dq = oscillate("torque", "rk4", dt, round(t_end / dt))[-1]
    eq, edq = exact_oscillator(t_end)
    assert math.hypot(q - eq, dq - edq) < 1e-6
