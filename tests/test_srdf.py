"""Reference postures from the SRDF against Pinocchio's loadReferenceConfigurations."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from analyzer.errors import ModelError
from analyzer.model.paths import EXAMPLE_ROBOT_DATA, resolve_robot
from analyzer.model.srdf import find_srdf, posture_configuration, reference_postures


@pytest.mark.parametrize("floating", [False, True])
@pytest.mark.parametrize("robot", ["solo12", "go2"])
def test_postures_equal_pinocchio(robot, floating):
    urdf = resolve_robot(EXAMPLE_ROBOT_DATA + robot)
    srdf = find_srdf(urdf)
    assert srdf is not None and srdf.suffix == ".srdf"
    if floating:
        model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    else:
        model = pin.buildModelFromUrdf(str(urdf))
    pin.loadReferenceConfigurations(model, str(srdf), False)
    joints = [model.names[i] for i in range(2 if floating else 1, model.njoints)]
    names = reference_postures(srdf)
    assert names
    for name in names:
        q = posture_configuration(urdf, name, joints, floating=floating)
        expected = model.referenceConfigurations[name]
        np.testing.assert_allclose(q, expected, atol=1e-15, err_msg=name)


def test_solo12_standing_is_the_documented_posture():
    urdf = resolve_robot(EXAMPLE_ROBOT_DATA + "solo12")
    joints = [f"{leg}_{j}" for leg in ("FL", "FR", "HL", "HR") for j in ("HAA", "HFE", "KFE")]
    q = posture_configuration(urdf, "standing", joints, floating=True)
    assert q[2] == pytest.approx(0.235) and q[6] == 1.0  # base height, identity quaternion
    np.testing.assert_allclose(q[7:10], [0.1, 0.8, -1.6])


def test_unknown_posture_names_the_ones_there(tmp_path):
    urdf = resolve_robot(EXAMPLE_ROBOT_DATA + "solo12")
    with pytest.raises(ModelError, match=r"standing.*not 'sitting_upside_down'"):
        posture_configuration(urdf, "sitting_upside_down", [], floating=True)
    lone = tmp_path / "r.urdf"
    lone.write_text("<robot name='r'/>")
    with pytest.raises(ModelError, match="SRDF"):
        posture_configuration(lone, "standing", [], floating=False)


def test_example_robot_data_short_names_and_paths():
    short = resolve_robot(EXAMPLE_ROBOT_DATA + "solo12")
    assert short == resolve_robot(EXAMPLE_ROBOT_DATA + "solo_description/robots/solo12.urdf")
    assert short.name == "solo12.urdf" and short.is_file()
    with pytest.raises(ModelError, match="solo12"):
        resolve_robot(EXAMPLE_ROBOT_DATA + "no_such_robot")
