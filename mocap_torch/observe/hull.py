"""The visual hull of a frame's silhouettes, tested at world points.

A point is in the hull where every camera that sees the subject (its
silhouette area above 50 px, its weight not 0) and sees the point (in its
image, in front of it, not behind a known obstacle) has it on the silhouette,
and at least two such cameras do. A camera that cannot see the point (out of
its image, or behind furniture) does not carve it away.

:func:`inside_hull` tests given points; :func:`hull_points` returns the hull's
points on a regular grid of a box over the floor. The subject's height
(:func:`~mocap_torch.body.head_top`) and the filter's leg candidates
(``filter.hull_search``) read it. ``maps`` is a frame's
:class:`~mocap_torch.scores.FrameMaps`.
"""

from __future__ import annotations

import torch

__all__ = ["inside_hull", "grid_box", "hull_points"]


def inside_hull(maps, points: torch.Tensor, min_area: float = 50.0) -> torch.Tensor:
    """``points (N, 3)`` (world, m) -> ``(N,)`` bool: in the visual hull of ``maps``' silhouettes."""
    cams, sil = maps.cameras, maps.silhouette[:, 0] > 0.5  # (V, H, W)
    V, H, W = sil.shape
    dev = sil.device
    uv, depth = cams.project(points.to(maps.silhouette.dtype))  # (N, V, 2), (N, V)
    u, v = uv[..., 0].round().long(), uv[..., 1].round().long()
    sees = (u >= 0) & (u < W) & (v >= 0) & (v < H) & (depth > 0.05)
    cam, v, u = torch.arange(V, device=dev)[None], v.clamp(0, H - 1), u.clamp(0, W - 1)
    if maps.occluder_depth is not None:  # behind a known obstacle the camera cannot tell
        sees = sees & (depth < maps.occluder_depth[:, 0][cam, v, u])
    on = sil[cam, v, u] & sees
    judged = maps.seen(min_area)
    return (on | ~sees | ~judged[None]).all(1) & ((on & judged[None]).sum(1) >= 2)


def grid_box(maps, xy, radius: float, step: float, z0: float, z1: float, dz: float) -> torch.Tensor:
    """World points ``(A, A, L, 3)``: ``step`` apart across a square of half-side ``radius``
    around ``xy`` on the floor, at the levels ``dz`` apart from ``z0`` to ``z1`` (m)."""
    dt, dev = maps.silhouette.dtype, maps.silhouette.device
    across = torch.arange(-radius, radius + 1e-9, step, dtype=dt, device=dev)
    zs = torch.arange(z0, z1 + 1e-9, dz, dtype=dt, device=dev)
    return torch.stack(torch.meshgrid(across + float(xy[0]), across + float(xy[1]), zs, indexing="ij"), -1)


def hull_points(maps, xy, radius: float, step: float, z0: float, z1: float, dz: float) -> torch.Tensor:
    """The hull's points ``(M, 3)`` among :func:`grid_box`'s."""
    pts = grid_box(maps, xy, radius, step, z0, z1, dz).reshape(-1, 3)
    return pts[inside_hull(maps, pts)]
