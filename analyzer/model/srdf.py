"""Reference postures of a robot from its SRDF (``<group_state>``: ``standing``, ...).

The SRDF of a URDF is looked up next to it (same stem, ``.srdf``), then in the ``srdf``
folder of its package (``<package>/srdf/<stem>.srdf``, or the only ``.srdf`` there), the
layout of ``example-robot-data``. A posture gives values to named joints; the floating base
is the joint ``root_joint`` with 7 values ``x y z qx qy qz qw``. Joints a posture does not
name keep 0 (as Pinocchio's ``loadReferenceConfigurations`` leaves the neutral value).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from analyzer.errors import ModelError

ROOT_JOINT = "root_joint"
"""The SRDF name of the floating base's joint (7 values: position, quaternion xyzw)."""


def find_srdf(urdf: Path) -> Path | None:
    """The SRDF of ``urdf``, or None (module docstring)."""
    urdf = Path(urdf)
    beside = urdf.with_suffix(".srdf")
    if beside.is_file():
        return beside
    for package in urdf.parents:
        folder = package / "srdf"
        if folder.is_dir():
            named = folder / f"{urdf.stem}.srdf"
            if named.is_file():
                return named
            found = sorted(folder.glob("*.srdf"))
            return found[0] if len(found) == 1 else None
    return None


def reference_postures(srdf: Path) -> dict[str, dict[str, tuple[float, ...]]]:
    """Every ``<group_state>`` of ``srdf``: posture name -> joint name -> values.

    Raises:
        ModelError: the file is not XML, or a joint value is not a list of numbers.
    """
    try:
        root = ET.parse(srdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelError(srdf, "srdf", f"a readable SRDF ({exc})") from None
    out: dict[str, dict[str, tuple[float, ...]]] = {}
    for state in root.iter("group_state"):
        joints = out.setdefault(str(state.get("name")), {})
        for joint in state.iter("joint"):
            text = joint.get("value", "")
            try:
                joints[str(joint.get("name"))] = tuple(float(x) for x in text.split())
            except ValueError:
                raise ModelError(
                    srdf,
                    f"group_state {state.get('name')!r} joint {joint.get('name')!r} value",
                    "numbers",
                ) from None
    return out


def posture_configuration(
    urdf: Path, name: str, joint_names: Sequence[str], *, floating: bool
) -> np.ndarray:
    """The configuration q of posture ``name`` of the SRDF of ``urdf``: the base pose (7
    values, when ``floating``) then the joints in the order of ``joint_names``.

    Raises:
        ModelError: no SRDF, no such posture (the message lists the ones there), or a
            joint value of the wrong length.
    """
    srdf = find_srdf(urdf)
    if srdf is None:
        raise ModelError(urdf, "srdf", "an SRDF next to the URDF or in its package's srdf/")
    postures = reference_postures(srdf)
    if name not in postures:
        raise ModelError(
            srdf, "group_state", f"one of the postures {sorted(postures)}, not {name!r}"
        )
    values: Mapping[str, tuple[float, ...]] = postures[name]
    base = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    if floating and ROOT_JOINT in values:
        if len(values[ROOT_JOINT]) != 7:
            raise ModelError(srdf, f"group_state {name!r} joint {ROOT_JOINT!r}", "7 values")
        base = np.array(values[ROOT_JOINT], dtype=float)
    joints = np.zeros(len(joint_names))
    for i, joint in enumerate(joint_names):
        if joint in values:
            if len(values[joint]) != 1:
                raise ModelError(srdf, f"group_state {name!r} joint {joint!r}", "one value")
            joints[i] = values[joint][0]
    return np.concatenate([base, joints]) if floating else joints
