"""The paper's scores P (pixels), C (chamfer), O (orientation), the 2D keypoint score K, the floor term F, their one kernel and their softmax fusion."""

from .functional import chamfer_score, floor_score, fuse, gather_nearest, keypoint_score, lookup, orientation_score, pixel_score
from .kernel import LOOKUPS, Capsules, Overlap, dense_overlap, lattice_overlap
from .likelihood import PATHS, SCORE_NAMES, FrameMaps, FrameStack, Likelihood, LikelihoodSettings, Temperatures, allow_recompiles, parse_scores
from .modules import ChamferScore, KeypointScore, OrientationScore, PixelScore

__all__ = [
    "SCORE_NAMES", "PATHS", "LOOKUPS", "FrameMaps", "FrameStack", "Likelihood", "LikelihoodSettings", "Temperatures", "parse_scores",
    "allow_recompiles", "PixelScore", "ChamferScore", "OrientationScore", "Capsules", "Overlap", "lattice_overlap",
    "dense_overlap", "gather_nearest", "lookup", "pixel_score", "chamfer_score", "orientation_score", "fuse",
    "KeypointScore", "keypoint_score", "floor_score",
]  # fmt: skip
