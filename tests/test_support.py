"""The support margin (analyzer.metrics.support) against independent references: scipy's
ConvexHull (Qhull) for the polygon and brute force (every hull edge's distance, the
facets' half-planes for inside) for the signed distance; degenerate hulls (a segment, a
point) by hand; a surface contact's corners by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from analyzer.metrics.support import (
    ContactGeometry,
    contact_geometry,
    convex_hull,
    signed_distance,
    support_metrics,
    support_points,
)


def _segment_distance(x, a, b):
    """Brute force: the distance to 2001 points of the segment, refined at the best."""
    s = np.linspace(0.0, 1.0, 2001)
    pts = a + s[:, None] * (b - a)
    d = np.linalg.norm(pts - x, axis=1)
    i = int(np.argmin(d))
    lo, hi = s[max(i - 1, 0)], s[min(i + 1, 2000)]
    for _ in range(60):  # ternary search: the distance is convex along the segment
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if np.linalg.norm(a + m1 * (b - a) - x) < np.linalg.norm(a + m2 * (b - a) - x):
            hi = m2
        else:
            lo = m1
    return float(np.linalg.norm(a + 0.5 * (lo + hi) * (b - a) - x))


def _reference(x, points):
    """Signed distance from Qhull: inside from the facet equations, distance brute force."""
    hull = ConvexHull(points)
    inside = bool(np.all(hull.equations[:, :2] @ x + hull.equations[:, 2] <= 0.0))
    d = min(_segment_distance(x, points[i], points[j]) for i, j in hull.simplices)
    return d if inside else -d


@pytest.mark.parametrize("seed", range(8))
def test_signed_distance_matches_qhull_and_brute_force(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1.0, 1.0, size=(rng.integers(3, 12), 2))
    hull = convex_hull(points)
    ref = ConvexHull(points)
    assert sorted(map(tuple, hull)) == sorted(map(tuple, points[ref.vertices]))
    nxt = np.roll(hull, -1, axis=0)
    area = 0.5 * float(np.sum(hull[:, 0] * nxt[:, 1] - hull[:, 1] * nxt[:, 0]))
    assert area == pytest.approx(ref.volume, rel=1e-12) and area > 0  # counter-clockwise
    signs = set()
    for x in rng.uniform(-1.5, 1.5, size=(25, 2)):
        d = signed_distance(x, points)
        assert d == pytest.approx(_reference(x, points), abs=1e-9)
        signs.add(np.sign(d))
    assert signs == {-1.0, 1.0}  # points inside and outside were both tested


def test_degenerate_hulls_give_minus_the_distance():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # collinear: a segment
    assert len(convex_hull(line)) == 2
    assert signed_distance(np.array([1.0, 0.5]), line) == pytest.approx(-0.5)
    assert signed_distance(np.array([3.0, 0.0]), line) == pytest.approx(-1.0)
    assert signed_distance(np.array([1.0, 0.0]), line) == 0.0
    point = np.array([[1.0, 1.0], [1.0, 1.0]])
    assert signed_distance(np.array([4.0, 5.0]), point) == pytest.approx(-5.0)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.0]])
    assert signed_distance(np.array([0.5, 0.2]), square) == pytest.approx(0.2)
    assert signed_distance(np.array([1.0, 0.5]), square) == 0.0  # on an edge


def test_surface_corners_and_case_geometry():
    case = {
        "tasks": [
            {"name": "sole", "type": "contact", "kind": "surface", "size": [0.2, 0.1]},
            {"name": "foot", "type": "contact", "normal": [0.0, 0.0, 2.0]},
            {"name": "com", "type": "com"},
        ]
    }
    geometry = contact_geometry(case)
    assert set(geometry) == {"sole", "foot"}
    assert geometry["foot"] == ContactGeometry((0.0, 0.0, 1.0), None)
    corners = support_points(np.array([1.0, 2.0, 0.5]), geometry["sole"])
    # normal z: t1 = x (lx = 0.2), t2 = y (ly = 0.1)
    expected = {(1.1, 2.05), (0.9, 2.05), (0.9, 1.95), (1.1, 1.95)}
    assert {tuple(np.round(c[:2], 12)) for c in corners} == expected
    np.testing.assert_allclose(corners[:, 2], 0.5)
    assert support_points(np.array([1.0, 2.0, 0.5]), geometry["foot"]).shape == (1, 3)


def test_support_metrics_minimum_and_its_time():
    class Run:
        t = np.array([0.0, 0.1, 0.2, 0.3])

    margin = np.array([np.nan, 0.3, -0.2, 0.1])
    assert support_metrics(Run(), margin) == {
        "support_margin_min": -0.2,
        "support_margin_min_t": 0.2,
    }
    nothing = support_metrics(Run(), np.full(4, np.nan))
    assert nothing == {"support_margin_min": None, "support_margin_min_t": None}
