"""Tests of the activation functions (analyzer/activation.py).

Every function is checked at its breakpoints: exact endpoint values, value continuity,
and first-derivative continuity (or the documented lack of it) by one-sided finite
differences of second order, ``(-3 f(x) + 4 f(x ± e) - f(x ± 2e)) / (± 2e)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from analyzer import activation as act

E = 1e-5  # finite-difference step


def right_slope(f, x: float) -> float:
    return float((-3 * f(x) + 4 * f(x + E) - f(x + 2 * E)) / (2 * E))


def left_slope(f, x: float) -> float:
    return float((3 * f(x) - 4 * f(x - E) + f(x - 2 * E)) / (2 * E))


def assert_c1(f, x: float, slope: float | None = None, atol: float = 1e-6) -> None:
    """f is continuous with a continuous first derivative at x (equal to ``slope``)."""
    assert f(x - 1e-9) == pytest.approx(f(x), abs=1e-6)
    assert f(x + 1e-9) == pytest.approx(f(x), abs=1e-6)
    left, right = left_slope(f, x), right_slope(f, x)
    assert left == pytest.approx(right, abs=atol)
    if slope is not None:
        assert left == pytest.approx(slope, abs=atol)


GRID = np.linspace(-0.5, 1.5, 401)

# ---------------------------------------------------------------------- time profiles


@pytest.mark.parametrize("name", sorted(act.PROFILES))
def test_profiles_hit_their_endpoints_exactly_and_clamp(name):
    f = act.PROFILES[name]
    assert float(f(0.0)) == 0.0
    assert float(f(1.0)) == 1.0
    assert float(f(-0.3)) == 0.0 and float(f(1.7)) == 1.0
    values = np.asarray(f(GRID))
    assert values.shape == GRID.shape
    assert np.all((values >= 0.0) & (values <= 1.0))
    assert np.all(np.diff(values) >= 0.0)  # monotone


def test_registry_names():
    assert act.PROFILES["linear"] is act.linear_ramp
    assert act.PROFILES["cubic"] is act.cubic_spline
    assert act.PROFILES["smooth"] is act.smooth_ramp
    assert act.PROFILES["tanh"] is act.tanh_sigmoid


def test_linear_ramp_value_but_not_slope_is_continuous():
    f = act.linear_ramp
    np.testing.assert_array_equal(f(np.array([0.25, 0.5])), [0.25, 0.5])
    for x, (left, right) in {0.0: (0.0, 1.0), 1.0: (1.0, 0.0)}.items():
        assert f(x - 1e-9) == pytest.approx(f(x), abs=1e-8)
        assert f(x + 1e-9) == pytest.approx(f(x), abs=1e-8)
        assert left_slope(f, x) == pytest.approx(left, abs=1e-8)
        assert right_slope(f, x) == pytest.approx(right, abs=1e-8)


@pytest.mark.parametrize("f", [act.cubic_spline, act.smooth_ramp])
def test_cubic_spline_is_c1_with_zero_slope_at_the_ends(f):
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(f(s), 3 * s**2 - 2 * s**3, atol=1e-15)
    assert_c1(f, 0.0, slope=0.0)
    assert_c1(f, 1.0, slope=0.0)
    assert_c1(f, 0.5, slope=1.5)  # 6 s (1 - s) at 0.5


@pytest.mark.parametrize("k", [2.0, 6.0, 10.0])
def test_tanh_sigmoid_endpoints_symmetry_and_small_end_slope(k):
    f = lambda s: act.tanh_sigmoid(s, steepness=k)  # noqa: E731
    assert float(f(0.0)) == 0.0 and float(f(1.0)) == 1.0
    s = np.linspace(0.0, 1.0, 21)
    np.testing.assert_allclose(f(s) + f(1.0 - s), 1.0, atol=1e-14)
    # inside slope at the ends: k (1 - tanh^2(k/2)) / (2 tanh(k/2)); outside: 0
    inner = k * (1 - np.tanh(k / 2) ** 2) / (2 * np.tanh(k / 2))
    assert right_slope(f, 0.0) == pytest.approx(inner, rel=1e-6)
    assert left_slope(f, 1.0) == pytest.approx(inner, rel=1e-6)
    assert left_slope(f, 0.0) == 0.0 and right_slope(f, 1.0) == 0.0
    assert f(1e-9) == pytest.approx(0.0, abs=1e-8)


def test_tanh_sigmoid_default_end_slope_is_small_not_zero():
    slope = right_slope(act.tanh_sigmoid, 0.0)
    assert 0.0 < slope < 0.05


def test_step_profile():
    assert act.step(-1e-12) == 0.0 and act.step(0.0) == 1.0 and act.step(3.0) == 1.0
    assert isinstance(act.step(0.5), float)
    np.testing.assert_array_equal(act.step(np.array([-1.0, 0.0, 0.2])), [0.0, 1.0, 1.0])


def test_progress():
    assert act.progress(2.0, 1.0, 4.0) == 0.25
    assert act.progress(0.0, 1.0, 4.0) == 0.0
    assert act.progress(9.0, 1.0, 4.0) == 1.0
    assert act.progress(1.0, 1.0, 0.0) == 1.0  # abrupt: 1 from the event on
    assert act.progress(0.99, 1.0, 0.0) == 0.0


# ---------------------------------------------------------------------- state-driven buffers

LOWER, UPPER, BUFFER = -1.6, 1.6, 0.2  # the values of Lee 2012 Sec. V-B


def lee_eq_34(q: float) -> float:
    """Lee 2012 eq. (34)–(35), written independently."""
    if q >= UPPER or q <= LOWER:
        return 1.0
    if q > UPPER - BUFFER:
        return 0.5 + 0.5 * np.sin(np.pi / BUFFER * (q - (UPPER - BUFFER)) - np.pi / 2)
    if q < LOWER + BUFFER:
        return 0.5 + 0.5 * np.sin(np.pi / BUFFER * (q - LOWER) + np.pi / 2)
    return 0.0


def jl(q):
    return act.joint_limit_buffer(q, LOWER, UPPER, BUFFER)


def test_joint_limit_buffer_matches_eq_34_35():
    qs = np.linspace(-2.0, 2.0, 801)
    np.testing.assert_allclose(jl(qs), [lee_eq_34(q) for q in qs], atol=1e-15)
    assert isinstance(jl(0.3), float)


def test_joint_limit_buffer_breakpoints_are_exact_and_c1():
    assert jl(UPPER) == 1.0 and jl(LOWER) == 1.0
    assert jl(UPPER - BUFFER) == 0.0 and jl(LOWER + BUFFER) == 0.0
    assert jl(UPPER - BUFFER / 2) == pytest.approx(0.5, abs=1e-15)
    assert jl(LOWER + BUFFER / 2) == pytest.approx(0.5, abs=1e-15)
    assert jl(5.0) == 1.0 and jl(-5.0) == 1.0 and jl(0.0) == 0.0
    for q in (LOWER, LOWER + BUFFER, UPPER - BUFFER, UPPER):
        assert_c1(jl, q, slope=0.0, atol=1e-6)
    # steepest point of the buffer: slope pi / (2 beta)
    assert_c1(jl, UPPER - BUFFER / 2, slope=np.pi / (2 * BUFFER), atol=1e-6)


@pytest.mark.parametrize(("d_ref", "buffer"), [(0.1, 0.05), (0.0, 1.0)])
def test_distance_buffer_breakpoints_are_exact_and_c1(d_ref, buffer):
    f = lambda d: act.distance_buffer(d, d_ref, buffer)  # noqa: E731
    assert f(d_ref) == 1.0 and f(d_ref - 1.0) == 1.0
    assert f(d_ref + buffer) == 0.0 and f(d_ref + 10 * buffer) == 0.0
    assert f(d_ref + buffer / 2) == pytest.approx(0.5, abs=1e-15)
    assert_c1(f, d_ref, slope=0.0, atol=1e-6 / buffer)
    assert_c1(f, d_ref + buffer, slope=0.0, atol=1e-6 / buffer)
    d = np.linspace(d_ref - buffer, d_ref + 2 * buffer, 301)
    values = f(d)
    assert np.all(np.diff(values) <= 0.0) and np.all((values >= 0) & (values <= 1))


def test_manipulability_activation_breakpoints_are_exact_and_c1():
    w_min, w_max = 0.01, 0.05
    f = lambda w: act.manipulability_activation(w, w_min, w_max)  # noqa: E731
    assert f(w_min) == 0.0 and f(0.0) == 0.0
    assert f(w_max) == 1.0 and f(1.0) == 1.0
    assert f(0.5 * (w_min + w_max)) == pytest.approx(0.5, abs=1e-15)
    assert_c1(f, w_min, slope=0.0, atol=1e-4)
    assert_c1(f, w_max, slope=0.0, atol=1e-4)
    w = np.linspace(0.0, 0.1, 301)
    assert np.all(np.diff(f(w)) >= 0.0)
