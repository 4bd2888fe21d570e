"""URDF reader: XML to frozen dataclasses, with every check that gives a useful error.

Only what the analyzer uses is read: links (inertial, visuals), joints (type, parent,
child, origin, axis, limit) and top-level materials. ``<collision>``, ``<dynamics>``,
``<safety_controller>``, ``<calibration>``, ``<transmission>`` and ``<gazebo>`` are ignored.

Decisions (taken to behave like Pinocchio, whose URDF parser is urdfdom):

* A revolute or prismatic joint must have a ``<limit>`` with ``effort`` and ``velocity``
  (urdfdom refuses the file otherwise); a missing ``lower``/``upper`` is 0 (urdfdom's
  default). A continuous joint needs no limit: its position limits are always -inf/+inf
  and, without ``<limit>``, its velocity and effort limits are +inf (Pinocchio's values).
* ``<mimic>`` is refused (urdfdom would read the joint as an independent coordinate, which
  silently changes the model): a :class:`~analyzer.errors.ModelError` names the joint.
* ``floating`` and ``planar`` joints are refused: the model is a tree whose root link is
  welded to the world or free (``RobotModel.from_urdf(path, floating=True)``), never a
  floating joint inside the tree.
* A zero ``axis`` is refused (urdfdom keeps it and the joint does nothing); any other axis
  is normalised. Non-finite numbers in an ``origin`` or ``axis`` are refused.
* Visual materials are cosmetic: an unknown material name gives the default colour.
* A mesh ``scale`` may have negative components (a mirrored mesh, e.g. Talos's
  ``(1, -1, 1)``: the mesh's business, as for urdfdom); box, cylinder and sphere sizes must
  be >= 0. Mesh file names are kept as written (``package://...`` is resolved by the
  viewer, see ``analyzer.log.foxglove.resolve_mesh``).

Size: one format's reader; most lines are the checks of each element with the error
message that names the file, the element and what was expected.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analyzer.errors import ModelError
from analyzer.model.spatial import homogeneous, rpy_matrix
from analyzer.model.visual import DEFAULT_RGBA, Visual

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
"""URDF joint types the model supports."""


@dataclass(frozen=True)
class UrdfInertial:
    """Mass properties of a link, in the link frame.

    Attributes:
        mass: kg.
        com: (3,) centre of mass in the link frame, m.
        inertia: (3, 3) rotational inertia about the centre of mass, in the axes of the
            link frame (the ``<inertial><origin rpy>`` rotation already applied), kg m^2.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class UrdfLink:
    """A ``<link>``: its name, mass properties (None when absent) and visuals."""

    name: str
    inertial: UrdfInertial | None
    visuals: tuple[Visual, ...]


@dataclass(frozen=True)
class UrdfJoint:
    """A ``<joint>``.

    Attributes:
        name: joint name.
        type: one of :data:`JOINT_TYPES`.
        parent, child: link names.
        origin: (4, 4) placement of the joint frame (= child link frame at q = 0) in the
            parent link frame.
        axis: (3,) unit axis in the joint frame (unused for fixed joints).
        lower, upper: position limits (rad or m); -inf/+inf for continuous joints.
        velocity: velocity limit (rad/s or m/s).
        effort: effort limit (N m or N).
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float
    effort: float


@dataclass(frozen=True)
class UrdfRobot:
    """A parsed, checked URDF: a tree of links joined by joints, with a single root.

    Attributes:
        name: the ``<robot name>``.
        path: the URDF file.
        links: links in file order.
        joints: joints in file order.
        root: name of the root link (the only link without a parent joint).
    """

    name: str
    path: Path
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]
    root: str

    def child_joints(self, link: str) -> tuple[UrdfJoint, ...]:
        """Joints whose parent is ``link``, sorted by joint name.

        Sorted by name because urdfdom keeps joints in a ``std::map`` keyed by name, so
        Pinocchio visits the children of a link in that order (verified against
        ``pin.buildModelFromUrdf`` in tests/test_model.py).
        """
        return tuple(sorted((j for j in self.joints if j.parent == link), key=lambda j: j.name))

    def link(self, name: str) -> UrdfLink:
        """The link called ``name``."""
        return next(link for link in self.links if link.name == name)


def parse_urdf(path: str | Path) -> UrdfRobot:
    """Read and check a URDF file.

    Args:
        path: the URDF file.

    Returns:
        The parsed robot.

    Raises:
        ModelError: the file is missing, is not well-formed XML, or describes something
            other than a fixed-base kinematic tree of supported joints (see the module
            docstring); the message names the file, the element and what was expected.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(path, "file", "an existing URDF file")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ModelError(path, "file", f"a readable URDF file ({err.strerror})") from None
    _refuse_entity_declarations(path, data)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as err:
        raise ModelError(path, "XML", f"well-formed XML ({err})") from err
    ctx = _Context(path)
    if root.tag != "robot":
        raise ModelError(path, f"root element <{root.tag}>", "a <robot> element")
    name = ctx.attr(root, "name", "<robot>")
    materials = {
        m.get("name"): ctx.rgba(m, f"<material {m.get('name')!r}>")
        for m in root.findall("material")
        if m.find("color") is not None
    }
    links = tuple(ctx.link(e, materials) for e in root.findall("link"))
    joints = tuple(ctx.joint(e) for e in root.findall("joint"))
    _check_unique(path, "link", [link.name for link in links])
    _check_unique(path, "joint", [j.name for j in joints])
    tree_root = _check_tree(path, [link.name for link in links], joints)
    return UrdfRobot(name=name, path=path, links=links, joints=joints, root=tree_root)


class _EntityDeclaredError(Exception):
    """Raised from the expat handler on the first ``<!ENTITY>`` declaration."""


def _refuse_entity_declarations(path: Path, data: bytes) -> None:
    """Refuse any ``<!ENTITY>`` declaration, before anything is expanded.

    Entities are what an XML bomb ("billion laughs": ten entities of ten references each
    expand a 1 kB file to 1 GB) and external-entity tricks are made of; no URDF needs them.
    The declaration is seen by expat before any reference to it is expanded, so a bomb is
    refused in microseconds, whatever the expat version's own amplification limits.
    Malformed XML is left to the parse that follows (it reports the error).
    """
    parser = xml.parsers.expat.ParserCreate()

    def entity_declared(name: str, *_: object) -> None:
        raise _EntityDeclaredError(name)

    parser.EntityDeclHandler = entity_declared
    try:
        parser.Parse(data, True)
    except _EntityDeclaredError as decl:
        raise ModelError(
            path,
            f"<!ENTITY {decl.args[0]}>",
            "a URDF without entity declarations (XML entity expansion is refused: "
            "it can blow a small file up to gigabytes)",
        ) from None
    except xml.parsers.expat.ExpatError:
        return


def _check_unique(path: Path, kind: str, names: list[str]) -> None:
    """Refuse two elements of one kind with the same name."""
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ModelError(path, f"{kind} {name!r}", f"a unique {kind} name")
        seen.add(name)


def _check_tree(path: Path, links: list[str], joints: tuple[UrdfJoint, ...]) -> str:
    """Check that links and joints form one tree; return its root link."""
    if not links:
        raise ModelError(path, "<robot>", "at least one <link>")
    known = set(links)
    parent_joint: dict[str, UrdfJoint] = {}
    for j in joints:
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in known:
                raise ModelError(
                    path, f"joint {j.name!r} <{role} link>", f"a link of the robot, got {link!r}"
                )
        if j.child in parent_joint:
            other = parent_joint[j.child].name
            raise ModelError(
                path,
                f"link {j.child!r}",
                f"at most one parent joint, got joints {other!r} and {j.name!r}",
            )
        parent_joint[j.child] = j
    roots = [link for link in links if link not in parent_joint]
    if len(roots) > 1:
        raise ModelError(path, "links " + ", ".join(map(repr, roots)), "a single root link")
    reached = _descendants(roots[0], joints) if roots else set()
    lost = [link for link in links if link not in reached]
    if lost:
        cycle = _cycle_through(lost[0], parent_joint)
        why = "no link is without a parent, so there is no root link and " if not roots else ""
        raise ModelError(
            path,
            "joints " + ", ".join(map(repr, cycle)),
            f"a tree ({why}these joints form a cycle)",
        )
    return roots[0]


def _descendants(root: str, joints: tuple[UrdfJoint, ...]) -> set[str]:
    """Links reachable from ``root`` through joints (including ``root``)."""
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, todo = {root}, [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in reached:
                reached.add(child)
                todo.append(child)
    return reached


def _cycle_through(link: str, parent_joint: dict[str, UrdfJoint]) -> list[str]:
    """Names of the joints of the cycle met by walking up the parents from ``link``."""
    order: list[str] = []
    while link not in order:
        order.append(link)
        link = parent_joint[link].parent
    return [parent_joint[name].name for name in order[order.index(link) :]]


@dataclass(frozen=True)
class _Context:
    """Element readers that know the file they report errors against."""

    path: Path

    def error(self, where: str, expected: str) -> ModelError:
        return ModelError(self.path, where, expected)

    def attr(self, elem: ET.Element, name: str, where: str) -> str:
        """A required attribute."""
        value = elem.get(name)
        if value is None or not value.strip():
            raise self.error(f"{where} {name}", f"a non-empty '{name}' attribute")
        return value

    def child(self, elem: ET.Element, tag: str, where: str) -> ET.Element:
        """A required child element."""
        found = elem.find(tag)
        if found is None:
            raise self.error(where, f"a <{tag}> element")
        return found

    def numbers(self, text: str | None, count: int, where: str, default: tuple) -> np.ndarray:
        """``count`` finite numbers separated by spaces (``default`` when absent)."""
        if text is None:
            return np.array(default, dtype=float)
        try:
            values = [float(x) for x in text.split()]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise self.error(where, f"{count} finite numbers separated by spaces, got {text!r}")
        return np.array(values)

    def number(
        self,
        elem: ET.Element,
        name: str,
        where: str,
        default: float | None,
        *,
        finite: bool = False,
        nonnegative: bool = False,
    ) -> float:
        """A float attribute (required when ``default`` is None); NaN is refused.

        ``finite`` refuses +-inf too, ``nonnegative`` values < 0.
        """
        text = elem.get(name)
        if text is None:
            if default is None:
                raise self.error(f"{where} {name}", f"the '{name}' attribute (a number)")
            return default
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if math.isnan(value) or (finite and not math.isfinite(value)):
            kind = "a finite number" if finite else "a number"
            raise self.error(f"{where} {name}", f"{kind}, got {text!r}")
        if nonnegative and value < 0.0:
            raise self.error(f"{where} {name}", f"a number >= 0, got {text!r}")
        return value

    def origin(self, elem: ET.Element, where: str) -> np.ndarray:
        """The 4x4 placement of an optional ``<origin xyz rpy>`` child (identity if absent)."""
        o = elem.find("origin")
        if o is None:
            return np.eye(4)
        xyz = self.numbers(o.get("xyz"), 3, f"{where} <origin xyz>", (0.0, 0.0, 0.0))
        rpy = self.numbers(o.get("rpy"), 3, f"{where} <origin rpy>", (0.0, 0.0, 0.0))
        return homogeneous(rpy_matrix(rpy), xyz)

    def rgba(self, material: ET.Element, where: str) -> tuple[float, float, float, float]:
        """The ``<color rgba>`` of a material element."""
        color = self.child(material, "color", where)
        r, g, b, a = self.numbers(color.get("rgba"), 4, f"{where} <color rgba>", DEFAULT_RGBA)
        return (float(r), float(g), float(b), float(a))

    def link(self, elem: ET.Element, materials: dict) -> UrdfLink:
        name = self.attr(elem, "name", "<link>")
        where = f"link {name!r}"
        inertial = elem.find("inertial")
        return UrdfLink(
            name=name,
            inertial=None if inertial is None else self.inertial(inertial, where),
            visuals=tuple(
                self.visual(v, name, f"{where} <visual> {i}", materials)
                for i, v in enumerate(elem.findall("visual"))
            ),
        )

    def inertial(self, elem: ET.Element, where: str) -> UrdfInertial:
        where = f"{where} <inertial>"
        T = self.origin(elem, where)
        mass = self.number(
            self.child(elem, "mass", where), "value", f"{where} <mass>", None, finite=True
        )
        if mass < 0.0:
            raise self.error(f"{where} <mass> value", f"a mass >= 0 kg, got {mass}")
        i = self.child(elem, "inertia", where)
        ixx, ixy, ixz, iyy, iyz, izz = (
            self.number(i, key, f"{where} <inertia>", None, finite=True)
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        )
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        R = T[:3, :3]
        return UrdfInertial(mass=mass, com=T[:3, 3].copy(), inertia=R @ inertia @ R.T)

    def visual(self, elem: ET.Element, link: str, where: str, materials: dict) -> Visual:
        origin = self.origin(elem, where)
        geometry = self.child(elem, "geometry", where)
        shapes = list(geometry)
        if len(shapes) != 1 or shapes[0].tag not in ("box", "cylinder", "sphere", "mesh"):
            got = ", ".join(f"<{s.tag}>" for s in shapes) or "nothing"
            raise self.error(
                f"{where} <geometry>",
                f"exactly one of <box>, <cylinder>, <sphere>, <mesh>, got {got}",
            )
        shape = shapes[0]
        at = f"{where} <{shape.tag}>"
        mesh = None
        # sizes in m: finite and >= 0, or the scene is unusable; mesh scale factors: finite
        # (negative mirrors the mesh)
        if shape.tag == "box":
            size = self.numbers(shape.get("size"), 3, f"{at} size", (0.0, 0.0, 0.0))
        elif shape.tag == "cylinder":
            size = tuple(
                self.number(shape, key, at, None, finite=True, nonnegative=True)
                for key in ("radius", "length")
            )
        elif shape.tag == "sphere":
            size = (self.number(shape, "radius", at, None, finite=True, nonnegative=True),)
        else:
            mesh = self.attr(shape, "filename", at)
            size = self.numbers(shape.get("scale"), 3, f"{at} scale", (1.0, 1.0, 1.0))
        if shape.tag != "mesh" and min(size) < 0.0:
            raise self.error(f"{at}", f"sizes >= 0, got {tuple(float(x) for x in size)}")
        material = elem.find("material")
        rgba = DEFAULT_RGBA
        if material is not None:
            if material.find("color") is not None:
                rgba = self.rgba(material, f"{where} <material>")
            else:
                rgba = materials.get(material.get("name"), DEFAULT_RGBA)
        return Visual(
            link=link,
            origin=origin,
            geometry=shape.tag,
            size=tuple(float(s) for s in size),
            mesh=mesh,
            rgba=rgba,
        )

    def joint(self, elem: ET.Element) -> UrdfJoint:
        name = self.attr(elem, "name", "<joint>")
        where = f"joint {name!r}"
        kind = self.attr(elem, "type", where)
        if kind not in JOINT_TYPES:
            raise self.error(
                f"{where} type",
                f"one of {', '.join(JOINT_TYPES)} (a fixed-base kinematic tree), got {kind!r}",
            )
        if elem.find("mimic") is not None:
            raise self.error(
                f"{where} <mimic>",
                "no mimic joint (not supported: every moving joint is an independent "
                "coordinate of q; remove <mimic> or model the coupling as a task)",
            )
        parent = self.attr(self.child(elem, "parent", where), "link", f"{where} <parent>")
        child = self.attr(self.child(elem, "child", where), "link", f"{where} <child>")
        axis_elem = elem.find("axis")
        axis_text = None if axis_elem is None else axis_elem.get("xyz")
        axis = self.numbers(axis_text, 3, f"{where} <axis xyz>", (1.0, 0.0, 0.0))
        scale = float(np.max(np.abs(axis)))  # divide first: the norm of 1e308s overflows
        axis = axis / scale if scale > 0.0 else axis
        norm = float(np.linalg.norm(axis))
        if kind != "fixed" and (scale < 1e-12 or norm == 0.0):
            raise self.error(f"{where} <axis xyz>", "a non-zero axis")
        lower, upper, velocity, effort = self.limits(elem, kind, where)
        return UrdfJoint(
            name=name,
            type=kind,
            parent=parent,
            child=child,
            origin=self.origin(elem, where),
            axis=axis / norm if norm > 0.0 else axis,
            lower=lower,
            upper=upper,
            velocity=velocity,
            effort=effort,
        )

    def limits(self, elem: ET.Element, kind: str, where: str) -> tuple[float, ...]:
        """``(lower, upper, velocity, effort)`` with the defaults of the module docstring."""
        limit = elem.find("limit")
        inf = math.inf
        if kind == "fixed":
            return (-inf, inf, inf, inf)
        if limit is None:
            if kind in ("revolute", "prismatic"):
                raise self.error(
                    f"{where} <limit>",
                    f"a <limit effort=.. velocity=..> element (required for a {kind} joint, "
                    "as in urdfdom/Pinocchio)",
                )
            return (-inf, inf, inf, inf)
        at = f"{where} <limit>"
        velocity = self.number(limit, "velocity", at, None, nonnegative=True)  # rad/s or m/s
        effort = self.number(limit, "effort", at, None, nonnegative=True)  # N m or N
        if kind == "continuous":
            return (-inf, inf, velocity, effort)
        lower = self.number(limit, "lower", at, 0.0)
        upper = self.number(limit, "upper", at, 0.0)
        if lower > upper:
            raise self.error(at, f"lower <= upper, got lower={lower} upper={upper}")
        return (lower, upper, velocity, effort)
