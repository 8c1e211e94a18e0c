"""The overlap kernel: projected capsules against a frame's maps -> the sums P and C are made of.

One kernel serves every use of P and C (the particle weights, the fit of an
estimate, the initialisation search, the gradient refinement): it returns an
:class:`Overlap`, and :func:`~mocap_torch.scores.functional.pixel_score` and
:func:`~mocap_torch.scores.functional.chamfer_score` turn it into scores.

- :func:`lattice_overlap`, the tracker's path: a fixed lattice of points
  inside each projected capsule (each carrying the pixel area it stands for)
  and points on its outline, read from the maps by integer lookups
  (``"nearest"``, fast, ``torch.compile``-friendly) or bilinear ones
  (``"bilinear"``, differentiable). The particles are the last, contiguous
  dimension, laid out for vectorised loops.
- :func:`dense_overlap`, the reference: soft silhouettes and outlines of the
  whole image, differentiable through the soft rasteriser.

Shape letters as in :mod:`mocap_torch.cameras`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from ..render.raster import ProjectedParts, capsule_lattice, lattice_coordinates, soft_outline, soft_silhouette
from .functional import _check_map, gather_nearest

__all__ = ["Capsules", "Overlap", "lattice_overlap", "dense_overlap", "LOOKUPS"]

LOOKUPS = ("nearest", "bilinear")


class Capsules(NamedTuple):
    """Projected tapered capsules, particles innermost: each field ``(V, L, P)``.

    Attributes:
        ax, ay, bx, by: the axis end points in pixels.
        r0, r1: the pixel radii at the two ends.
        z0, z1: the camera depths of the two ends (metres).
    """

    ax: torch.Tensor
    ay: torch.Tensor
    bx: torch.Tensor
    by: torch.Tensor
    r0: torch.Tensor
    r1: torch.Tensor
    z0: torch.Tensor
    z1: torch.Tensor

    @classmethod
    def from_projection(cls, proj: ProjectedParts) -> "Capsules":
        """From :func:`~mocap_torch.render.raster.project_parts`' ``(P, V, L, ...)`` layout."""
        e, r, z = proj.ends, proj.radii, proj.depth
        caps = torch.stack([e[..., 0, 0], e[..., 0, 1], e[..., 1, 0], e[..., 1, 1], r[..., 0], r[..., 1], z[..., 0], z[..., 1]])
        return cls(*caps.permute(0, 2, 3, 1).contiguous().unbind(0))


class Overlap(NamedTuple):
    """What P and C are made of, per camera and particle.

    Attributes:
        inter: ``I``, the model's area on the silhouette (pixels), or None.
        area: ``A``, the model's area (pixels), or None.
        distance_sum: the distance map summed over the model's outline points, or None.
        count: how many outline points that sum holds (their weight), or None.
    """

    inter: torch.Tensor | None
    area: torch.Tensor | None
    distance_sum: torch.Tensor | None
    count: torch.Tensor | None


def _read(image: torch.Tensor, x: torch.Tensor, y: torch.Tensor, cam: torch.Tensor, outside: float, mode: str) -> torch.Tensor:
    """``image (V, 1, H, W)`` at points ``x, y`` laid out ``(V, ...)``; off the image ``outside``."""
    if mode == "nearest":
        return gather_nearest(image, x, y, cam, outside)
    V, _, H, W = image.shape
    x, y = torch.broadcast_tensors(x, y)
    shape = x.shape
    gx = 2.0 * x.reshape(V, -1) / max(W - 1, 1) - 1.0
    gy = 2.0 * y.reshape(V, -1) / max(H - 1, 1) - 1.0
    grid = torch.stack([gx, gy], -1)[:, :, None, :]  # (V, M, 1, 2)
    # grid_sample with align_corners=True maps -1..1 to pixel centres 0..W-1; zeros padding + shift = outside
    vals = F.grid_sample(_minus(image, outside), grid, mode="bilinear", padding_mode="zeros", align_corners=True) + outside
    return vals.reshape(shape)


def _minus(image: torch.Tensor, outside: float) -> torch.Tensor:
    """``image - outside``, once per image: the shape fit reads the same stacked maps some 80 times, and this
    whole-image subtraction was a quarter of its time. Kept on the image (for its current version) unless it
    needs a gradient; ``outside`` 0 is the image itself (``x - 0.0`` is ``x``, bit for bit)."""
    if outside == 0.0:
        return image
    if image.requires_grad:
        return image - outside
    try:
        key = (image._version, float(outside), image.dtype, image.device)
    except RuntimeError:  # an inference-mode tensor has no version counter
        return image - outside
    memo = getattr(image, "_mocap_minus", None)
    if memo is None or memo[0] != key:
        memo = (key, image - outside)
        image._mocap_minus = memo
    return memo[1]


def lattice_overlap(
    capsules: Capsules,
    valid: torch.Tensor,
    part_weight: torch.Tensor,
    silhouette: torch.Tensor,
    distance: torch.Tensor,
    max_distance: float,
    n_along: int,
    n_across: int,
    n_outline: int,
    pixel: bool = True,
    chamfer: bool = True,
    union: bool = True,
    occluder_depth: torch.Tensor | None = None,
    lookup: str = "nearest",
) -> Overlap:
    """The overlap sums ``(V, P)`` at the capsules' sample lattices.

    With ``union`` the model is the union of its parts, as a renderer draws
    it: an inner point that ``k`` other parts also cover counts ``1 / (k + 1)``
    of its area (so a leg folded onto another part gains nothing), and an
    outline point inside another part is not on the model's outline and is
    left out of C. With ``occluder_depth (V, 1, H, W)`` (camera depth of known
    obstacles, inf elsewhere), points behind an obstacle are hidden from that
    camera and left out of both.

    Args:
        capsules: the projected parts (:class:`Capsules`, each ``(V, L, P)``).
        valid: ``(V, L, P)`` the part is in front of the camera.
        part_weight: ``(L,)`` 1 for the parts that take part (partial body).
        silhouette: ``(V, 1, H, W)`` in [0, 1]; distance: ``(V, 1, H, W)``, pixels.
        max_distance: the distance read off the image.
        n_along, n_across, n_outline: the lattice per part.
        pixel, chamfer: which sums to compute (the others are None).
        lookup: ``"nearest"`` or ``"bilinear"`` (differentiable in the pose).
    """
    if lookup not in LOOKUPS:
        raise ValueError(f"lookup must be one of {list(LOOKUPS)}, got {lookup!r}")
    V, L, P = valid.shape
    dt, dev = capsules.ax.dtype, capsules.ax.device
    ax, ay, bx, by, r0, r1, z0, z1 = (c[..., None, None, :] for c in capsules)  # (V, L, 1, 1, P)
    cam = torch.arange(V, device=dev).view(V, 1, 1, 1, 1)
    present = valid.to(dt) * part_weight.view(1, L, 1)  # (V, L, P)
    w = present[:, :, None, None, :]
    inter = area = dsum = count = None

    def covered(x, y, margin):
        """How many other present parts cover each point: (V, L, A, C, P)."""
        # other parts j along a new axis: (V, 1, 1, 1, J, P)
        jax, jay, jbx, jby, jr0, jr1 = (c[:, None, None, None, :, :] for c in capsules[:6])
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
        x, y, a, frac = capsule_lattice(ax, ay, bx, by, r0, r1, along.view(-1, 1, 1), across.view(-1, 1), n_along, n_across)
        sil = _read(silhouette, x, y, cam, 0.0, lookup)
        aw = a * w  # (V, L, A, 1, P)
        if occluder_depth is not None:
            aw = aw * visible(x, y, frac)  # (V, L, A, C, P)
        if union:
            aw = aw / (1.0 + covered(x, y, 0.0))  # (V, L, A, C, P)
        if aw.shape[3] == n_across:
            area = aw.sum((1, 2, 3))
        else:
            area = aw.sum((1, 2, 3)) * n_across
        inter = (sil * aw).sum((1, 2, 3))
    if chamfer:
        t_out, _ = lattice_coordinates(n_outline, 1, dt, dev)
        sides = torch.tensor([1.0, -1.0], dtype=dt, device=dev)
        x, y, _, frac = capsule_lattice(ax, ay, bx, by, r0, r1, t_out.view(1, -1, 1), sides.view(-1, 1, 1), n_outline, 1)
        d = _read(distance, x, y, cam, max_distance, lookup)  # (V, L, 2, T, P)
        ow = w.expand_as(d)
        if occluder_depth is not None:
            ow = ow * visible(x, y, frac)
        if union:
            ow = ow * (covered(x, y, 1.0) == 0)
        dsum = (d * ow).sum((1, 2, 3))
        count = ow.sum((1, 2, 3))
    return Overlap(inter, area, dsum, count)


def dense_overlap(
    proj: ProjectedParts,
    silhouette: torch.Tensor,
    distance: torch.Tensor | None,
    sigma: float = 0.5,
    pixel: bool = True,
    chamfer: bool = True,
) -> Overlap:
    """The overlap sums ``(P, V)`` from soft silhouettes and outlines of every pixel (the reference path).

    The model is the union of the parts of ``proj`` (select a partial body
    with :meth:`~mocap_torch.render.raster.ProjectedParts.select`); its soft
    silhouette is ``sigmoid(-sd / sigma)`` of the nearest part's signed
    distance, its outline ``4 s (1 - s)`` of that.
    """
    _check_map(silhouette, "silhouette")
    H, W = silhouette.shape[-2:]
    inter = area = dsum = count = None
    if pixel:
        soft = soft_silhouette(proj, H, W, sigma)
        sil = silhouette[:, 0]
        inter = (soft * sil).sum((-2, -1))
        area = soft.sum((-2, -1))
    if chamfer:
        _check_map(distance, "distance")
        outline = soft_outline(proj, H, W, sigma)
        dsum = (outline * distance[:, 0]).sum((-2, -1))
        count = outline.sum((-2, -1))
    return Overlap(inter, area, dsum, count)
