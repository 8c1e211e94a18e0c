"""Overlays for people to look at: the model's outline and joints drawn over the camera images."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ..cameras import Cameras
from .raster import hard_silhouette, project_parts

__all__ = ["draw_model", "mosaic"]


def _dots(img: np.ndarray, uv: np.ndarray, colour, r: int = 2) -> None:
    H, W = img.shape[:2]
    for u, v in uv:
        if not (math.isfinite(u) and math.isfinite(v)):
            continue
        u, v = int(round(u)), int(round(v))
        if not (-r <= u < W + r and -r <= v < H + r):
            continue
        img[max(v - r, 0) : min(v + r + 1, H), max(u - r, 0) : min(u + r + 1, W)] = colour


@torch.no_grad()
def draw_model(
    images: torch.Tensor,
    cameras: Cameras,
    body,
    pose: torch.Tensor,
    truth: np.ndarray | None = None,
    colour=(40, 255, 40),
    fill: float = 0.25,
) -> np.ndarray:
    """Draw the model at ``pose (D,)`` over ``images (V, C, H, W)`` in [0, 1].

    The model's silhouette is tinted, its outline drawn in ``colour``, its
    joints as dots; true joints ``(J, 3)`` (optional) as red dots.

    Returns:
        ``(V, H, W, 3)`` uint8.
    """
    V, C, H, W = images.shape
    img = images.detach().float().cpu()
    if C == 1:
        img = img.expand(V, 3, H, W)
    out = (img.permute(0, 2, 3, 1).numpy() * 255).clip(0, 255).astype(np.uint8).copy()
    q = pose.reshape(1, -1).to(body.dtype).to(body.device)
    kin = body(q)
    cams = cameras.to(device=body.device, dtype=body.dtype)
    sil = hard_silhouette(project_parts(kin.axes, kin.radii, cams), H, W)[0].float()[:, None]
    inner = -F.max_pool2d(-sil, 3, 1, 1)
    edge = ((sil - inner) > 0)[:, 0].cpu().numpy()
    silm = sil[:, 0].bool().cpu().numpy()
    col = np.array(colour, dtype=np.float32)
    for v in range(V):
        o = out[v].astype(np.float32)
        o[silm[v]] = (1 - fill) * o[silm[v]] + fill * col
        o[edge[v]] = col
        out[v] = o.clip(0, 255).astype(np.uint8)
    uv, z = cams.project(kin.joints[0])
    uv = uv.cpu().numpy()
    for v in range(V):
        _dots(out[v], uv[:, v], (255, 255, 0))
    if truth is not None:
        t = torch.as_tensor(np.nan_to_num(truth, nan=1e6), dtype=cams.dtype, device=cams.device)
        uvt, _ = cams.project(t)
        uvt = uvt.cpu().numpy()
        uvt[~np.isfinite(truth).all(-1)] = np.nan
        for v in range(V):
            _dots(out[v], uvt[:, v], (255, 40, 40))
    return out


def mosaic(views: np.ndarray, columns: int = 2) -> np.ndarray:
    """Tile ``(V, H, W, 3)`` views into one image, ``columns`` wide (2x2 for four cameras)."""
    V, H, W, C = views.shape
    rows = (V + columns - 1) // columns
    out = np.zeros((rows * H, columns * W, C), dtype=views.dtype)
    for i in range(V):
        r, c = divmod(i, columns)
        out[r * H : (r + 1) * H, c * W : (c + 1) * W] = views[i]
    return out
