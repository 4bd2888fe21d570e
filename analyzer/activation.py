"""Activation functions: time profiles of a transition and state-driven activation buffers.

Every function is pure, vectorises over numpy arrays and returns values in [0, 1].

Time profiles map the normalised transition time ``s = (t - t_start) / duration`` to an
activation: ``profile(0) = 0`` and ``profile(1) = 1``; values outside [0, 1] are clamped.
State-driven buffers map a scalar signal (a joint angle, a distance, a manipulability
index) to an activation that is 1 where the task must be fully active.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

ArrayLike = float | np.ndarray


def linear_ramp(s: ArrayLike) -> ArrayLike:
    """Linear ramp ``h = s`` clamped to [0, 1] (Kim 2019 "linear" profile).

    Continuous in value, not in derivative at s = 0 and s = 1.
    """
    return np.clip(s, 0.0, 1.0)


def cubic_spline(s: ArrayLike) -> ArrayLike:
    """Cubic smoothstep ``h = 3 s^2 - 2 s^3`` (Kim 2019 Fig. 3, "cubic spline").

    Value and first derivative are continuous at s = 0 and s = 1 (h' = 0 there).
    """
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def quintic(s: ArrayLike) -> ArrayLike:
    """Quintic (minimum-jerk) ramp ``h = 10 s^3 - 15 s^4 + 6 s^5``.

    Value, first and second derivatives are continuous at s = 0 and s = 1 (h' = h'' = 0
    there). Used for reference trajectories at the acceleration/torque level, where a
    cubic's jump of h'' at the endpoints is a jump of the feed-forward acceleration and so
    of the torque, which would be mistaken for a transition jump.
    """
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def smooth_ramp(s: ArrayLike) -> ArrayLike:
    """Alias of :func:`cubic_spline`: the smooth ramp used for schedule transitions."""
    return cubic_spline(s)


TANH_STEEPNESS = 6.0
"""Default steepness k of :func:`tanh_sigmoid`."""


def tanh_sigmoid(s: ArrayLike, steepness: float = TANH_STEEPNESS) -> ArrayLike:
    """Hyperbolic-tangent sigmoid rescaled to hit 0 at s = 0 and 1 at s = 1 exactly.

    ``h = (tanh(k (s - 1/2)) + tanh(k/2)) / (2 tanh(k/2))`` with ``k = steepness``.
    Kim 2019 names "hyperbolic tangent sigmoid" without a formula; the rescaling is our
    decision so that the endpoints are exact (the paper's β = 0 / β = 1 properties need it).
    Continuous in value at the endpoints; the derivative there is small, not zero.
    """
    s = np.clip(s, 0.0, 1.0)
    half = np.tanh(0.5 * steepness)
    return (np.tanh(steepness * (s - 0.5)) + half) / (2.0 * half)


def step(s: ArrayLike) -> ArrayLike:
    """Abrupt profile: 0 before the event, 1 from the event on (s >= 0)."""
    return np.where(np.asarray(s) >= 0.0, 1.0, 0.0) if np.ndim(s) else float(s >= 0.0)


PROFILES: dict[str, Callable[[ArrayLike], ArrayLike]] = {
    "linear": linear_ramp,
    "cubic": cubic_spline,
    "quintic": quintic,
    "smooth": smooth_ramp,
    "tanh": tanh_sigmoid,
}
"""Registry of time profiles by the name used in case files (``profile = "cubic"``)."""


def _linear_rates(s: float) -> tuple[float, float]:
    return (1.0, 0.0) if 0.0 < s < 1.0 else (0.0, 0.0)


def _cubic_rates(s: float) -> tuple[float, float]:
    # h = 3 s^2 - 2 s^3  ->  h' = 6 s (1 - s), h'' = 6 - 12 s  (Kim 2019 Fig. 3 cubic spline)
    return (6.0 * s * (1.0 - s), 6.0 - 12.0 * s) if 0.0 < s < 1.0 else (0.0, 0.0)


def _quintic_rates(s: float) -> tuple[float, float]:
    # h' = 30 s^2 (1 - s)^2, h'' = 60 s (1 - s) (1 - 2 s)
    return (30.0 * s * s * (1 - s) ** 2, 60.0 * s * (1 - s) * (1 - 2 * s)) if 0 < s < 1 else (0, 0)


def _tanh_rates(s: float) -> tuple[float, float]:
    if not 0.0 < s < 1.0:
        return 0.0, 0.0
    k = TANH_STEEPNESS
    th = math.tanh(k * (s - 0.5))
    sech2 = 1.0 - th * th
    scale = 1.0 / (2.0 * math.tanh(0.5 * k))
    return scale * k * sech2, scale * (-2.0 * k * k * sech2 * th)


PROFILE_RATES: dict[str, Callable[[float], tuple[float, float]]] = {
    "linear": _linear_rates,
    "cubic": _cubic_rates,
    "quintic": _quintic_rates,
    "smooth": _cubic_rates,
    "tanh": _tanh_rates,
}
"""First and second derivatives ``(h'(s), h''(s))`` of each profile of
:data:`PROFILES` (0 outside the open interval (0, 1), where the
profiles are clamped). Every profile usable by a target needs an entry here."""


def profile_value(name: str, s: float) -> tuple[float, float, float]:
    """``(h, h', h'')`` of profile ``name`` at normalised time ``s`` (clamped to [0, 1])."""
    rate, accel = PROFILE_RATES[name](s)
    return float(PROFILES[name](s)), rate, accel


def progress(t: float, t_start: float, duration: float) -> float:
    """Normalised transition time ``s`` in [0, 1]; an abrupt event (duration 0) gives 1."""
    if duration <= 0.0:
        return 1.0 if t >= t_start else 0.0
    return float(np.clip((t - t_start) / duration, 0.0, 1.0))


def joint_limit_buffer(q: ArrayLike, lower: float, upper: float, buffer: float) -> ArrayLike:
    """Lee 2012 eq. (34)–(35): activation of a joint-limit task from the joint angle.

    ``h = 1`` beyond a limit, ``h = 0`` in ``[lower + buffer, upper - buffer]``, and the
    sinusoids ``f`` (upper side) and ``g`` (lower side) inside the buffers:

        f(q) = 0.5 + 0.5 sin(pi/buffer (q - (upper - buffer)) - pi/2)      # eq. (35)
        g(q) = 0.5 + 0.5 sin(pi/buffer (q - lower) + pi/2)

    Value and first derivative are continuous at all four breakpoints.

    Args:
        q: joint angle(s) in rad.
        lower, upper: joint limits q_lowerLimit, q_upperLimit in rad.
        buffer: buffer length beta in rad (> 0, at most half the range).
    """
    if np.ndim(q) == 0:  # one joint per step in the run loop: the same formulas, no arrays
        x = float(q)
        if x <= lower or x >= upper:
            return 1.0
        if x < lower + buffer:
            return float(0.5 + 0.5 * np.sin(np.pi / buffer * (x - lower) + np.pi / 2))
        if x > upper - buffer:
            return float(0.5 + 0.5 * np.sin(np.pi / buffer * (x - (upper - buffer)) - np.pi / 2))
        return 0.0
    q = np.asarray(q, dtype=float)
    f = 0.5 + 0.5 * np.sin(np.pi / buffer * (q - (upper - buffer)) - np.pi / 2)
    g = 0.5 + 0.5 * np.sin(np.pi / buffer * (q - lower) + np.pi / 2)
    h = np.where(q >= upper, 1.0, 0.0)
    h = np.where((q > upper - buffer) & (q < upper), f, h)
    h = np.where((q > lower) & (q < lower + buffer), g, h)
    h = np.where(q <= lower, 1.0, h)
    return h if h.ndim else float(h)


def distance_buffer(d: ArrayLike, d_ref: float, buffer: float) -> ArrayLike:
    """Kim 2019 Sec. IV-C: activation of an avoidance task from a distance ``d``.

    0 for ``d >= d_ref + buffer``, 1 for ``d <= d_ref``, and the smooth (C1) sinusoid
    ``0.5 + 0.5 cos(pi (d - d_ref) / buffer)`` in between ("similar to the joint limit").
    The same shape serves the manipulability-driven singular-direction activation with
    the roles reversed (see :func:`manipulability_activation`).
    """
    d = np.asarray(d, dtype=float)
    x = np.clip((d - d_ref) / buffer, 0.0, 1.0)
    h = 0.5 + 0.5 * np.cos(np.pi * x)
    return h if h.ndim else float(h)


def manipulability_activation(w: ArrayLike, w_min: float, w_max: float) -> ArrayLike:
    """Kim 2019 Sec. IV-B, Fig. 5(b): activation of a singular sub-task from manipulability.

    1 for ``w >= w_max`` (far from the singularity: the task is kept), 0 for
    ``w <= w_min``, C1 sinusoid in between, so the singular direction is removed
    gradually as ``w = sqrt(det(J J^T))`` decreases.
    """
    return 1.0 - distance_buffer(w, w_min, w_max - w_min)
