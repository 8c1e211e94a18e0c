"""Soft and hard rasterisation of the body's capsules, and sample points for fast scoring."""

from .raster import (
    ProjectedParts,
    SamplePoints,
    hard_silhouette,
    pixel_grid,
    project_parts,
    sample_points,
    signed_distance,
    soft_outline,
    soft_silhouette,
)

__all__ = [
    "ProjectedParts", "SamplePoints", "hard_silhouette", "pixel_grid", "project_parts", "sample_points",
    "signed_distance", "soft_outline", "soft_silhouette",
]  # fmt: skip
