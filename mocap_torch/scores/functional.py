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

from ..render.raster import SamplePoints, capsule_lattice, lattice_coordinates

__all__ = [
    "lookup",
    "sample_scores",
    "lattice_scores",
    "gather_nearest",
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


def lattice_scores(
    capsules: torch.Tensor,
    valid: torch.Tensor,
    part_weight: torch.Tensor,
    silhouette: torch.Tensor,
    silhouette_area: torch.Tensor,
    distance: torch.Tensor,
    max_distance: float,
    n_along: int,
    n_across: int,
    n_outline: int,
    pixel: bool = True,
    chamfer: bool = True,
    union: bool = True,
    occluder_depth: torch.Tensor | None = None,
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """P and C ``(P, V)`` by integer lookups at the capsules' sample lattices, particles innermost.

    The fast path of the likelihood, laid out for vectorised loops (and
    ``torch.compile``): the lattice of :func:`~mocap_torch.render.raster.capsule_lattice`
    is built with the particles as the last, contiguous dimension.

    With ``union`` the model is the union of its parts, as a renderer draws
    it: an inner point that ``k`` other parts also cover counts ``1 / (k + 1)``
    of its area (so a leg folded onto another part gains nothing), and an
    outline point inside another part is not on the model's outline and is
    left out of C. With ``occluder_depth (V, 1, H, W)`` (camera depth of known
    obstacles, inf elsewhere), points behind an obstacle are hidden from that
    camera and left out of both scores.

    Args:
        capsules: ``(8, V, L, P)``: axis end points ``ax, ay, bx, by``,
            radii ``r0, r1`` in pixels, and camera depths ``z0, z1`` of the ends.
        valid: ``(V, L, P)`` the part is in front of the camera.
        part_weight: ``(L,)`` 1 for the parts that take part (partial body).
    """
    V, L, P = valid.shape
    dt, dev = capsules.dtype, capsules.device
    c = capsules[..., None, None, :]  # (8, V, L, 1, 1, P)
    ax, ay, bx, by, r0, r1, z0, z1 = c.unbind(0)
    cam = torch.arange(V, device=dev).view(V, 1, 1, 1, 1)
    present = valid.to(dt) * part_weight.view(1, L, 1)  # (V, L, P)
    w = present[:, :, None, None, :]
    p = q = None

    def covered(x, y, margin):
        """How many other present parts cover each point: (V, L, A, C, P)."""
        # other parts j along a new axis: (V, 1, 1, 1, J, P)
        cj = capsules[:6, :, None, None, None, :, :]
        jax, jay, jbx, jby, jr0, jr1 = cj.unbind(0)
        px, py = x[..., None, :], y[..., None, :]
        ex, ey = jbx - jax, jby - jay
        t = (((px - jax) * ex + (py - jay) * ey) / (ex * ex + ey * ey).clamp_min(1e-9)).clamp(0.0, 1.0)
        dx, dy = px - (jax + t * ex), py - (jay + t * ey)
        r = jr0 + t * (jr1 - jr0) - margin
        inside = (dx * dx + dy * dy) < (r * r) * (r > 0)
        other = 1.0 - torch.eye(L, dtype=dt, device=dev).view(1, L, 1, 1, L, 1)
        return (inside * other * present[:, None, None, None, :, :]).sum(-2)

    def visible(x, y, frac, margin=0.15):
        """1 where no known obstacle stands in front of the point."""
        if occluder_depth is None:
            return 1.0
        z = z0 + frac * (z1 - z0)
        return (gather_nearest(occluder_depth, x, y, cam, float("inf")) > z - margin).to(dt)

    if pixel:
        along, across = lattice_coordinates(n_along, n_across, dt, dev)
        x, y, area, frac = capsule_lattice(ax, ay, bx, by, r0, r1, along.view(-1, 1, 1), across.view(-1, 1), n_along, n_across)
        sil = gather_nearest(silhouette, x, y, cam, 0.0)
        aw = area * w  # (V, L, A, 1, P)
        if occluder_depth is not None:
            aw = aw * visible(x, y, frac)  # (V, L, A, C, P)
        if union:
            aw = aw / (1.0 + covered(x, y, 0.0))  # (V, L, A, C, P)
        if aw.shape[3] == n_across:
            A = aw.sum((1, 2, 3))
        else:
            A = aw.sum((1, 2, 3)) * n_across
        I = (sil * aw).sum((1, 2, 3))
        N = (A + silhouette_area[:, None] - 2.0 * I).clamp_min(0.0)
        p = (I / (N + 1.0)).t()
    if chamfer:
        t_out, _ = lattice_coordinates(n_outline, 1, dt, dev)
        sides = torch.tensor([1.0, -1.0], dtype=dt, device=dev)
        x, y, _, frac = capsule_lattice(ax, ay, bx, by, r0, r1, t_out.view(1, -1, 1), sides.view(-1, 1, 1), n_outline, 1)
        d = gather_nearest(distance, x, y, cam, max_distance)  # (V, L, 2, T, P)
        ow = w.expand_as(d)
        if occluder_depth is not None:
            ow = ow * visible(x, y, frac)
        if union:
            ow = ow * (covered(x, y, 1.0) == 0)
        q = (-(d * ow).sum((1, 2, 3)) / ow.sum((1, 2, 3)).clamp_min(1.0)).t()
    return p, q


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


def sample_scores(
    samples: SamplePoints,
    silhouette: torch.Tensor,
    silhouette_area: torch.Tensor,
    distance: torch.Tensor,
    max_distance: float,
    part_weight: torch.Tensor | None = None,
    pixel: bool = True,
    chamfer: bool = True,
    mode: str = "nearest",
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """P and C ``(P, V)`` from sample points, for the parts whose ``part_weight (L,)`` is 1.

    The same as :func:`pixel_score` and :func:`chamfer_score` with the parts
    outside the selection dropped, written with a weight instead of an index
    so that every partial body shares one (compiled) computation.
    """
    area, ow = samples.area, samples.outline_weight
    if part_weight is not None:
        area = area * part_weight[:, None]
        ow = ow * part_weight[:, None]
    p = c = None
    if pixel:
        sil = lookup(silhouette, samples.inner, 0.0, mode)
        I = (sil * area).sum((2, 3))
        N = (area.sum((2, 3)) + silhouette_area - 2.0 * I).clamp_min(0.0)
        p = I / (N + 1.0)
    if chamfer:
        d = lookup(distance, samples.outline, max_distance, mode)
        c = -(d * ow).sum((2, 3)) / ow.sum((2, 3)).clamp_min(1.0)
    return p, c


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
