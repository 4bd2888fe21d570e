"""Robot models: URDF parsing and symbolic CasADi kinematics and dynamics.

``from analyzer.model import RobotModel, Visual``; build with ``RobotModel.from_urdf(path)``
(fixed base) or ``RobotModel.from_urdf(path, floating=True)`` (the root link a free flyer,
as Pinocchio's ``JointModelFreeFlyer``; SE(3) integration in :mod:`analyzer.model.lie`).
"""

from analyzer.model.robot_model import GRAVITY, RobotModel
from analyzer.model.visual import Visual

__all__ = ["GRAVITY", "RobotModel", "Visual"]
