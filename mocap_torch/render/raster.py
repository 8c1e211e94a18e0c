"""Rasterise the body's tapered capsules into every camera, batched over particles x cameras x parts.

Each part is projected as a 2D tapered capsule: the segment between its two
projected axis end points, with pixel radii ``r * f / z`` at each end and
round caps. Two ways to look at that shape share this projection:

- **dense** (:func:`soft_silhouette`, :func:`hard_silhouette`,
  :func:`soft_outline`): every pixel of an image (or of a crop) gets the signed
  distance to the shape; a sigmoid of it is the soft silhouette,
  differentiable with respect to the pose. This is the reference path, and the
  hard variant draws masks for data generation and overlays.
- **samples** (:func:`sample_points`): a fixed lattice of points inside each
  projected capsule, each carrying the pixel area it stands for, and points on
  its outline. Scores then cost a few lookups per part instead of a render of
  every pixel, so particle counts in the tens of thousands stay cheap.

Shapes use the letters of :mod:`mocap_torch.cameras`; ``S`` is the number of
sample points per part.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..cameras import Cameras

__all__ = [
    "ProjectedParts",
    "SamplePoints",
    "project_parts",
    "signed_distance",
    "soft_silhouette",
    "hard_silhouette",
    "soft_outline",
    "sample_points",
    "capsule_lattice",
    "lattice_coordinates",
    "pixel_grid",
]


@dataclass(frozen=True)
class ProjectedParts:
    """Tapered capsules in image space.

    Attributes:
        ends: projected axis end points ``(P, V, L, 2, 2)`` in pixels (start, end).
        radii: pixel radii at the two ends ``(P, V, L, 2)``.
        depth: camera depth of the two ends ``(P, V, L, 2)``; a part with an
            end nearer than ``min_depth`` is marked invalid.
        valid: ``(P, V, L)`` bool, the part lies in front of the camera.
    """

    ends: torch.Tensor
    radii: torch.Tensor
    depth: torch.Tensor
    valid: torch.Tensor

    def select(self, parts) -> "ProjectedParts":
        """The same for a subset of parts (indices along ``L``)."""
        i = torch.as_tensor(parts, dtype=torch.long, device=self.ends.device)
        return ProjectedParts(self.ends[:, :, i], self.radii[:, :, i], self.depth[:, :, i], self.valid[:, :, i])


def project_parts(axes: torch.Tensor, radii: torch.Tensor, cameras: Cameras, min_depth: float = 0.1) -> ProjectedParts:
    """Project part axes ``(P, L, 2, 3)`` with metric radii ``(L, 2)`` into ``V`` cameras."""
    if axes.ndim != 4 or axes.shape[-2:] != (2, 3):
        raise ValueError(f"axes must have shape (P, L, 2, 3), got {tuple(axes.shape)}")
    if radii.shape != axes.shape[1:3]:
        raise ValueError(f"radii must have shape {tuple(axes.shape[1:3])}, got {tuple(radii.shape)}")
    uv, z = cameras.project(axes, min_depth=min_depth)  # (P, L, 2, V, 2), (P, L, 2, V)
    f = 0.5 * (cameras.K[:, 0, 0] + cameras.K[:, 1, 1])  # (V,)
    r = radii[..., None] * f / z.clamp_min(min_depth)  # (P, L, 2, V)
    ends = uv.permute(0, 3, 1, 2, 4)
    return ProjectedParts(
        ends=ends,
        radii=r.permute(0, 3, 1, 2),
        depth=z.permute(0, 3, 1, 2),
        valid=(z.permute(0, 3, 1, 2) > min_depth).all(-1),
    )


def pixel_grid(height: int, width: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Pixel centres ``(H, W, 2)`` as ``(u, v)``."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device), torch.arange(width, dtype=dtype, device=device), indexing="ij"
    )
    return torch.stack([u, v], -1)


def signed_distance(proj: ProjectedParts, pixels: torch.Tensor) -> torch.Tensor:
    """Signed distance in pixels from ``pixels (..., 2)`` to each projected part.

    Negative inside. The tapered capsule is approximated by the distance to
    its axis segment minus the radius interpolated at the closest point.

    Returns:
        ``(P, V, L, ...)`` where ``...`` is the shape of ``pixels`` without its last axis.
    """
    a = proj.ends[..., 0, :]  # (P, V, L, 2)
    b = proj.ends[..., 1, :]
    n_extra = pixels.ndim - 1
    shp = a.shape[:3] + (1,) * n_extra + (2,)
    a, b = a.reshape(shp), b.reshape(shp)
    ab = b - a
    denom = (ab * ab).sum(-1).clamp_min(1e-9)
    s = (((pixels - a) * ab).sum(-1) / denom).clamp(0.0, 1.0)
    closest = a + s[..., None] * ab
    d = (pixels - closest).norm(dim=-1)
    r0 = proj.radii[..., 0].reshape(shp[:-1])
    r1 = proj.radii[..., 1].reshape(shp[:-1])
    sd = d - (r0 + s * (r1 - r0))
    invalid = (~proj.valid).reshape(shp[:-1])
    return torch.where(invalid, torch.full_like(sd, 1e4), sd)


def soft_silhouette(
    proj: ProjectedParts, height: int, width: int, sigma: float = 0.5, per_part: bool = False
) -> torch.Tensor:
    """Soft silhouettes: ``sigmoid(-sd / sigma)``; the union takes the nearest part's distance.

    Returns:
        ``(P, V, H, W)`` (the union of the parts), or ``(P, V, L, H, W)`` with ``per_part``.
    """
    grid = pixel_grid(height, width, dtype=proj.ends.dtype, device=proj.ends.device)
    sd = signed_distance(proj, grid)
    return torch.sigmoid(-(sd if per_part else sd.min(2).values) / sigma)


def hard_silhouette(proj: ProjectedParts, height: int, width: int, per_part: bool = False) -> torch.Tensor:
    """Binary silhouettes (pixel centre inside a part): ``(P, V, H, W)`` bool, or per part ``(P, V, L, H, W)``."""
    with torch.no_grad():
        grid = pixel_grid(height, width, dtype=proj.ends.dtype, device=proj.ends.device)
        inside = signed_distance(proj, grid) <= 0
    return inside if per_part else inside.any(2)


def soft_outline(proj: ProjectedParts, height: int, width: int, sigma: float = 0.5, per_part: bool = False) -> torch.Tensor:
    """Soft outlines: ``4 s (1 - s)`` of the soft silhouette, peaking on the boundary.

    Returns ``(P, V, H, W)``, or ``(P, V, L, H, W)`` with ``per_part`` (each part's own outline).
    """
    s = soft_silhouette(proj, height, width, sigma, per_part)
    return 4.0 * s * (1.0 - s)


@dataclass(frozen=True)
class SamplePoints:
    """Sample points of projected parts.

    Attributes:
        inner: points inside each part ``(P, V, L, S, 2)``, pixels.
        area: the pixel area each inner point stands for ``(P, V, L, S)``;
            zero for parts behind the camera.
        outline: points on each part's outline ``(P, V, L, T, 2)``.
        outline_weight: ``(P, V, L, T)``, 1 on valid parts, 0 elsewhere.
    """

    inner: torch.Tensor
    area: torch.Tensor
    outline: torch.Tensor
    outline_weight: torch.Tensor


def lattice_coordinates(n_along: int, n_across: int, dtype=torch.float32, device=None):
    """Cell centres of the unit lattice: along ``(n_along,)`` in (0, 1), across ``(n_across,)`` in (-1, 1)."""
    along = (torch.arange(n_along, dtype=dtype, device=device) + 0.5) / n_along
    across = -1.0 + (2.0 * torch.arange(n_across, dtype=dtype, device=device) + 1.0) / n_across
    return along, across


def capsule_lattice(ax, ay, bx, by, r0, r1, along, across, n_along: int, n_across: int):
    """Points of a lattice laid over 2D tapered capsules, as separate coordinate tensors.

    The lattice runs along each capsule's axis from the tip of one round cap
    to the tip of the other (``along`` in (0, 1)) and across its local width
    (``across`` in [-1, 1]: the radius along the cylinder, the circle over the
    caps). Every argument broadcasts: the capsule quantities ``ax, ay, bx, by,
    r0, r1`` (axis end points and radii, pixels) carry singleton lattice
    dimensions where ``along`` and ``across`` carry theirs, so the caller
    chooses the memory layout (e.g. particles innermost for vectorised loops).

    Returns:
        ``(x, y, area, frac)``: point coordinates, the area of each point's
        cell (``n_along`` and ``n_across`` are the lattice sizes the cells
        divide) and the point's position along the axis in [0, 1] (to
        interpolate per-end quantities such as depth).
    """
    ex, ey = bx - ax, by - ay
    length = torch.sqrt(ex * ex + ey * ey).clamp_min(1e-6)
    ux, uy = ex / length, ey / length
    total = r0 + length + r1
    ell = along * total - r0
    frac = (ell / length).clamp(0.0, 1.0)
    r = r0 + frac * (r1 - r0)
    before = (-ell).clamp_min(0.0)
    after = (ell - length).clamp_min(0.0)
    w_cap0 = (r0 * r0 - before * before).clamp_min(0.0).sqrt()
    w_cap1 = (r1 * r1 - after * after).clamp_min(0.0).sqrt()
    w = torch.where(before > 0, w_cap0, torch.where(after > 0, w_cap1, r))
    cx, cy = ax + ell * ux, ay + ell * uy
    off = across * w
    x = cx - off * uy
    y = cy + off * ux
    area = (total / n_along) * (2.0 / n_across) * w
    return x, y, area, frac


def sample_points(proj: ProjectedParts, n_along: int = 8, n_across: int = 4, n_outline: int = 8) -> SamplePoints:
    """Place a lattice of ``n_along x n_across`` inner points and ``2 n_outline`` outline points on each part.

    The lattice (:func:`capsule_lattice`) covers the 2D shape evenly; each
    inner point's area is its cell's. Outline points lie on both sides at
    ``n_outline`` stations spread the same way.
    """
    dt, dev = proj.ends.dtype, proj.ends.device
    e = proj.ends[..., None, None]  # (P, V, L, 2, 2, 1, 1)
    ax, ay, bx, by = e[:, :, :, 0, 0], e[:, :, :, 0, 1], e[:, :, :, 1, 0], e[:, :, :, 1, 1]
    r0, r1 = proj.radii[..., 0, None, None], proj.radii[..., 1, None, None]
    along, across = lattice_coordinates(n_along, n_across, dt, dev)
    x, y, area, _ = capsule_lattice(ax, ay, bx, by, r0, r1, along[:, None], across, n_along, n_across)
    inner = torch.stack([x, y], -1).flatten(-3, -2)
    area = (area.expand_as(x) * proj.valid[..., None, None]).flatten(-2)
    t_out, _ = lattice_coordinates(n_outline, 1, dt, dev)
    sides = torch.tensor([1.0, -1.0], dtype=dt, device=dev)
    xo, yo, _, _ = capsule_lattice(ax, ay, bx, by, r0, r1, t_out[None, :], sides[:, None], n_outline, 1)
    # sides x stations: the first n_outline points on one side, then the other
    xo, yo = torch.broadcast_tensors(xo, yo)
    outline = torch.stack([xo, yo], -1).flatten(-3, -2)
    weight = proj.valid[..., None].to(dt).expand(*outline.shape[:-1])
    return SamplePoints(inner=inner, area=area, outline=outline, outline_weight=weight)
