"""Support margin of a run with contacts: the static (quasi-static) balance criterion.

At each step, the support polygon is the convex hull of the xy of the active contacts'
support points: a point contact gives its position, a surface contact of ``size = [lx,
ly]`` the four corners ``p ± (lx/2) t1 ± (ly/2) t2`` of its rectangle, with p the frame
origin and (t1, t2) the tangents of its normal
(:func:`analyzer.controllers.hqp.contacts.tangents`, the rectangle the contact level's
wrench rows use: it does not follow the foot's yaw). The margin is the signed distance
(m) of the CoM's xy to the polygon's boundary: > 0 inside, ≤ 0 outside; with fewer than
3 non-collinear points (one or two point contacts in a line) the hull is a segment or a
point and the margin is minus the distance to it.

What it measures: the CoM's ground projection inside the support polygon, the balance
criterion of a robot at rest (quasi-static motion) standing on flat ground (contact
normals along z; the xy projection is the ground's). It is not a dynamic-balance
criterion: a moving robot's balance is judged by its ZMP or its contact wrench cone,
which the contact level's force rows (friction pyramid, centre-of-pressure bounds)
enforce at every step; a negative margin in a fast motion is not a fall.

Inputs are logged arrays only: ``/analyzer/contacts`` ``position`` and ``com``
(:class:`analyzer.log.reader.RunData`) and the contact tables of the ``analyzer.case``
metadata (``kind``, ``normal``, ``size``; the defaults of :mod:`analyzer.tasks.contact`).

Metrics (``metrics.json`` ``contacts``): ``support_margin_min`` (m), the smallest margin
over the steps with at least one active contact and finite numbers, and
``support_margin_min_t`` (s), its step's time; None when no step gives a number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from analyzer.controllers.hqp.contacts import SURFACE, tangents
from analyzer.metrics.common import json_float
from analyzer.tasks.contact import KIND

DEFAULT_NORMAL = (0.0, 0.0, 1.0)
"""The ``contact`` task's default normal (world), as :mod:`analyzer.tasks.contact`."""


@dataclass(frozen=True)
class ContactGeometry:
    """What the support polygon needs of one contact besides its position.

    Attributes:
        normal: (3,) unit normal in the world.
        size: [lx, ly] of a surface contact's rectangle (m), None for a point contact.
    """

    normal: tuple[float, float, float]
    size: tuple[float, float] | None = None


def contact_geometry(case: Mapping[str, Any]) -> dict[str, ContactGeometry]:
    """Each contact task's geometry from the ``analyzer.case`` metadata's ``tasks``
    tables (the case as logged), by task name."""
    out = {}
    for table in case.get("tasks", ()) or ():
        if table.get("type") != "contact":
            continue
        n = np.asarray(table.get("normal", DEFAULT_NORMAL), float)
        n = n / np.linalg.norm(n)
        size = table.get("size") if table.get("kind", KIND.default) == SURFACE else None
        out[str(table["name"])] = ContactGeometry(
            (float(n[0]), float(n[1]), float(n[2])),
            None if size is None else (float(size[0]), float(size[1])),
        )
    return out


def support_points(position: np.ndarray, geometry: ContactGeometry) -> np.ndarray:
    """(1, 3) a point contact's position, or (4, 3) the corners of a surface contact's
    rectangle ``p ± (lx/2) t1 ± (ly/2) t2`` (m, world)."""
    p = np.asarray(position, float).reshape(1, 3)
    if geometry.size is None:
        return p
    t1, t2 = tangents(np.array(geometry.normal))
    hx, hy = 0.5 * geometry.size[0], 0.5 * geometry.size[1]
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    return p + signs[:, :1] * hx * t1 + signs[:, 1:] * hy * t2


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """z of (a − o) × (b − o)."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(h, 2) the vertices of the convex hull of (n, 2) points, counter-clockwise, without
    collinear points (Andrew's monotone chain); h = 1 or 2 for a point or a segment."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, float).reshape(-1, 2)})
    if len(pts) <= 2:
        return np.array(pts, float).reshape(-1, 2)
    P = np.array(pts)

    def chain(order: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in order:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0.0:
                out.pop()
            out.append(p)
        return out[:-1]

    hull = chain(P) + chain(P[::-1])
    return np.array(hull, float).reshape(-1, 2)


def segment_distance(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from x to the segment [a, b] (2D; a point when a == b)."""
    d = b - a
    dd = float(d @ d)
    s = 0.0 if dd == 0.0 else min(1.0, max(0.0, float((x - a) @ d) / dd))
    return float(np.linalg.norm(x - (a + s * d)))


def signed_distance(x: np.ndarray, points: np.ndarray) -> float:
    """Signed distance (m) of the 2D point x to the boundary of the convex hull of
    ``points`` ((n, 2), n ≥ 1): > 0 inside, ≤ 0 outside; minus the distance to the hull
    when it is a segment or a point (module docstring)."""
    x = np.asarray(x, float)
    hull = convex_hull(points)
    if len(hull) == 1:
        return -float(np.linalg.norm(x - hull[0]))
    if len(hull) == 2:
        return -segment_distance(x, hull[0], hull[1])
    edges = list(zip(hull, np.roll(hull, -1, axis=0), strict=True))
    distance = min(segment_distance(x, a, b) for a, b in edges)
    inside = all(_cross(a, b, x) >= 0.0 for a, b in edges)
    return distance if inside else -distance


def support_margin(run: Any) -> np.ndarray:
    """(K,) the support margin (m) of each step of ``run`` (an
    :class:`analyzer.log.RunData` with contacts): NaN where no contact is active or a
    number is not finite (a failed step's positions stay finite; a log without
    ``position``/``com`` gives NaN everywhere); empty (0,) without contacts."""
    contacts = getattr(run, "contacts", None) or {}
    com = getattr(run, "com", None)
    if not contacts or com is None:
        return np.zeros(0) if not contacts else np.full(run.steps, np.nan)
    geometry = contact_geometry(run.case)
    names = [n for n in contacts if n in geometry and contacts[n].position is not None]
    out = np.full(len(com), np.nan)
    for k in range(len(com)):
        active = [n for n in names if contacts[n].active[k]]
        if not active:
            continue
        pts = np.vstack([support_points(contacts[n].position[k], geometry[n]) for n in active])
        if np.isfinite(pts).all() and np.isfinite(com[k]).all():
            out[k] = signed_distance(com[k, :2], pts[:, :2])
    return out


def support_metrics(run: Any, margin: np.ndarray | None = None) -> dict[str, float | None]:
    """``support_margin_min`` (m) and ``support_margin_min_t`` (s) of ``run`` (module
    docstring); ``margin``: its :func:`support_margin` when computed already."""
    m = support_margin(run) if margin is None else np.asarray(margin, float)
    ok = np.isfinite(m)
    if not ok.any():
        return {"support_margin_min": None, "support_margin_min_t": None}
    k = int(np.flatnonzero(ok)[np.argmin(m[ok])])
    return {
        "support_margin_min": json_float(float(m[k])),
        "support_margin_min_t": json_float(float(run.t[k])),
    }
