"""The run setup's compiled helpers against independent references (Pinocchio)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from analyzer.case import load_case
from analyzer.codegen import CompiledEvaluator
from analyzer.errors import AnalyzerError
from analyzer.simulation import prepare

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["planar_insertion_idv", "joint_limit_hqp"])
def test_link_poses_match_pinocchio(name):
    """The poses of /tf (every link) are Pinocchio's placements (they were scrambled when
    the poses' structural zeros were dropped by the buffer API)."""
    setup = prepare(load_case(ROOT / "cases" / f"{name}.toml"), codegen=False)
    model = pin.buildModelFromUrdf(str(setup.case.robot))
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = setup.model.lower + rng.uniform(0.1, 0.9, model.nq) * (
            setup.model.upper - setup.model.lower
        )
        pin.framesForwardKinematics(model, data, q)
        poses = setup.link_poses(q)
        assert poses
        for link, pose in poses.items():
            expected = data.oMf[model.getFrameId(link)].homogeneous
            np.testing.assert_allclose(pose, expected, atol=1e-12, err_msg=link)


def test_compiled_evaluator_refuses_sparse_outputs():
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("f", [x], [ca.diag(x)], ["x"], ["d"])
    with pytest.raises(AnalyzerError, match=r"f: output 'd' must be dense"):
        CompiledEvaluator(sparse)
    dense = CompiledEvaluator(ca.Function("g", [x], [ca.densify(ca.diag(x))], ["x"], ["d"]))
    np.testing.assert_array_equal(dense(np.array([2.0, 3.0]))[0], np.diag([2.0, 3.0]))
