"""The factored particle filter: log weights, resampling schemes, static and adaptive diffusion."""

from .diffusion import DIFFUSIONS, AdaptiveDiffusion, StaticDiffusion, lattice, make_diffusion
from .factored import ESTIMATES, PREDICTIONS, ROOT_PARTS, FactoredFilter, FilterSettings, FrameResult, initial_poses, initialise_pose
from .resampling import RESAMPLERS, Weights, register_resampler, resample

__all__ = [
    "DIFFUSIONS", "AdaptiveDiffusion", "StaticDiffusion", "lattice", "make_diffusion",
    "FactoredFilter", "FilterSettings", "FrameResult", "initialise_pose", "initial_poses", "ESTIMATES", "PREDICTIONS", "ROOT_PARTS",
    "RESAMPLERS", "Weights", "register_resampler", "resample",
]  # fmt: skip
