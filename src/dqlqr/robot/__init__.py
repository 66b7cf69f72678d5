"""Robots: the Pinocchio model and tool frame (:mod:`.model`), the pose and pose Jacobian of the
paper (:mod:`.kinematics`)."""

from dqlqr.robot.kinematics import JK, Robot
from dqlqr.robot.model import (
    BUILTINS,
    BuiltinRobot,
    builtin_names,
    describe_urdf,
    load_robot,
    robot_from_spec,
    urdf_dir,
)

__all__ = [
    "BUILTINS",
    "JK",
    "BuiltinRobot",
    "Robot",
    "builtin_names",
    "describe_urdf",
    "load_robot",
    "robot_from_spec",
    "urdf_dir",
]
