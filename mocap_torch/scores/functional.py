"""The paper's three scores and their softmax fusion, as pure functions.

For one camera and one particle (a candidate pose):

- **P**, pixel intersection: ``P = I / (N + 1)``, ``I`` the pixels common to
  the projected model and the silhouette, ``N`` the pixels in one but not the
  other (``N = A_model + A_silhouette - 2 I``).
- **C**, chamfer: ``C = -(1/n) sum_i d_i`` over the ``n`` outline pixels of the
  projected model, ``d`` the distance map of the image edges.
- **K**, 2D keypoints (not the paper's): ``K = -(sum_j c_j log(1 + d_j^2 / s^2)) / sum_j c_j``
  over the joints ``j`` a keypoint detector found in the camera, ``d_j`` the
  pixel distance between the projected joint and the detection, ``c_j`` its
  confidence, ``s`` the detector's error scale (a fraction of the detected
  person's height): a robust (Cauchy) mean, 0 for a camera with no keypoints.
- **O**, orientation pseudo-observation (torso only):
  ``O = -theta^2 * |P_t - P_{t-m}|``, ``theta`` the angle between the
  particle's heading and the subject's displacement over the tracker's last
  ``m`` outputs.
- **F**, the floor (not the paper's; ``likelihood.floor``, off by default):
  ``F = -sum_l relu(-z_l)^2 / s^2`` over the parts' lowest points ``z_l``,
  added to the log weights without a softmax.

Fusion: for each camera and score, ``log softmax(S / T)`` over the particles;
the log weights add these up over cameras and scores.

P and C are written here once, as functions of the overlap sums (``I``,
``A``, the outline's distance sum and count). The kernels of
:mod:`.kernel` compute those sums, on sample lattices (the tracker's path)
or on dense soft silhouettes (the differentiable reference). Shape letters as
in :mod:`mocap_torch.cameras`.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["lookup", "gather_nearest", "pixel_score", "chamfer_score", "orientation_score", "keypoint_score", "floor_score", "fuse"]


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
        cam = torch.arange(V, device=image.device).view(1, V, 1)
        vals = gather_nearest(image, pts[..., 0], pts[..., 1], cam, outside)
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


def gather_nearest(image: torch.Tensor, x: torch.Tensor, y: torch.Tensor, camera: torch.Tensor, outside: float) -> torch.Tensor:
    """Integer lookups: ``image (V, 1, H, W)`` at the pixels nearest to ``(x, y)`` of camera ``camera``.

    ``x``, ``y`` and ``camera`` (int camera indices) broadcast together, in
    any layout; points off the image read ``outside``.
    """
    V, _, H, W = image.shape
    u = torch.round(x)
    v = torch.round(y)
    inside = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    idx = camera * (H * W) + v.clamp(0, H - 1).long() * W + u.clamp(0, W - 1).long()
    vals = image.reshape(-1)[idx.reshape(-1)].reshape(idx.shape)
    return torch.where(inside, vals, torch.full_like(vals, outside))


PIXEL_FORMS = ("paper", "iou", "xor")


def pixel_score(
    inter: torch.Tensor, area: torch.Tensor, silhouette_area: torch.Tensor, iou: bool = False, form: str = "paper", p_max: float | None = None
) -> torch.Tensor:
    """P from the overlap sums, ``N = A + S - 2 I``: the pixels in one of model and silhouette but not both.

    ``I`` is first clamped to at most ``A`` and ``S``: the lattice's estimate of it
    counts each point's whole cell, so a model wider than the silhouette and lying
    on it overestimates ``I``, past the silhouette's own area. Unclamped, ``N``
    then fell to 0 and the paper's ``P = I / (N + 1)`` to ``I`` itself: on the
    accuracy suite a pose with its legs folded into one camera's silhouette scored
    P = 1410 there (``I`` 1411 px against ``S`` 1235), against 3-4 for the truth's
    pose, thousands of log units above it at ``T_P = 0.3``.

    Args:
        inter: ``I``, model area on the silhouette, pixels.
        area: ``A``, the model's area, pixels.
        silhouette_area: ``S``, the silhouette's area; broadcasts with the others.
        iou: the intersection over union ``I / (I + N + 1)`` (the fit of a pose), whatever ``form``.
        form: ``"paper"``: ``I / (N + 1)``, the paper's; ``"iou"``: ``I / (I + N + 1)``;
            ``"xor"``: ``-N / 100``, the mismatched pixels (hundreds), each pixel of every
            camera counting the same however large the silhouette.
        p_max: the paper's form capped at this (None: not capped). Even held to the areas,
            the lattice's ``N`` is a difference of estimates and can come near 0 where the
            model's area matches the silhouette's: ``I / (N + 1)`` then grows to hundreds in
            that one camera (111 on the suite's S1, against 0.6-1.9 in the other three,
            where the truth's pose scored 2.7-8.1 in all four).
    """
    inter = torch.minimum(inter, torch.minimum(area, silhouette_area))
    N = area + silhouette_area - 2.0 * inter
    if iou or form == "iou":
        return inter / (inter + N + 1.0)
    if form == "xor":
        return -N / 100.0
    p = inter / (N + 1.0)
    return p if p_max is None else p.clamp_max(p_max)


def chamfer_score(distance_sum: torch.Tensor, count: torch.Tensor, min_count: float = 1.0) -> torch.Tensor:
    """C = -(1/n) sum d over the model's outline points, from their distance sum and count ``n`` (at least ``min_count``)."""
    return -distance_sum / count.clamp_min(min_count)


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


def floor_score(axes: torch.Tensor, radii: torch.Tensor, part_weight: torch.Tensor, scale: float) -> torch.Tensor:
    """F ``(P,)``, the floor (z = 0) as a pseudo-observation: nobody stands in it.

    Args:
        axes: ``(P, L, 2, 3)`` the parts' axis end points; ``radii`` ``(L, 2)`` (or ``(P, L, 2)``) their radii.
        part_weight: ``(L,)`` the parts that take part (a partial body).
        scale: metres: a part whose lowest point (an end's height less its radius) is ``d``
            below the floor costs ``(d / scale)^2``.

    ``F = -sum_l w_l relu(-z_l)^2 / scale^2`` in log units, added to the fused log
    weight as it is (no softmax temperature).
    """
    low = (axes[..., 2] - radii).amin(-1)  # (P, L)
    return -(F.relu(-low) / scale).square().mul(part_weight).sum(-1)


def keypoint_score(uv: torch.Tensor, visible: torch.Tensor | None, keypoints: torch.Tensor, scale: torch.Tensor, joint_weight: torch.Tensor | None = None) -> torch.Tensor:
    """K ``(P, V)``: projected joints against detected keypoints, a confidence-weighted robust mean.

    Args:
        uv: ``(P, V, J, 2)`` the particles' joints projected, pixels.
        visible: ``(P, V, J)`` the joint is in front of the camera (None: all).
        keypoints: ``(V, J, 3)`` the detections ``(u, v, confidence)``, confidence 0
            for a joint the detector did not give.
        scale: ``(V,)`` pixels, the distance at which a joint's term is ``log 2``.
        joint_weight: ``(J,)`` which joints take part (a partial body), None: all.

    ``K = -(sum_j c_j log(1 + |uv_j - k_j|^2 / s^2)) / sum_j c_j``; 0 where a camera has no keypoint.
    """
    c = keypoints[..., 2][None]  # (1, V, J)
    if joint_weight is not None:
        c = c * joint_weight.view(1, 1, -1)
    if visible is not None:
        c = c * visible.to(c.dtype)
    d2 = ((uv - keypoints[None, ..., :2]) ** 2).sum(-1) / (scale.view(1, -1, 1) ** 2)
    return -(c * torch.log1p(d2)).sum(-1) / c.sum(-1).clamp_min(1e-6)


def fuse(scores: dict[str, torch.Tensor], temperatures: dict[str, float]) -> torch.Tensor:
    """Softmax fusion in log space.

    Args:
        scores: name -> ``(P, V)`` per-camera scores (P, C, K) or ``(P,)`` (O).
        temperatures: name -> temperature.

    Returns:
        ``(P,)``: the sum over scores and cameras of ``log softmax_P(S / T)``.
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
    return out
