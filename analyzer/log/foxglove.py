"""Foxglove's own messages of the log, built with the SDK (``foxglove.messages``).

``/tf`` is a ``foxglove.FrameTransforms`` of the link poses, ``/scene`` a
``foxglove.SceneUpdate`` of the robot's visuals (and obstacles); the SDK encodes them as
protobuf with the official schemas. This module builds the message objects from numbers.

Visuals are duck-typed (this module never imports :mod:`analyzer.model`): any object with
``link``, ``origin`` (4x4 pose in the link frame, m), ``geometry`` (``box`` | ``cylinder``
| ``sphere`` | ``mesh``), ``size``, ``mesh`` and ``rgba`` works. ``size`` follows the URDF
attributes: box ``(x, y, z)`` edge lengths (m), cylinder ``(radius, length)`` (m), sphere
``(radius,)`` (m), mesh ``(sx, sy, sz)`` scale factors (empty = 1).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import unquote, urlparse

import numpy as np
from foxglove import messages as fm

from analyzer.errors import ModelError

WORLD_FRAME = "world"
DEFAULT_RGBA = (0.7, 0.7, 0.7, 1.0)
OBSTACLE_RGBA = (0.9, 0.1, 0.1, 0.4)
FORCE_RGBA = (0.1, 0.8, 0.2, 1.0)
FORCE_ARROW_SCALE = 0.01
"""Length in m of a contact force arrow per N of force (a 10 N force: a 0.1 m arrow)."""
FORCE_HEAD_FRACTION = 0.2  # part of an arrow's length that is its head
FORCE_SHAFT_DIAMETER = 0.008  # m
FORCE_HEAD_DIAMETER = 0.016  # m

MESH_MEDIA_TYPES = {
    ".stl": "model/stl",
    ".dae": "model/vnd.collada+xml",
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
    ".obj": "model/obj",
}
"""Media type of a mesh file by suffix; unknown suffixes get ``""`` (Foxglove guesses)."""


class VisualLike(Protocol):
    """What :func:`visual_entities` reads from a visual (``analyzer.model.Visual``)."""

    link: str
    origin: np.ndarray
    geometry: str
    size: tuple[float, ...]
    mesh: str | None
    rgba: tuple[float, float, float, float] | None


def timestamp(ns: int) -> fm.Timestamp:
    """``foxglove.Timestamp`` from integer nanoseconds (>= 0)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return fm.Timestamp(sec=sec, nsec=nsec)


def vector3(v: Sequence[float]) -> fm.Vector3:
    """``foxglove.Vector3`` from 3 numbers (m, or scale factors)."""
    return fm.Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def color(rgba: Sequence[float] | None) -> fm.Color:
    """``foxglove.Color`` from r, g, b, a in [0, 1] (None -> light grey)."""
    r, g, b, a = DEFAULT_RGBA if rgba is None else rgba
    return fm.Color(r=float(r), g=float(g), b=float(b), a=float(a))


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a 3x3 rotation matrix
    (:func:`quaternions_from_matrices` of one matrix)."""
    return quaternions_from_matrices(np.asarray(R, dtype=float)[None])[0]


def quaternions_from_matrices(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` with ``w >= 0`` of rotation matrices (n, 3, 3),
    shape (n, 4).

    Shepperd's method: the largest of ``4 w^2, 4 x^2, 4 y^2, 4 z^2`` (read from the trace
    and the diagonal) is used as the pivot so the division is always well conditioned.
    """
    R = np.asarray(R, dtype=float)
    d0, d1, d2 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = d0 + d1 + d2
    pivot = np.argmax(np.stack((tr, d0, d1, d2), axis=1), axis=1)
    # per pivot: s (= 4 w, 4 x, 4 y or 4 z) and the quaternion times s
    radicand = np.choose(
        pivot, (1.0 + tr, 1.0 + d0 - d1 - d2, 1.0 + d1 - d0 - d2, 1.0 + d2 - d0 - d1)
    )
    s = 2.0 * np.sqrt(np.maximum(radicand, 0.0))
    ss = 0.25 * s * s
    a21, a02, a10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    p01, p02, p12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    scaled = np.choose(
        pivot[None, :],
        (
            np.stack((a21, a02, a10, ss)),  # pivot w
            np.stack((ss, p01, p02, a21)),  # pivot x
            np.stack((p01, ss, p12, a02)),  # pivot y
            np.stack((p02, p12, ss, a10)),  # pivot z
        ),
    ).T
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (R.shape[0], 1))
    ok = s > 0
    quat[ok] = scaled[ok] / s[ok, None]
    quat /= np.sqrt(np.sum(quat * quat, axis=1))[:, None]
    quat[quat[:, 3] < 0] *= -1.0
    return quat


def pose(T: np.ndarray) -> fm.Pose:
    """``foxglove.Pose`` of a 4x4 homogeneous transform (translation in m)."""
    T = np.asarray(T, dtype=float)
    x, y, z, w = quaternion_from_matrix(T[:3, :3]).tolist()
    return fm.Pose(position=vector3(T[:3, 3]), orientation=fm.Quaternion(x=x, y=y, z=z, w=w))


def frame_transforms(
    ns: int, poses: Mapping[str, np.ndarray], links: Iterable[str], parent: str = WORLD_FRAME
) -> fm.FrameTransforms:
    """``foxglove.FrameTransforms``: one transform ``parent -> link`` per link at ``ns``.

    A link named like ``parent`` is skipped (a transform of a frame to itself would make
    a cycle in Foxglove's transform tree).

    Raises:
        ModelError: a link has no pose in ``poses``.
    """
    children = [link for link in links if link != parent]
    missing = [link for link in children if link not in poses]
    if missing:
        raise ModelError(None, f"link '{missing[0]}'", "a world pose from link_poses(q)")
    if not children:
        return fm.FrameTransforms(transforms=[])
    T = np.stack([np.asarray(poses[link], dtype=float) for link in children])
    quats = quaternions_from_matrices(T[:, :3, :3]).tolist()
    origins = T[:, :3, 3].tolist()
    stamp = timestamp(ns)
    Transform, Vector3, Quaternion = fm.FrameTransform, fm.Vector3, fm.Quaternion
    return fm.FrameTransforms(
        transforms=[
            Transform(
                timestamp=stamp,
                parent_frame_id=parent,
                child_frame_id=link,
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=Quaternion(x=r[0], y=r[1], z=r[2], w=r[3]),
            )
            for link, p, r in zip(children, origins, quats, strict=True)
        ]
    )


def entity(
    entity_id: str,
    frame_id: str,
    metadata: Mapping[str, Any] | None = None,
    *,
    ns: int = 0,
    **primitives: Any,
) -> fm.SceneEntity:
    """A ``foxglove.SceneEntity`` stamped ``ns`` (integer ns) that stays until replaced
    (lifetime 0), locked to ``frame_id``, with ``primitives`` (``cubes=[...]``,
    ``spheres=[...]``, ...) and ``metadata`` given as a mapping."""
    metadata = metadata or {}
    return fm.SceneEntity(
        timestamp=timestamp(ns),
        frame_id=frame_id,
        id=entity_id,
        lifetime=fm.Duration(sec=0, nsec=0),
        frame_locked=True,
        metadata=[fm.KeyValuePair(key=str(k), value=str(v)) for k, v in metadata.items()],
        **primitives,
    )


def cube(origin: fm.Pose, size: Sequence[float], rgba=None) -> fm.CubePrimitive:
    """``foxglove.CubePrimitive`` with edge lengths ``size`` (m)."""
    return fm.CubePrimitive(pose=origin, size=vector3(size), color=color(rgba))


def sphere(origin: fm.Pose, radius: float, rgba=None) -> fm.SpherePrimitive:
    """``foxglove.SpherePrimitive`` of radius ``radius`` (m); Foxglove's size is a diameter."""
    return fm.SpherePrimitive(pose=origin, size=vector3((2.0 * radius,) * 3), color=color(rgba))


def cylinder(origin: fm.Pose, radius: float, length: float, rgba=None) -> fm.CylinderPrimitive:
    """``foxglove.CylinderPrimitive`` along the pose's z axis (as URDF cylinders).

    Foxglove's ``size`` is (diameter, diameter, length) in m.
    """
    return fm.CylinderPrimitive(
        pose=origin,
        size=vector3((2.0 * radius, 2.0 * radius, length)),
        bottom_scale=1.0,
        top_scale=1.0,
        color=color(rgba),
    )


def mesh_url(mesh: str, base_dir: Path | None) -> str:
    """URL of a URDF mesh reference for Foxglove.

    URLs with a scheme (``package://``, ``file://``, ``http(s)://``) are kept; a plain path
    is resolved against ``base_dir`` (the URDF's folder) and given as a ``file://`` URL.
    """
    if "://" in mesh:
        return mesh
    p = Path(mesh)
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    return p.resolve().as_uri()


def resolve_mesh(mesh: str, base_dir: Path | None) -> Path | None:
    """The local file of a URDF mesh reference, or None when it does not resolve here.

    ``package://PKG/rest`` is looked up as ``PKG/rest`` in the URDF's folder and each of
    its parents, then in each folder of ``ROS_PACKAGE_PATH`` (as ``<dir>/PKG/rest`` and,
    when ``<dir>`` is the package itself, ``<dir>/rest``); ``file://`` URLs and plain
    paths (relative to the URDF's folder) are used as they are.
    """
    if mesh.startswith("package://"):
        package, _, rest = mesh[len("package://") :].partition("/")
        roots = [] if base_dir is None else [Path(base_dir), *Path(base_dir).resolve().parents]
        candidates = [root / package / rest for root in roots]
        for d in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
            candidates += [Path(d) / package / rest]
            if Path(d).name == package:
                candidates.append(Path(d) / rest)
    elif mesh.startswith("file://"):
        candidates = [Path(unquote(urlparse(mesh).path))]
    elif "://" in mesh:
        return None
    else:
        p = Path(mesh)
        candidates = [p if p.is_absolute() or base_dir is None else Path(base_dir) / p]
    return next((c for c in candidates if c.is_file()), None)


def model(
    origin: fm.Pose, url: str, scale=(1.0, 1.0, 1.0), rgba=None, data: bytes = b""
) -> fm.ModelPrimitive:
    """``foxglove.ModelPrimitive`` of a mesh: its bytes embedded when given, else by URL.

    Foxglove uses ``data`` and ignores ``url`` when ``data`` is not empty.
    ``override_color`` is true only when a color is given (URDF material), so meshes keep
    their own colors otherwise.
    """
    suffix = Path(url.split("?")[0]).suffix.lower()
    return fm.ModelPrimitive(
        pose=origin,
        scale=vector3(scale),
        color=color(rgba),
        override_color=rgba is not None,
        url=url,
        media_type=MESH_MEDIA_TYPES.get(suffix, ""),
        data=bytes(data),
    )


def visual_primitive(v: VisualLike, base_dir: Path | None) -> tuple[str, Any]:
    """The primitive array name (``cubes``, ...) and the primitive of one URDF visual (in
    its link frame).

    Raises:
        ModelError: unknown geometry or a size of the wrong length.
    """
    origin = pose(v.origin)
    size = tuple(float(s) for s in (v.size or ()))
    expected = {"box": 3, "cylinder": 2, "sphere": 1}
    if v.geometry in expected and len(size) != expected[v.geometry]:
        raise ModelError(
            None,
            f"visual of link '{v.link}'",
            f"{expected[v.geometry]} size numbers for a {v.geometry}, got {size}",
        )
    if v.geometry == "box":
        return "cubes", cube(origin, size, v.rgba)
    if v.geometry == "cylinder":
        return "cylinders", cylinder(origin, size[0], size[1], v.rgba)
    if v.geometry == "sphere":
        return "spheres", sphere(origin, size[0], v.rgba)
    if v.geometry == "mesh":
        if not v.mesh:
            raise ModelError(None, f"visual of link '{v.link}'", "a mesh file name")
        scale = size if len(size) == 3 else (1.0, 1.0, 1.0)
        local = resolve_mesh(v.mesh, base_dir)
        data = local.read_bytes() if local is not None else b""
        return "models", model(origin, mesh_url(v.mesh, base_dir), scale, v.rgba, data)
    raise ModelError(
        None, f"visual of link '{v.link}'", f"geometry box|cylinder|sphere|mesh, got {v.geometry!r}"
    )


def visual_entities(
    visuals: Iterable[VisualLike], link_names: Sequence[str], base_dir: Path | None = None
) -> list[fm.SceneEntity]:
    """One frame-locked scene entity per link that has visuals (id ``visual/<link>``), in
    the order of ``link_names``.

    Raises:
        ModelError: a visual's link is not in ``link_names``, or a visual is invalid.
    """
    by_link: dict[str, dict[str, list[Any]]] = {}
    for v in visuals:
        if v.link not in link_names:
            raise ModelError(None, f"visual of link '{v.link}'", f"a link among {list(link_names)}")
        kind, prim = visual_primitive(v, base_dir)
        by_link.setdefault(v.link, {}).setdefault(kind, []).append(prim)
    return [
        entity(f"visual/{n}", n, metadata={"link": n}, **by_link[n])
        for n in link_names
        if n in by_link
    ]


def scene_update(entities: Iterable[fm.SceneEntity]) -> fm.SceneUpdate:
    """``foxglove.SceneUpdate`` adding ``entities`` (no deletions)."""
    return fm.SceneUpdate(deletions=[], entities=list(entities))


def _get(g: Any, key: str, default: Any = None) -> Any:
    if isinstance(g, Mapping):
        return g.get(key, default)
    return getattr(g, key, default)


def _basis_along(d: np.ndarray) -> np.ndarray:
    """A rotation matrix (3x3) whose z axis is the unit vector along ``d`` (nonzero)."""
    z = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _axis_pose(p0: np.ndarray, p1: np.ndarray) -> fm.Pose:
    """Pose at the midpoint of p0-p1 whose z axis points from p0 to p1."""
    T = np.eye(4)
    T[:3, :3] = _basis_along(p1 - p0)
    T[:3, 3] = 0.5 * (p0 + p1)
    return pose(T)


def force_arrow_id(contact: str) -> str:
    """The scene entity id of a contact's force arrow."""
    return f"contact_force/{contact}"


def force_arrow(ns: int, contact: str, position: Sequence[float], force: Sequence[float]):
    """The world-frame scene entity of one contact force: an arrow whose tail is at
    ``position`` (m), pointing along ``force`` (N, world axes), of total length (shaft and
    head) ``|force| * FORCE_ARROW_SCALE`` m; a zero force gives a zero-length arrow."""
    f = np.asarray(force, dtype=float)
    length = float(np.linalg.norm(f)) * FORCE_ARROW_SCALE
    T = np.eye(4)
    if length > 0.0:  # the arrow's +x axis along f (z, x, y of a z-along-f basis)
        T[:3, :3] = np.roll(_basis_along(f), 1, axis=1)
    T[:3, 3] = np.asarray(position, dtype=float)
    arrow = fm.ArrowPrimitive(
        pose=pose(T),
        shaft_length=(1.0 - FORCE_HEAD_FRACTION) * length,
        shaft_diameter=FORCE_SHAFT_DIAMETER,
        head_length=FORCE_HEAD_FRACTION * length,
        head_diameter=FORCE_HEAD_DIAMETER,
        color=color(FORCE_RGBA),
    )
    meta = {"contact": contact, "force_N": f.tolist()}
    return entity(force_arrow_id(contact), WORLD_FRAME, meta, ns=ns, arrows=[arrow])


def force_update(
    ns: int,
    arrows: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    removed: Iterable[str] = (),
) -> fm.SceneUpdate:
    """``foxglove.SceneUpdate`` at ``ns``: the force arrow of each active contact
    (``arrows``: contact -> (position in m, force in N)) and the deletion of the arrows of
    the ``removed`` contacts."""
    deletions = [
        fm.SceneEntityDeletion(
            timestamp=timestamp(ns),
            type=fm.SceneEntityDeletionType.MatchingId,
            id=force_arrow_id(c),
        )
        for c in removed
    ]
    entities = [force_arrow(ns, c, p, f) for c, (p, f) in arrows.items()]
    return fm.SceneUpdate(deletions=deletions, entities=entities)


def obstacle_entity(geometry: Any) -> fm.SceneEntity:
    """Scene entity (translucent red by default) of an obstacle, in the world frame.

    ``geometry`` is a mapping or an object as returned by the obstacle task's
    ``obstacle_geometry()``: ``name`` (entity id ``obstacle/<name>``), ``radius`` (m),
    ``center`` (3,) in m and, for a capsule, ``center_end`` (3,): drawn as a cylinder
    between the two centers plus end spheres (Foxglove has no capsule primitive); optional
    ``rgba``. The ``kind`` key, if any, is implied by ``center_end`` and not read.

    Raises:
        ValueError: no ``center`` or no positive radius.
    """
    name = str(_get(geometry, "name", "obstacle"))
    radius = float(_get(geometry, "radius", 0.0))
    rgba = _get(geometry, "rgba", None) or OBSTACLE_RGBA
    center, center_end = _get(geometry, "center"), _get(geometry, "center_end")
    if not radius > 0.0:
        raise ValueError(f"obstacle {name!r}: expected a positive 'radius', got {radius!r}")
    if center is None:
        raise ValueError(f"obstacle {name!r}: expected a 'center' (3 numbers, m)")
    ends = [np.asarray(c, dtype=float) for c in (center, center_end) if c is not None]
    spheres = []
    for p in ends:
        T = np.eye(4)
        T[:3, 3] = p
        spheres.append(sphere(pose(T), radius, rgba))
    cylinders = []
    if len(ends) == 2 and np.linalg.norm(ends[1] - ends[0]) > 0.0:
        length = float(np.linalg.norm(ends[1] - ends[0]))
        cylinders.append(cylinder(_axis_pose(ends[0], ends[1]), radius, length, rgba))
    return entity(f"obstacle/{name}", WORLD_FRAME, spheres=spheres, cylinders=cylinders)
