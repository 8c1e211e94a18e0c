"""Distance maps ``(V, 1, H, W)``: the Euclidean distance in pixels from each pixel to the
nearest edge pixel, truncated at ``max_distance``.

Methods (``method``):

- ``"fast"`` (torch, CPU or CUDA, the same code; on the CPU the C library of the
  lattice kernel computes the same integers where it is available): exact truncated EDT,
  separable. A row pass gives each pixel's distance to the nearest edge pixel of
  its row, as an exact 1-D L1 min-convolution done in ``O(log T)`` shifted minima
  (a window of half-width ``c`` combined with the pair ``{0: 0, +-s: s}``,
  ``s <= c + 1``, covers half-width ``c + s`` exactly); the column pass is the
  min-convolution of its square with ``k^2`` over ``|k| <= T``, ``2 T`` shifted
  minima. Integers throughout (int16 up to ``T = 180``), so it matches scipy's
  exact EDT to float rounding below the truncation; cost ``O(H W T)``.
- ``"coarse"``: ``"fast"`` on the edges max-pooled 2x2, upsampled bilinearly
  (align_corners=False) and doubled, 0 on the edge pixels themselves. Faster
  for large ``max_distance``; error at most about 1.6 px (mean about 0.45 px)
  against the exact EDT.
- ``"scipy"``: :func:`scipy.ndimage.distance_transform_edt` per image, on CPU
  (moved to and from the device).
- ``"kornia"``: :func:`kornia.contrib.distance_transform` (exact, slow on CPU).
- ``"opencv"``: ``cv2.distanceTransform(DIST_L2, DIST_MASK_PRECISE)`` per image on
  CPU (exact; needs opencv, a test-only dependency).

Every method returns ``min(distance, max_distance)``; an image without edge
pixels is ``max_distance`` everywhere (never inf or NaN).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ._checks import as_bool_masks, check_choice, check_masks
from .morphology import box_around

__all__ = ["distance_map", "DistanceMap", "squared_distance_truncated", "DISTANCE_METHODS"]


def squared_distance_truncated(edges: torch.Tensor, radius: int, crop: bool = True) -> torch.Tensor:
    """Exact squared Euclidean distance to the nearest True pixel of ``edges``, up to ``radius``.

    With ``crop`` the passes run only over the box around each image's True
    pixels widened by ``radius`` (one box size for the batch, each image's box
    at its own place; every pixel outside it is farther than ``radius``), which
    is exact and, for edges near a silhouette, a few times less work.

    Args:
        edges: bool ``(..., H, W)``.
        radius: non-negative integer ``T``.

    Returns:
        integer ``(..., H, W)``: ``d^2`` where ``d <= T``; where ``d > T``, some value
        above ``T^2`` (at most ``(T + 1)^2 + T^2``).
    """
    if crop and edges.ndim >= 2 and edges.numel() > 0:
        H, W = edges.shape[-2:]
        flat = edges.reshape(-1, H, W)
        box = box_around(flat, radius, 0.7)
        if box is not None:
            ri, ci = box
            n = torch.arange(flat.shape[0], device=edges.device)[:, None, None]
            part = squared_distance_truncated(flat[n, ri, ci], radius, crop=False)
            big = radius + 1
            out = torch.full(flat.shape, big * big, dtype=part.dtype, device=edges.device)
            out[n, ri, ci] = part
            return out.reshape(edges.shape)
    big = radius + 1
    dtype = torch.int16 if big * big + radius * radius < 2**15 else torch.int32
    g = (~edges).to(dtype).mul_(big)  # 0 on the edges, big elsewhere (masked_fill is 5x slower on CPU)
    W, H = g.shape[-1], g.shape[-2]
    c = 0
    while c < radius and c + 1 < W:
        s = min(c + 1, radius - c, W - 1)
        torch.minimum(g[..., s:], g[..., :-s] + s, out=g[..., s:])
        torch.minimum(g[..., :-s], g[..., s:] + s, out=g[..., :-s])
        c += s
    g.clamp_max_(big)
    g2 = g * g
    out = g2.clone()
    for k in range(1, min(radius, H - 1) + 1):
        k2 = k * k
        torch.minimum(out[..., k:, :], g2[..., :-k, :] + k2, out=out[..., k:, :])
        torch.minimum(out[..., :-k, :], g2[..., k:, :] + k2, out=out[..., :-k, :])
    return out


def _fast(e: torch.Tensor, max_distance: float) -> torch.Tensor:
    from ..scores import native  # the C library of the lattice kernel: on the CPU, the same integers, several times faster

    radius = int(math.floor(max_distance))
    if e.device.type == "cpu" and e.numel() > 0 and native.available():
        d2 = native.squared_distance_native(e, radius)
    else:
        d2 = squared_distance_truncated(e, radius)
    return d2.float().sqrt_().clamp_max_(max_distance)


def _coarse(e: torch.Tensor, max_distance: float) -> torch.Tensor:
    H, W = e.shape[-2:]
    if H < 2 or W < 2:
        return _fast(e, max_distance)
    p = F.pad(e, (0, W % 2, 0, H % 2))
    low = p[..., 0::2, 0::2] | p[..., 1::2, 0::2] | p[..., 0::2, 1::2] | p[..., 1::2, 1::2]
    d = squared_distance_truncated(low, int(math.ceil(max_distance / 2)) + 1).float().sqrt_()
    d = F.interpolate(d, scale_factor=2.0, mode="bilinear", align_corners=False)[..., :H, :W]
    return d.mul_(2.0).clamp_max_(max_distance).masked_fill_(e, 0.0)


def _per_image_cpu(e: torch.Tensor, max_distance: float, fn) -> torch.Tensor:
    a = e.detach().cpu().numpy()
    out = np.full(a.shape, max_distance, dtype=np.float32)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j].any():
                out[i, j] = np.minimum(fn(a[i, j]), max_distance)
    return torch.from_numpy(out).to(e.device)


def _scipy(e: torch.Tensor, max_distance: float) -> torch.Tensor:
    from scipy.ndimage import distance_transform_edt

    return _per_image_cpu(e, max_distance, lambda x: distance_transform_edt(~x))


def _opencv(e: torch.Tensor, max_distance: float) -> torch.Tensor:
    import cv2

    return _per_image_cpu(
        e, max_distance, lambda x: cv2.distanceTransform((~x).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    )


def _kornia(e: torch.Tensor, max_distance: float) -> torch.Tensor:
    from kornia.contrib import distance_transform

    d = distance_transform(e.float())
    has = e.flatten(-2).any(-1)[..., None, None]
    return torch.where(has, d.clamp_max_(max_distance), torch.full_like(d, max_distance))


_METHODS = {"fast": _fast, "coarse": _coarse, "scipy": _scipy, "kornia": _kornia, "opencv": _opencv}
DISTANCE_METHODS = tuple(_METHODS)


def _check_max_distance(max_distance) -> float:
    if not (isinstance(max_distance, (int, float)) and math.isfinite(max_distance) and max_distance > 0):
        raise ValueError(f"max_distance must be positive and finite, got {max_distance!r}")
    return float(max_distance)


def distance_map(edges: torch.Tensor, method: str = "fast", max_distance: float = 30.0) -> torch.Tensor:
    """Distance from each pixel to the nearest edge pixel, in pixels, truncated at ``max_distance``.

    Args:
        edges: ``(V, 1, H, W)``, bool or {0, 1}.
        method: ``"fast" | "coarse" | "scipy" | "kornia" | "opencv"`` (module docstring).
        max_distance: the truncation, pixels.

    Returns:
        float32 ``(V, 1, H, W)`` in ``[0, max_distance]``, on the edges' device;
        ``max_distance`` everywhere in an image without edges.
    """
    check_masks(edges, "edges")
    check_choice(method, _METHODS, "distance method")
    return _METHODS[method](as_bool_masks(edges), _check_max_distance(max_distance))


class DistanceMap(nn.Module):
    """Module form of :func:`distance_map`."""

    def __init__(self, method: str = "fast", max_distance: float = 30.0) -> None:
        super().__init__()
        check_choice(method, _METHODS, "distance method")
        self.method, self.max_distance = method, _check_max_distance(max_distance)

    def forward(self, edges: torch.Tensor) -> torch.Tensor:
        return distance_map(edges, self.method, self.max_distance)
