"""The scores as thin modules: each holds its temperature, ``forward`` calls the function.

These are what :class:`~mocap_torch.scores.likelihood.Likelihood` calls; the
temperatures they hold are the ones its fusion divides by.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .._checks import check_choice
from .functional import PIXEL_FORMS, chamfer_score, keypoint_score, orientation_score, pixel_score

__all__ = ["PixelScore", "ChamferScore", "OrientationScore", "KeypointScore"]


class _Tempered(nn.Module):
    def __init__(self, temperature: float):
        super().__init__()
        if not (temperature > 0 and math.isfinite(temperature)):
            raise ValueError(f"temperature must be a positive finite number, got {temperature}")
        self.temperature = float(temperature)

    def extra_repr(self) -> str:
        return f"temperature={self.temperature}"


class PixelScore(_Tempered):
    """P = I / (N + 1) per camera from the overlap sums (or another ``form``); see :func:`~mocap_torch.scores.functional.pixel_score`."""

    def __init__(self, temperature: float, form: str = "paper", p_max: float | None = None):
        super().__init__(temperature)
        check_choice(form, PIXEL_FORMS, "form")
        self.form, self.p_max = form, p_max

    def forward(self, inter: torch.Tensor, area: torch.Tensor, silhouette_area: torch.Tensor) -> torch.Tensor:
        return pixel_score(inter, area, silhouette_area, form=self.form, p_max=self.p_max)

    def extra_repr(self) -> str:
        return f"temperature={self.temperature}, form={self.form!r}, p_max={self.p_max}"


class ChamferScore(_Tempered):
    """C = -(1/n) sum of the distance map over the model's outline; see :func:`~mocap_torch.scores.functional.chamfer_score`."""

    def forward(self, distance_sum: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        return chamfer_score(distance_sum, count)


class OrientationScore(_Tempered):
    """O = -theta^2 |P_t - P_{t-m}|; see :func:`~mocap_torch.scores.functional.orientation_score`."""

    def forward(self, heading: torch.Tensor, displacement: torch.Tensor | None) -> torch.Tensor:
        return orientation_score(heading, displacement)


class KeypointScore(_Tempered):
    """K, projected joints against detected 2D keypoints; see :func:`~mocap_torch.scores.functional.keypoint_score`.

    ``sigma`` is the keypoint error scale as a fraction of the detected person's
    height in the image (the ``scale`` of the function is ``sigma`` times that height).
    """

    def __init__(self, temperature: float, sigma: float = 0.05):
        super().__init__(temperature)
        if not (sigma > 0 and math.isfinite(sigma)):
            raise ValueError(f"sigma must be a positive finite number, got {sigma}")
        self.sigma = float(sigma)

    def forward(self, uv: torch.Tensor, visible, keypoints: torch.Tensor, size: torch.Tensor, joint_weight=None) -> torch.Tensor:
        return keypoint_score(uv, visible, keypoints, self.sigma * size, joint_weight)

    def extra_repr(self) -> str:
        return f"temperature={self.temperature}, sigma={self.sigma}"
