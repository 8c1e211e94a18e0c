"""The paper's three scores and their softmax fusion, as pure functions.

For one camera and one particle (a candidate pose):

- **P**, pixel intersection: ``P = I / (N + 1)``, ``I`` the pixels common to
  the projected model and the silhouette, ``N`` the pixels in one but not the
  other (``N = A_model + A_silhouette - 2 I``).
- **C**, chamfer: ``C = -(1/n) sum_i d_i`` over the ``n`` outline pixels of the
  projected model, ``d`` the distance map of the image edges.
- **O**, orientation pseudo-observation (torso only):
  ``O = -theta^2 * |P_t - P_{t-m}|``, ``theta`` the angle between the
  particle's heading and the subject's displacement over the tracker's last
  ``m`` outputs.

Fusion: for each camera and score, ``log softmax(S / T)`` over the particles;
the log weights add these up over cameras and scores.

Two evaluation paths produce P and C: sample points with lookups (fast, the
default in tracking; ``mode="nearest"`` integer lookups, or ``"bilinear"``
which is differentiable) and dense soft silhouettes (the reference path,
differentiable through the soft rasteriser). Shape letters as in
:mod:`mocap_torch.cameras`.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ..render.raster import SamplePoints

__all__ = [
    "lookup",
    "pixel_score",
    "chamfer_score",
    "pixel_score_dense",
    "chamfer_score_dense",
    "orientation_score",
    "fuse",
]


def _check_map(x: torch.Tensor, name: str) -> None:
    if x.ndim != 4 or x.shape[1] != 1:
        raise ValueError(f"{name} must have shape (V, 1, H, W), got {tuple(x.shape)}")


def lookup(image: torch.Tensor, points: torch.Tensor, outside: float, mode: str = "nearest") -> torch.Tensor:
    """Values of per-camera maps at pixel positions.

    Args:
        image: ``(V, 1, H, W)``.
        points: ``(P, V, ..., 2)`` pixel coordinates (u, v) in camera ``V``'s image.
        outside: the value of points outside the image.
        mode: ``"nearest"`` (integer lookups, fast) or ``"bilinear"`` (differentiable).

    Returns:
        ``(P, V, ...)``.
    """
    _check_map(image, "image")
    V, _, H, W = image.shape
    if points.shape[1] != V or points.shape[-1] != 2:
        raise ValueError(f"points must have shape (P, {V}, ..., 2), got {tuple(points.shape)}")
    P = points.shape[0]
    rest = points.shape[2:-1]
    pts = points.reshape(P, V, -1, 2)
    if mode == "nearest":
        u = torch.round(pts[..., 0])
        v = torch.round(pts[..., 1])
        inside = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
        ui = u.clamp(0, W - 1).long()
        vi = v.clamp(0, H - 1).long()
        cam = torch.arange(V, device=image.device).view(1, V, 1) * (H * W)
        flat = image.reshape(-1)
        vals = flat[(cam + vi * W + ui).reshape(-1)].reshape(ui.shape)
        vals = torch.where(inside, vals, torch.full_like(vals, outside))
    elif mode == "bilinear":
        # grid_sample with align_corners=True maps -1..1 to pixel centres 0..W-1
        gx = 2.0 * pts[..., 0] / max(W - 1, 1) - 1.0
        gy = 2.0 * pts[..., 1] / max(H - 1, 1) - 1.0
        grid = torch.stack([gx, gy], -1).permute(1, 0, 2, 3)  # (V, P, S, 2)
        padded = image - outside
        vals = F.grid_sample(padded, grid, mode="bilinear", padding_mode="zeros", align_corners=True) + outside
        vals = vals[:, 0].permute(1, 0, 2)
    else:
        raise ValueError(f"lookup mode must be one of ['nearest', 'bilinear'], got {mode!r}")
    return vals.reshape(P, V, *rest)


def pixel_score(
    samples: SamplePoints, silhouette: torch.Tensor, silhouette_area: torch.Tensor, mode: str = "nearest"
) -> torch.Tensor:
    """P from sample points: ``(P, V)``.

    Args:
        samples: inner points ``(P, V, L, S, 2)`` with their areas.
        silhouette: ``(V, 1, H, W)`` in [0, 1].
        silhouette_area: ``(V,)`` pixels of the silhouette.
    """
    sil = lookup(silhouette, samples.inner, 0.0, mode)  # (P, V, L, S)
    I = (sil * samples.area).sum((2, 3))
    A = samples.area.sum((2, 3))
    N = (A + silhouette_area - 2.0 * I).clamp_min(0.0)
    return I / (N + 1.0)


def chamfer_score(samples: SamplePoints, distance: torch.Tensor, outside: float, mode: str = "nearest") -> torch.Tensor:
    """C from outline points: ``(P, V)``; ``outside`` is the distance given to points off the image."""
    d = lookup(distance, samples.outline, outside, mode)  # (P, V, L, T)
    w = samples.outline_weight
    return -(d * w).sum((2, 3)) / w.sum((2, 3)).clamp_min(1.0)


def pixel_score_dense(soft: torch.Tensor, silhouette: torch.Tensor) -> torch.Tensor:
    """P from soft model silhouettes ``(P, V, H, W)`` and observed ``(V, 1, H, W)``: ``(P, V)``."""
    _check_map(silhouette, "silhouette")
    sil = silhouette[:, 0]
    I = (soft * sil).sum((-2, -1))
    N = soft.sum((-2, -1)) + sil.sum((-2, -1)) - 2.0 * I
    return I / (N.clamp_min(0.0) + 1.0)


def chamfer_score_dense(outline: torch.Tensor, distance: torch.Tensor) -> torch.Tensor:
    """C from soft model outlines ``(P, V, H, W)`` and a distance map ``(V, 1, H, W)``: ``(P, V)``."""
    _check_map(distance, "distance")
    n = outline.sum((-2, -1))
    return -(outline * distance[:, 0]).sum((-2, -1)) / n.clamp_min(1e-6)


def orientation_score(heading: torch.Tensor, displacement: torch.Tensor | None) -> torch.Tensor:
    """O for particle headings ``(P,)`` (radians about +z, 0 = facing +x) and a displacement ``(2,)`` or ``(3,)``.

    ``O = -theta^2 * |d|`` with ``theta`` in [0, pi]; zero for every particle
    when there is no displacement yet (``None``) or the subject stands still.
    """
    if displacement is None:
        return torch.zeros_like(heading)
    d = displacement[..., :2]
    speed = d.norm()
    direction = torch.atan2(d[1], d[0])
    theta = torch.remainder(heading - direction + math.pi, 2.0 * math.pi) - math.pi
    return -(theta**2) * speed


def fuse(scores: dict[str, torch.Tensor], temperatures: dict[str, float], log_weights: torch.Tensor | None = None) -> torch.Tensor:
    """Softmax fusion in log space.

    Args:
        scores: name -> ``(P, V)`` per-camera scores (P, C) or ``(P,)`` (O).
        temperatures: name -> temperature.
        log_weights: ``(P,)`` prior log weights, or None.

    Returns:
        ``(P,)``: ``log w + sum over scores and cameras of log softmax_P(S / T)``.
        A camera whose scores are equal for all particles adds a constant,
        which leaves the normalised weights unchanged.
    """
    out = None
    for name, s in scores.items():
        T = float(temperatures[name])
        if not T > 0:
            raise ValueError(f"temperature of {name} must be > 0, got {T}")
        s = s if s.ndim == 2 else s[:, None]
        term = torch.log_softmax(s / T, dim=0).sum(1)
        out = term if out is None else out + term
    if out is None:
        raise ValueError("fuse needs at least one score, got none")
    return out if log_weights is None else log_weights + out
