"""Fuzzing the URDF reader (hypothesis): a valid RobotModel or a ModelError, nothing else.

Random structural mutations (elements deleted, duplicated, moved or renamed, attributes
set to random or extreme values) and random byte mutations of the shipped URDFs go
through :meth:`RobotModel.from_urdf`; XML entity-expansion bombs are refused fast.
"""

from __future__ import annotations

import copy
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer.errors import ModelError
from analyzer.model import RobotModel
from analyzer.model.urdf import parse_urdf

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
SHIPPED = {p.name: p.read_bytes() for p in sorted(ROBOTS.glob("*.urdf"))}
FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
ATTRIBUTES = [
    "name",
    "type",
    "link",
    "xyz",
    "rpy",
    "value",
    "lower",
    "upper",
    "effort",
    "velocity",
    "ixx",
    "ixy",
    "iyy",
    "radius",
    "length",
    "size",
    "rgba",
    "filename",
]
TAGS = [
    "link",
    "joint",
    "parent",
    "child",
    "origin",
    "axis",
    "limit",
    "inertial",
    "mass",
    "inertia",
    "visual",
    "geometry",
    "box",
    "sphere",
    "cylinder",
    "mesh",
    "material",
    "mimic",
]
attribute_values = st.one_of(
    st.text(max_size=10),
    st.sampled_from(
        [
            "",
            " ",
            "nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "1e-320",
            "0",
            "-1",
            "0 0 0",
            "1 2",
            "1 2 3 4",
            "nan 0 0",
            "1e400 0 0",
            "0 0 1",
            "revolute",
            "continuous",
            "prismatic",
            "fixed",
            "floating",
            "base",
            "ee",
            "world",
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=5).map(lambda v: " ".join(map(str, v))),
)


EXTREMES = ["inf", "-inf", "nan", "-1", "-0.5", "0", "1e308", "-1e308", "1e-320", "1e300"]


def _numbers(text: str) -> bool:
    """True when ``text`` is one or more numbers separated by spaces."""
    try:
        return bool([float(x) for x in text.split()])
    except ValueError:
        return False


def classify(path: Path) -> str:
    """``valid`` for a usable model, ``error`` for a ModelError; anything else fails."""
    try:
        model = RobotModel.from_urdf(path)
    except ModelError as exc:
        assert exc.element and exc.expected in str(exc)
        return "error"
    assert model.nq == len(model.joint_names) == len(model.lower)
    assert model.link_names and set(model.frame_names) == set(model.link_names)
    assert np.all(model.lower <= model.upper) and not np.isnan(model.lower).any()
    assert np.all(model.velocity_limit >= 0) and np.all(model.effort_limit >= 0)
    for v in model.visuals:  # a scene Foxglove can draw
        assert np.all(np.isfinite(v.size)) and min(v.size) >= 0 and np.isfinite(v.origin).all()
    robot = parse_urdf(path)
    for link in robot.links:  # finite mass properties: dynamics without NaN
        if link.inertial is not None:
            assert np.isfinite(link.inertial.mass) and np.isfinite(link.inertial.inertia).all()
    for j in robot.joints:  # unit axes, finite placements
        assert j.type == "fixed" or abs(np.linalg.norm(j.axis) - 1.0) < 1e-12
        assert np.isfinite(j.origin).all()
    return "valid"


def run_fuzz(name: str, make: st.SearchStrategy[bytes]) -> Counter[str]:
    """Write examples of ``make`` to a file, read it; count and print the outcomes."""
    folder = Path(tempfile.mkdtemp(prefix="urdf_fuzz_"))
    tried: Counter[str] = Counter()

    @FUZZ
    @given(make)
    def check(data: bytes) -> None:
        path = folder / "robot.urdf"
        path.write_bytes(data)
        tried[classify(path)] += 1

    check()
    print(f"{name}: {sum(tried.values())} examples, {dict(tried)}")
    assert sum(tried.values()) >= 50 and tried["error"] > 0
    return tried


@st.composite
def structural_mutation(draw: st.DrawFn) -> bytes:
    """A shipped URDF with 1-3 random element or attribute edits."""
    root = ET.fromstring(SHIPPED[draw(st.sampled_from(sorted(SHIPPED)), label="robot")])
    for _ in range(draw(st.integers(1, 3), label="edits")):
        parents = {child: parent for parent in root.iter() for child in parent}
        tag = draw(st.sampled_from(sorted({e.tag for e in root.iter()})), label="tag")
        elem = draw(st.sampled_from([e for e in root.iter() if e.tag == tag]), label="element")
        numeric = sorted(k for k, v in elem.attrib.items() if _numbers(v))
        if numeric and draw(st.booleans(), label="extreme"):  # one number made extreme
            key = draw(st.sampled_from(numeric), label="attribute")
            values = elem.get(key).split()
            values[draw(st.integers(0, len(values) - 1))] = draw(st.sampled_from(EXTREMES))
            elem.set(key, " ".join(values))
            continue
        action = draw(
            st.sampled_from(
                ["set", "drop attribute", "delete", "duplicate", "move", "rename", "add child"]
            ),
            label="action",
        )
        parent = parents.get(elem)
        if action == "set":
            own = sorted(elem.attrib) or ATTRIBUTES  # mostly an attribute the element has
            key = draw(st.sampled_from(own) | st.sampled_from(own) | st.sampled_from(ATTRIBUTES))
            elem.set(key, draw(attribute_values))
        elif action == "drop attribute" and elem.attrib:
            del elem.attrib[draw(st.sampled_from(sorted(elem.attrib)))]
        elif action == "delete" and parent is not None:
            parent.remove(elem)
        elif action == "duplicate" and parent is not None:
            parent.append(copy.deepcopy(elem))  # no re-parse: an edit may make it ill-formed
        elif action == "move" and parent is not None:
            target = draw(st.sampled_from([e for e in root.iter() if e is not elem]))
            if elem not in target.iter():  # no cycle: target not inside elem
                parent.remove(elem)
                target.append(elem)
        elif action == "rename":
            elem.tag = draw(st.sampled_from(TAGS))
        elif action == "add child":
            child = ET.SubElement(elem, draw(st.sampled_from(TAGS)))
            child.set(draw(st.sampled_from(ATTRIBUTES)), draw(attribute_values))
    return ET.tostring(root)


@st.composite
def byte_mutation(draw: st.DrawFn) -> bytes:
    """A shipped URDF with 1-3 random byte edits (delete, insert, duplicate)."""
    data = SHIPPED[draw(st.sampled_from(sorted(SHIPPED)), label="robot")]
    for _ in range(draw(st.integers(1, 3), label="edits")):
        i = draw(st.integers(0, len(data)), label="at")
        j = draw(st.integers(i, min(len(data), i + 60)), label="to")
        piece = draw(
            st.binary(max_size=6)
            | st.sampled_from([b"<", b">", b'"', b"/>", b"&amp;", b"&x;", b"<link/>", b"-"])
        )
        action = draw(st.sampled_from(["delete", "insert", "duplicate"]), label="action")
        if action == "delete":
            data = data[:i] + data[j:]
        elif action == "insert":
            data = data[:i] + piece + data[i:]
        else:
            data = data[:j] + data[i:j] + data[j:]
    return data


def test_structural_mutations_of_shipped_urdfs():
    tried = run_fuzz("urdf structural mutation", structural_mutation())
    assert tried["valid"] > 0


def test_byte_mutations_of_shipped_urdfs():
    tried = run_fuzz("urdf byte mutation", byte_mutation())
    assert tried["valid"] > 0


def bomb(levels: int, fanout: int = 10) -> bytes:
    """A 'billion laughs' URDF: the robot name expands to fanout**levels copies of 'lol'."""
    decls = ['<!ENTITY lol0 "lol">'] + [
        f'<!ENTITY lol{i} "{f"&lol{i - 1};" * fanout}">' for i in range(1, levels + 1)
    ]
    return (
        '<?xml version="1.0"?>\n<!DOCTYPE robot [\n' + "\n".join(decls) + "\n]>\n"
        f'<robot name="&lol{levels};"><link name="base"/></robot>\n'
    ).encode()


@pytest.mark.parametrize("levels", [3, 9])
def test_entity_expansion_bomb_is_refused_fast(tmp_path, levels):
    path = tmp_path / "bomb.urdf"
    path.write_bytes(bomb(levels))
    t0 = time.perf_counter()
    with pytest.raises(ModelError) as info:
        RobotModel.from_urdf(path)
    elapsed = time.perf_counter() - t0
    assert elapsed < 0.5, f"refused after {elapsed:.2f} s"
    message = str(info.value)
    assert str(path) in message and "<!ENTITY lol0>" in message
    assert "entity expansion is refused" in message


def test_a_plain_urdf_with_a_doctype_still_loads(tmp_path):
    text = SHIPPED["planar3.urdf"].decode()
    head, sep, body = text.partition("<robot")
    path = tmp_path / "planar3.urdf"
    path.write_text(f"{head}<!DOCTYPE robot>\n{sep}{body}")
    model = RobotModel.from_urdf(path)
    reference = RobotModel.from_urdf(ROBOTS / "planar3.urdf")
    assert model.joint_names == reference.joint_names
    np.testing.assert_array_equal(model.lower, reference.lower)


@pytest.mark.parametrize(
    ("old", "new", "element"),
    [  # reader bugs found by the fuzzing: each was accepted as a valid model before
        ('<mass value="1.0"/>', '<mass value="inf"/>', "<mass> value"),  # NaN mass matrix
        ('ixx="0.0002"', 'ixx="inf"', "<inertia> ixx"),
        ('radius="0.06"', 'radius="inf"', "<cylinder> radius"),  # unusable scene
        ('radius="0.06"', 'radius="-1"', "<cylinder> radius"),
        ('velocity="5"', 'velocity="-1"', "<limit> velocity"),
        ('effort="50"', 'effort="-inf"', "<limit> effort"),
        ('<axis xyz="0 0 1"/>', '<axis xyz="1e308 1e308 0"/>', None),  # norm overflowed: axis 0
    ],
)
def test_reader_bugs_found_by_fuzzing(tmp_path, old, new, element):
    text = SHIPPED["planar3.urdf"].decode()
    assert old in text
    path = tmp_path / "robot.urdf"
    path.write_text(text.replace(old, new, 1))
    if element is None:  # a huge but finite axis is read as its direction
        assert classify(path) == "valid"
        axis = parse_urdf(path).joints[0].axis
        np.testing.assert_allclose(axis, [2**-0.5, 2**-0.5, 0.0])
        return
    with pytest.raises(ModelError) as info:
        RobotModel.from_urdf(path)
    assert element in info.value.element and str(path) in str(info.value)
