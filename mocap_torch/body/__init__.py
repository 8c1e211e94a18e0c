"""Body models: URDF kinematics (pytorch-kinematics), tapered-capsule parts, limits, factor tree."""

from .model import BODY_MODELS, JOINT_NAMES, SEGMENT_JOINTS, BodyModel, Factor, Kinematics, load_body
from .shape import head_top, read_shape, write_shape

__all__ = ["BODY_MODELS", "JOINT_NAMES", "SEGMENT_JOINTS", "BodyModel", "Factor", "Kinematics", "load_body", "read_shape", "write_shape", "head_top"]
