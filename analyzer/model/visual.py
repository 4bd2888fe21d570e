"""One piece of visual geometry of a link, as read from a URDF ``<visual>`` element."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GEOMETRIES = ("box", "cylinder", "sphere", "mesh")
"""The geometry kinds a :class:`Visual` can have."""

DEFAULT_RGBA = (0.7, 0.7, 0.7, 1.0)
"""Colour of a visual without a material colour (light grey, opaque)."""


@dataclass(frozen=True)
class Visual:
    """Visual geometry attached to a link (what Foxglove draws).

    Attributes:
        link: name of the link the geometry is attached to.
        origin: (4, 4) placement of the geometry in the link frame (read-only array).
        geometry: ``'box'``, ``'cylinder'``, ``'sphere'`` or ``'mesh'``.
        size: box: (x, y, z) edge lengths in m; cylinder: (radius, length) in m, axis
            along the geometry's z; sphere: (radius,) in m; mesh: (sx, sy, sz) scale (a negative
            factor mirrors the mesh).
        mesh: the mesh file name exactly as written in the URDF (e.g.
            ``package://...``); never resolved or required to exist. None otherwise.
        rgba: colour, each component in [0, 1].
    """

    link: str
    origin: np.ndarray
    geometry: str
    size: tuple[float, ...]
    mesh: str | None = None
    rgba: tuple[float, float, float, float] = DEFAULT_RGBA

    def __post_init__(self) -> None:
        origin = np.array(self.origin, dtype=float)
        origin.setflags(write=False)
        object.__setattr__(self, "origin", origin)
