"""Batched robot kinematics on pytorch-kinematics: link poses, collision points on the link
surfaces or spheres covering the links and their Jacobian (grouped by link for field
constraints: :class:`RobotPoints`), posed collision meshes, self-collision checks, and generated
motions for the articulated human model.

Importing this package loads neither lightning nor the optional robot-model wheels; only
:func:`load_robot` of a named model needs them.
"""

from redsdf.kinematics.human_motion import HUMAN_MOTIONS, human_motion
from redsdf.kinematics.robot import LIMIT_TOLERANCE, Robot, load_robot
from redsdf.kinematics.robot_points import RobotPoints
from redsdf.kinematics.urdf_assets import MODELS

__all__ = ["HUMAN_MOTIONS", "LIMIT_TOLERANCE", "MODELS", "Robot", "RobotPoints", "human_motion", "load_robot"]
