"""Body models: URDF kinematics (pytorch-kinematics), tapered-capsule parts, limits, factor tree."""

from .model import BODY_MODELS, JOINT_NAMES, BodyModel, Factor, Kinematics, load_body

__all__ = ["BODY_MODELS", "JOINT_NAMES", "BodyModel", "Factor", "Kinematics", "load_body"]
