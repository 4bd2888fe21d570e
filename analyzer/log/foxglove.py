"""Builders of Foxglove messages: time, poses, ``/tf`` transforms and the ``/scene``.

Every builder returns plain JSON-ready dicts shaped like the ``foxglove.*`` schemas of
:mod:`analyzer.log.schemas`, with every declared field present.

Visuals are duck-typed (this module never imports :mod:`analyzer.model`): any object with
``link``, ``origin`` (4x4 pose in the link frame, m), ``geometry`` (``box`` | ``cylinder``
| ``sphere`` | ``mesh``), ``size``, ``mesh`` and ``rgba`` works. ``size`` follows the URDF
attributes: box ``(x, y, z)`` edge lengths (m), cylinder ``(radius, length)`` (m), sphere
``(radius,)`` (m), mesh ``(sx, sy, sz)`` scale factors (empty = 1).
"""

from __future__ import annotations

import base64
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import unquote, urlparse

import numpy as np

from analyzer.errors import ModelError
from analyzer.log.schemas import PRIMITIVE_KINDS

WORLD_FRAME = "world"
DEFAULT_RGBA = (0.7, 0.7, 0.7, 1.0)
OBSTACLE_RGBA = (0.9, 0.1, 0.1, 0.4)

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


def time_msg(ns: int) -> dict[str, int]:
    """Foxglove ``time`` from integer nanoseconds (>= 0)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def xyz(v: Sequence[float]) -> dict[str, float]:
    """``{x, y, z}`` (a ``foxglove.Vector3`` or ``Point3``) from 3 numbers."""
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def color_msg(rgba: Sequence[float] | None) -> dict[str, float]:
    """``foxglove.Color`` from r, g, b, a in [0, 1] (None -> light grey)."""
    r, g, b, a = DEFAULT_RGBA if rgba is None else rgba
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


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


def pose_msg(T: np.ndarray) -> dict[str, dict[str, float]]:
    """``foxglove.Pose`` of a 4x4 homogeneous transform (translation in m)."""
    T = np.asarray(T, dtype=float)
    x, y, z, w = quaternion_from_matrix(T[:3, :3])
    return {
        "position": xyz(T[:3, 3]),
        "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
    }


def frame_transforms_msg(
    ns: int, poses: Mapping[str, np.ndarray], links: Iterable[str], parent: str = WORLD_FRAME
) -> dict[str, Any]:
    """``foxglove.FrameTransforms``: one transform ``parent -> link`` per link.

    A link named like ``parent`` is skipped (a transform of a frame to itself would make
    a cycle in Foxglove's transform tree).

    Raises:
        ModelError: a link has no pose in ``poses``.
    """
    stamp = time_msg(ns)
    children = [link for link in links if link != parent]
    missing = [link for link in children if link not in poses]
    if missing:
        raise ModelError(None, f"link '{missing[0]}'", "a world pose from link_poses(q)")
    if not children:
        return {"transforms": []}
    T = np.stack([np.asarray(poses[link], dtype=float) for link in children])
    quats = quaternions_from_matrices(T[:, :3, :3]).tolist()
    origins = T[:, :3, 3].tolist()
    transforms = [
        {
            "timestamp": stamp,
            "parent_frame_id": parent,
            "child_frame_id": link,
            "translation": {"x": p[0], "y": p[1], "z": p[2]},
            "rotation": {"x": r[0], "y": r[1], "z": r[2], "w": r[3]},
        }
        for link, p, r in zip(children, origins, quats, strict=True)
    ]
    return {"transforms": transforms}


def entity(entity_id: str, frame_id: str, **fields: Any) -> dict[str, Any]:
    """A complete ``foxglove.SceneEntity``: ``fields`` over the defaults.

    Defaults: timestamp 0, lifetime 0 (forever), ``frame_locked`` true, no metadata,
    every primitive array empty. ``metadata`` may be given as a mapping.
    """
    out: dict[str, Any] = {
        "timestamp": time_msg(0),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [],
        **{kind: [] for kind in PRIMITIVE_KINDS},
    }
    unknown = set(fields) - set(out)
    if unknown:
        raise ValueError(f"scene entity {entity_id!r}: unknown fields {sorted(unknown)}")
    out.update(fields)
    if isinstance(out["metadata"], Mapping):
        out["metadata"] = [{"key": str(k), "value": str(v)} for k, v in out["metadata"].items()]
    return out


def complete_entity(e: Mapping[str, Any]) -> dict[str, Any]:
    """A scene entity given as a (partial) mapping, completed by :func:`entity`.

    Raises:
        ValueError: ``id`` is missing.
    """
    if "id" not in e:
        raise ValueError(f"scene entity {dict(e)!r}: expected an 'id'")
    fields = {k: v for k, v in e.items() if k not in ("id", "frame_id")}
    return entity(str(e["id"]), str(e.get("frame_id", WORLD_FRAME)), **fields)


def _shape(pose: Mapping[str, Any], size: Sequence[float], rgba: Sequence[float] | None):
    return {"pose": dict(pose), "size": xyz(size), "color": color_msg(rgba)}


def cube(pose: Mapping[str, Any], size: Sequence[float], rgba=None) -> dict[str, Any]:
    """``foxglove.CubePrimitive`` with edge lengths ``size`` (m)."""
    return _shape(pose, size, rgba)


def sphere(pose: Mapping[str, Any], radius: float, rgba=None) -> dict[str, Any]:
    """``foxglove.SpherePrimitive`` of radius ``radius`` (m); Foxglove's size is a diameter."""
    return _shape(pose, (2.0 * radius,) * 3, rgba)


def cylinder(pose: Mapping[str, Any], radius: float, length: float, rgba=None) -> dict[str, Any]:
    """``foxglove.CylinderPrimitive`` along the pose's z axis (as URDF cylinders).

    Foxglove's ``size`` is (diameter, diameter, length) in m.
    """
    prim = _shape(pose, (2.0 * radius, 2.0 * radius, length), rgba)
    return {
        "pose": prim["pose"],
        "size": prim["size"],
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": prim["color"],
    }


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
    pose: Mapping[str, Any], url: str, scale=(1.0, 1.0, 1.0), rgba=None, data: bytes = b""
) -> dict[str, Any]:
    """``foxglove.ModelPrimitive`` of a mesh: its bytes embedded when given, else by URL.

    ``data`` is base64 in the JSON encoding of the ``bytes`` field; Foxglove uses it and
    ignores ``url`` when it is not empty. ``override_color`` is true only when a color is
    given (URDF material), so meshes keep their own colors otherwise.
    """
    suffix = Path(url.split("?")[0]).suffix.lower()
    return {
        "pose": dict(pose),
        "scale": xyz(scale),
        "color": color_msg(rgba),
        "override_color": rgba is not None,
        "url": url,
        "media_type": MESH_MEDIA_TYPES.get(suffix, ""),
        "data": base64.b64encode(data).decode() if data else "",
    }


def visual_primitive(v: VisualLike, base_dir: Path | None) -> tuple[str, dict[str, Any]]:
    """The primitive array name and the primitive of one URDF visual (in its link frame).

    Raises:
        ModelError: unknown geometry or a size of the wrong length.
    """
    pose = pose_msg(v.origin)
    size = tuple(float(s) for s in (v.size or ()))
    expected = {"box": 3, "cylinder": 2, "sphere": 1}
    if v.geometry in expected and len(size) != expected[v.geometry]:
        raise ModelError(
            None,
            f"visual of link '{v.link}'",
            f"{expected[v.geometry]} size numbers for a {v.geometry}, got {size}",
        )
    if v.geometry == "box":
        return "cubes", cube(pose, size, v.rgba)
    if v.geometry == "cylinder":
        return "cylinders", cylinder(pose, size[0], size[1], v.rgba)
    if v.geometry == "sphere":
        return "spheres", sphere(pose, size[0], v.rgba)
    if v.geometry == "mesh":
        if not v.mesh:
            raise ModelError(None, f"visual of link '{v.link}'", "a mesh file name")
        scale = size if len(size) == 3 else (1.0, 1.0, 1.0)
        local = resolve_mesh(v.mesh, base_dir)
        data = local.read_bytes() if local is not None else b""
        return "models", model(pose, mesh_url(v.mesh, base_dir), scale, v.rgba, data)
    raise ModelError(
        None, f"visual of link '{v.link}'", f"geometry box|cylinder|sphere|mesh, got {v.geometry!r}"
    )


def visual_entities(
    visuals: Iterable[VisualLike], link_names: Sequence[str], base_dir: Path | None = None
) -> list[dict[str, Any]]:
    """One frame-locked scene entity per link that has visuals (id ``visual/<link>``).

    Raises:
        ModelError: a visual's link is not in ``link_names``, or a visual is invalid.
    """
    by_link: dict[str, dict[str, Any]] = {}
    for v in visuals:
        if v.link not in link_names:
            raise ModelError(None, f"visual of link '{v.link}'", f"a link among {list(link_names)}")
        e = by_link.setdefault(
            v.link, entity(f"visual/{v.link}", v.link, metadata={"link": v.link})
        )
        kind, prim = visual_primitive(v, base_dir)
        e[kind].append(prim)
    return [by_link[n] for n in link_names if n in by_link]


def scene_update_msg(entities: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """``foxglove.SceneUpdate`` adding ``entities`` (no deletions)."""
    return {"deletions": [], "entities": [complete_entity(e) for e in entities]}


def _get(g: Any, key: str, default: Any = None) -> Any:
    if isinstance(g, Mapping):
        return g.get(key, default)
    return getattr(g, key, default)


def _axis_pose(p0: np.ndarray, p1: np.ndarray) -> dict[str, Any]:
    """Pose at the midpoint of p0-p1 whose z axis points from p0 to p1."""
    z = p1 - p0
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = 0.5 * (p0 + p1)
    return pose_msg(T)


def obstacle_entity(geometry: Any) -> dict[str, Any]:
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
        spheres.append(sphere(pose_msg(T), radius, rgba))
    cylinders = []
    if len(ends) == 2 and np.linalg.norm(ends[1] - ends[0]) > 0.0:
        length = float(np.linalg.norm(ends[1] - ends[0]))
        cylinders.append(cylinder(_axis_pose(ends[0], ends[1]), radius, length, rgba))
    return entity(f"obstacle/{name}", WORLD_FRAME, spheres=spheres, cylinders=cylinders)
