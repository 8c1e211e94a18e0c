"""Overlays for people to look at: the model's outline and joints drawn over the camera images."""

from __future__ import annotations

import math

import numpy as np
import torch

from ..cameras import Cameras
from .raster import pixel_grid, project_parts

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


def _model_mask(proj, V: int, H: int, W: int) -> np.ndarray:
    """``(V, H, W)`` bool: the pixels inside a part (as :func:`.raster.hard_silhouette`), each part
    rendered only within its box (a capsule lies within its axis' box grown by its larger radius)."""
    out = np.zeros((V, H, W), dtype=bool)
    ends, radii, valid = proj.ends[0], proj.radii[0], proj.valid[0]  # (V, L, 2, 2), (V, L, 2), (V, L)
    r = radii.amax(-1, keepdim=True)  # (V, L, 1)
    lo, hi = (ends.amin(-2) - r).tolist(), (ends.amax(-2) + r).tolist()
    valid = valid.tolist()
    a, b = ends[..., 0, :], ends[..., 1, :]  # (V, L, 2)
    for v in range(V):
        for part in range(len(valid[v])):
            (x0, y0), (x1, y1) = lo[v][part], hi[v][part]
            if not valid[v][part] or not all(math.isfinite(x) for x in (x0, y0, x1, y1)):
                continue
            u0, v0 = max(0, math.floor(x0)), max(0, math.floor(y0))
            u1, v1 = min(W, math.ceil(x1) + 1), min(H, math.ceil(y1) + 1)
            if u1 <= u0 or v1 <= v0:
                continue
            grid = pixel_grid(v1 - v0, u1 - u0, dtype=ends.dtype, device=ends.device)
            pa = a[v, part] - torch.tensor([u0, v0], dtype=ends.dtype, device=ends.device)
            ab = b[v, part] - a[v, part]  # the distance of signed_distance, for one part
            t = (((grid - pa) * ab).sum(-1) / (ab * ab).sum().clamp_min(1e-9)).clamp(0.0, 1.0)
            d = (grid - (pa + t[..., None] * ab)).norm(dim=-1)
            r0, r1 = radii[v, part, 0], radii[v, part, 1]
            out[v, v0:v1, u0:u1] |= (d - (r0 + t * (r1 - r0)) <= 0).cpu().numpy()
    return out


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
    joints as dots; true joints ``(J, 3)`` (optional) as red dots. The model is
    rendered and tinted within its box in each view only, so a frame of
    ``overlay.mp4`` costs a few milliseconds.

    Returns:
        ``(V, H, W, 3)`` uint8.
    """
    V, C, H, W = images.shape
    img = images.detach().float().cpu()
    if C == 1:
        img = img.expand(V, 3, H, W)
    out = (img.permute(0, 2, 3, 1) * 255.0).clamp_(0, 255).to(torch.uint8).numpy()
    q = pose.reshape(1, -1).to(body.dtype).to(body.device)
    kin = body(q)
    cams = cameras.to(device=body.device, dtype=body.dtype)
    silm = _model_mask(project_parts(kin.axes, kin.radii, cams), V, H, W)
    col = np.array(colour, dtype=np.float32)
    for v in range(V):
        rows, cols = np.nonzero(silm[v].any(1))[0], np.nonzero(silm[v].any(0))[0]
        if not len(rows):
            continue
        r0, r1, c0, c1 = max(rows[0] - 1, 0), min(rows[-1] + 2, H), max(cols[0] - 1, 0), min(cols[-1] + 2, W)
        m = silm[v, r0:r1, c0:c1]
        inner = m.copy()  # eroded by a 3x3 square, the image's border not counted against it
        pad = np.pad(m, 1, constant_values=True)
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                inner &= pad[dy : dy + m.shape[0], dx : dx + m.shape[1]]
        if r0 > 0:
            inner[0] &= False
        if c0 > 0:
            inner[:, 0] &= False
        if r1 < H:
            inner[-1] &= False
        if c1 < W:
            inner[:, -1] &= False
        o = out[v, r0:r1, c0:c1].astype(np.float32)
        o[m] = (1 - fill) * o[m] + fill * col
        o[m & ~inner] = col
        out[v, r0:r1, c0:c1] = o.clip(0, 255).astype(np.uint8)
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
