"""Plants: the robot as batched, differentiable forward kinematics plus how commands are executed."""
from .base import Plant
from .planar import PlanarArm, planar_home, planar_urdf
from .urdf import UrdfError, UrdfPlant

__all__ = ["Plant", "PlanarArm", "planar_home", "planar_urdf", "UrdfPlant", "UrdfError"]
