"""Overlays for people to look at: the model's outline and joints drawn over the camera images."""

from __future__ import annotations

import math

import numpy as np
import torch

from ..cameras import Cameras
from .raster import pixel_grid, project_parts

__all__ = ["draw_model", "draw_parts", "model_geometry", "mosaic"]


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
    """``(V, H, W)`` bool: the pixels inside a part, as :func:`.raster.hard_silhouette` gives them
    (the same arithmetic on the same pixel centres), each part tested only within its box (a
    capsule lies within its axis' box grown by its larger radius). The boxes of every view and part
    are tested in one batch, each padded to the largest."""
    out = np.zeros((V, H, W), dtype=bool)
    ends, radii, valid = proj.ends[0], proj.radii[0], proj.valid[0]  # (V, L, 2, 2), (V, L, 2), (V, L)
    r = radii.amax(-1, keepdim=True)  # (V, L, 1)
    lo, hi = ends.amin(-2) - r, ends.amax(-2) + r  # (V, L, 2) as (u, v)
    ok = valid & torch.isfinite(lo).all(-1) & torch.isfinite(hi).all(-1)
    lo = torch.where(ok[..., None], lo, torch.zeros_like(lo))
    hi = torch.where(ok[..., None], hi, torch.zeros_like(hi))
    size = torch.tensor([W, H], dtype=torch.long, device=lo.device)
    b0 = lo.floor().long().clamp_min(0)  # the box's first pixel (u0, v0)
    b1 = torch.minimum(hi.ceil().long() + 1, size)  # one past its last (u1, v1)
    span = (b1 - b0).clamp_min(0)
    ok = ok & (span > 0).all(-1)
    if not bool(ok.any()):
        return out
    mw, mh = (int(x) for x in span[ok].amax(0).tolist())
    grid = pixel_grid(mh, mw, dtype=ends.dtype, device=ends.device)  # (mh, mw, 2)
    vi, li = ok.nonzero(as_tuple=True)  # the (view, part) pairs to test
    origin = b0[vi, li]  # (N, 2)
    pix = grid + origin.to(ends.dtype)[:, None, None, :]  # (N, mh, mw, 2): the pixel centres of each box
    a, b = ends[vi, li, 0][:, None, None, :], ends[vi, li, 1][:, None, None, :]
    ab = b - a
    s = (((pix - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-9)).clamp(0.0, 1.0)
    d = (pix - (a + s[..., None] * ab)).norm(dim=-1)
    r0, r1 = radii[vi, li, 0][:, None, None], radii[vi, li, 1][:, None, None]
    inside = (d - (r0 + s * (r1 - r0)) <= 0).cpu().numpy()  # (N, mh, mw)
    boxes = zip(vi.tolist(), origin.tolist(), span[vi, li].tolist())  # to Python once, not per part
    for k, (v, (u0, v0), (w, h)) in enumerate(boxes):
        out[v, v0 : v0 + h, u0 : u0 + w] |= inside[k, :h, :w]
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
    return draw_parts(images, cameras, *model_geometry(body, pose), truth=truth, colour=colour, fill=fill)


@torch.no_grad()
def model_geometry(body, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What :func:`draw_parts` draws of the model at ``pose (D,)``: its part axes ``(1, L, 2, 3)``,
    radii ``(L, 2)`` and joints ``(J, 3)``, in the world."""
    kin = body(pose.reshape(1, -1).to(body.dtype).to(body.device))
    return kin.axes, kin.radii, kin.joints[0]


@torch.no_grad()
def draw_parts(
    images: torch.Tensor,
    cameras: Cameras,
    axes: torch.Tensor,
    radii: torch.Tensor,
    joints: torch.Tensor,
    truth: np.ndarray | None = None,
    colour=(40, 255, 40),
    fill: float = 0.25,
) -> np.ndarray:
    """:func:`draw_model` from the model's geometry (:func:`model_geometry`): needs no body model, so
    that another thread can draw while the body tracks the next frame."""
    V, C, H, W = images.shape
    img = images.detach().float().cpu()
    if C == 1:
        img = img.expand(V, 3, H, W)
    # as bytes, then laid out (V, H, W, 3) in memory: the tint and mosaic's copies then read rows, not strides
    out = (img * 255.0).clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
    cams = cameras.to(device=axes.device, dtype=axes.dtype)
    silm = _model_mask(project_parts(axes, radii, cams), V, H, W)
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
    uv, z = cams.project(joints)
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
