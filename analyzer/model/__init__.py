"""Robot models: URDF parsing and symbolic CasADi kinematics and dynamics.

``from analyzer.model import RobotModel, Visual``; build with ``RobotModel.from_urdf(path)``.
"""

from analyzer.model.robot_model import GRAVITY, RobotModel
from analyzer.model.visual import Visual

__all__ = ["GRAVITY", "RobotModel", "Visual"]
