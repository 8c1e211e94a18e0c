"""Known occluders: depth maps of the obstacles that ``scene.toml`` describes, per camera.

A model point that projects where an obstacle stands nearer to the camera is
hidden: the camera cannot say anything about it, so the scores leave it out
instead of counting it as a miss. Without obstacles nothing is hidden.
"""

from __future__ import annotations

import math

import torch

from ..cameras import Cameras
from .raster import pixel_grid

__all__ = ["obstacle_depth"]


@torch.no_grad()
def obstacle_depth(cameras: Cameras, obstacles, height: int, width: int) -> torch.Tensor:
    """Camera depth of the nearest obstacle along every pixel's ray: ``(V, 1, H, W)``, ``inf`` where there is none.

    Args:
        cameras: cameras at the resolution ``(width, height)``.
        obstacles: objects with ``center (3,)``, ``size (3,)`` (extent along
            x, y, z before the yaw) and ``yaw`` (radians about +z): boxes
            standing on the floor, as in ``scene.toml``.
    """
    dt, dev = cameras.dtype, cameras.device
    V = len(cameras)
    inf = torch.full((V, 1, height, width), math.inf, dtype=dt, device=dev)
    if not obstacles:
        return inf
    grid = pixel_grid(height, width, dtype=dt, device=dev)  # (H, W, 2)
    uv = grid[:, :, None, :].expand(height, width, V, 2)
    origins, dirs = cameras.rays(uv)  # (V, 3), (H, W, V, 3)
    best = torch.full((height, width, V), math.inf, dtype=dt, device=dev)
    for ob in obstacles:
        c = torch.as_tensor(ob.center, dtype=dt, device=dev)
        half = torch.as_tensor(ob.size, dtype=dt, device=dev) / 2
        cy, sy = math.cos(ob.yaw), math.sin(ob.yaw)
        # into the box frame: rotate by -yaw about z
        rot = torch.tensor([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]], dtype=dt, device=dev)
        o = (origins - c) @ rot.T  # (V, 3)
        d = dirs @ rot.T  # (H, W, V, 3)
        inv = 1.0 / torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
        t0 = (-half - o) * inv
        t1 = (half - o) * inv
        tmin = torch.minimum(t0, t1).amax(-1)
        tmax = torch.maximum(t0, t1).amin(-1)
        hit = (tmax >= tmin.clamp_min(0.0)) & (tmax > 0)
        t = torch.where(hit, tmin.clamp_min(0.0), torch.full_like(tmin, math.inf))
        best = torch.minimum(best, t)
    # ray length -> camera depth: z = t * (R d)_z
    dz = torch.einsum("vj,hwvj->hwv", cameras.R[:, 2, :], dirs)
    depth = torch.where(torch.isfinite(best), best * dz, best)
    return depth.permute(2, 0, 1)[:, None].contiguous()
