"""The robot: a URDF loaded into Pinocchio, with its actuators (armature, friction, D)."""

from robot.actuators import Actuators, load_actuators
from robot.example_robots import example_robot_urdf
from robot.model import RobotModel, load_robot

__all__ = ["Actuators", "RobotModel", "example_robot_urdf", "load_actuators", "load_robot"]
