"""The factored particle filter: log weights, resampling schemes, static and adaptive diffusion."""

from .diffusion import DIFFUSIONS, AdaptiveDiffusion, StaticDiffusion, lattice, make_diffusion
from .factored import FactoredFilter, FrameResult, floor_bounds, initialise_pose
from .resampling import RESAMPLERS, Weights, register_resampler, resample

__all__ = [
    "DIFFUSIONS", "AdaptiveDiffusion", "StaticDiffusion", "lattice", "make_diffusion",
    "FactoredFilter", "FrameResult", "floor_bounds", "initialise_pose",
    "RESAMPLERS", "Weights", "register_resampler", "resample",
]  # fmt: skip
