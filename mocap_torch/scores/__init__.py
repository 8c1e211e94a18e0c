"""The paper's scores P (pixels), C (chamfer), O (orientation) and their softmax fusion."""

from .functional import (
    gather_nearest,
    lattice_scores,
    sample_scores,
    chamfer_score,
    chamfer_score_dense,
    fuse,
    lookup,
    orientation_score,
    pixel_score,
    pixel_score_dense,
)
from .modules import SCORE_NAMES, ChamferScore, FrameMaps, Likelihood, OrientationScore, PixelScore, parse_scores

__all__ = [
    "SCORE_NAMES", "ChamferScore", "FrameMaps", "Likelihood", "OrientationScore", "PixelScore", "parse_scores",
    "gather_nearest", "lattice_scores", "sample_scores", "chamfer_score", "chamfer_score_dense", "fuse", "lookup", "orientation_score", "pixel_score", "pixel_score_dense",
]  # fmt: skip
