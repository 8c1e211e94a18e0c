"""Binary morphology on masks ``(V, 1, H, W)``, with shifted slices instead of pooling.

``torch.nn.functional.max_pool2d`` on single-channel images is slow on CPU (about
4 ms for four 320x240 masks with a 3x3 window on the project's 2-core machines,
``kornia.morphology`` slower still, see ``scripts/bench_observe.py``), so a square
structuring element of side ``k = 2 r + 1`` is applied as two 1-D passes, each
made of ``O(log r)`` shifted logical or/and over bool tensors (a flat window of
half-width ``c`` combined with the pair ``{0, +-s}``, ``s <= c + 1``, gives a
window of half-width ``c + s``).

Pixels outside the image are neutral: they never dilate into the image and
never erode it (so a silhouette cut by the image border keeps its border).
"""

from __future__ import annotations

import torch
from torch import nn

from ._checks import as_bool_masks, check_masks

__all__ = ["dilate", "erode", "opening", "closing", "clean_mask", "mask_boundary", "box_around", "CleanMask"]


def _pass_1d(x: torch.Tensor, r: int, dim: int, dilation: bool) -> torch.Tensor:
    op = torch.logical_or if dilation else torch.logical_and
    n = x.shape[dim]
    out = x.clone()
    c = 0
    while c < r:
        s = min(c + 1, r - c)
        if s >= n:
            break
        lo, hi = out.narrow(dim, 0, n - s), out.narrow(dim, s, n - s)
        hi_old = hi.clone()
        op(hi, lo.clone(), out=hi)  # out[i] with out[i - s]
        op(lo, hi_old, out=lo)  # out[i] with out[i + s]
        c += s
    return out


def _morph(mask: torch.Tensor, kernel: int, dilation: bool) -> torch.Tensor:
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"kernel must be a positive odd integer, got {kernel!r}")
    r = kernel // 2
    m = as_bool_masks(mask)
    if r == 0:
        return m
    return _pass_1d(_pass_1d(m, r, -1, dilation), r, -2, dilation)


def dilate(mask: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """Dilation of ``mask (V, 1, H, W)`` by a ``kernel x kernel`` square: bool ``(V, 1, H, W)``."""
    check_masks(mask, "mask")
    return _morph(mask, kernel, True)


def erode(mask: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """Erosion of ``mask (V, 1, H, W)`` by a ``kernel x kernel`` square: bool ``(V, 1, H, W)``."""
    check_masks(mask, "mask")
    return _morph(mask, kernel, False)


def opening(mask: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """Erosion then dilation: removes specks smaller than the kernel. Bool ``(V, 1, H, W)``."""
    check_masks(mask, "mask")
    return _morph(_morph(mask, kernel, False), kernel, True)


def closing(mask: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """Dilation then erosion: fills holes and gaps narrower than the kernel. Bool ``(V, 1, H, W)``."""
    check_masks(mask, "mask")
    return _morph(_morph(mask, kernel, True), kernel, False)


def _clean(mask: torch.Tensor, kernel: int) -> torch.Tensor:
    """Bool opening then closing; no shape checks."""
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"kernel must be a positive odd integer, got {kernel!r}")
    m = _morph(mask, kernel, False)
    # the opening's dilation and the closing's dilation merge into one by a (2k - 1) square
    m = _morph(m, 2 * kernel - 1, True)
    return _morph(m, kernel, False)


def clean_mask(mask: torch.Tensor, kernel: int = 3) -> torch.Tensor:
    """The silhouette clean-up: :func:`opening` then :func:`closing` with a ``kernel`` square.

    Args:
        mask: ``(V, 1, H, W)``, bool or {0, 1} (or {0, 255}).
        kernel: odd side of the square structuring element; 1 leaves the mask as is.

    Returns:
        float ``(V, 1, H, W)`` in {0, 1}.
    """
    check_masks(mask, "mask")
    return _clean(mask, kernel).float()


def mask_boundary(mask: torch.Tensor) -> torch.Tensor:
    """The inner boundary of ``mask (V, 1, H, W)``: its pixels with a 4-neighbour outside it.

    An 8-connected curve one pixel thick; the image border does not count as
    outside. Bool ``(V, 1, H, W)``.
    """
    check_masks(mask, "mask")
    m = as_bool_masks(mask)
    inner = m.clone()
    inner[..., 1:, :] &= m[..., :-1, :]
    inner[..., :-1, :] &= m[..., 1:, :]
    inner[..., :, 1:] &= m[..., :, :-1]
    inner[..., :, :-1] &= m[..., :, 1:]
    return m & ~inner


def box_around(mask: torch.Tensor, margin: int, share: float) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The box around each image's True pixels of ``mask (N, H, W)``, widened by ``margin``: one size
    ``(h, w)`` for the batch (the largest span, clamped to the image), each image's box at its own place
    (shifted into the image; an image without True pixels gets one anywhere).

    Returns the rows ``(N, h, 1)`` and columns ``(N, 1, w)`` that index it, or None when no image has a
    True pixel or the box is not smaller than ``share`` of the image (the whole image is as cheap).
    """
    N, H, W = mask.shape
    rows, cols = mask.any(-1), mask.any(-2)  # (N, H), (N, W)
    has = rows.any(-1)
    if not bool(has.any()):
        return None
    ar_h, ar_w = torch.arange(H, device=mask.device), torch.arange(W, device=mask.device)
    y0 = torch.where(rows, ar_h, H).amin(-1).clamp_max(H - 1)
    y1 = torch.where(rows, ar_h, -1).amax(-1).clamp_min(0)
    x0 = torch.where(cols, ar_w, W).amin(-1).clamp_max(W - 1)
    x1 = torch.where(cols, ar_w, -1).amax(-1).clamp_min(0)
    span = torch.stack([torch.where(has, y1 - y0, 0).amax(), torch.where(has, x1 - x0, 0).amax()]).tolist()
    h, w = min(H, span[0] + 1 + 2 * margin), min(W, span[1] + 1 + 2 * margin)
    if h * w >= share * H * W:
        return None
    ys, xs = (y0 - margin).clamp(0, H - h), (x0 - margin).clamp(0, W - w)
    return (ys[:, None] + ar_h[:h])[:, :, None], (xs[:, None] + ar_w[:w])[:, None, :]


class CleanMask(nn.Module):
    """Module form of :func:`clean_mask` (opening then closing with a ``kernel`` square)."""

    def __init__(self, kernel: int = 3) -> None:
        super().__init__()
        if not isinstance(kernel, int) or kernel < 1 or kernel % 2 == 0:
            raise ValueError(f"kernel must be a positive odd integer, got {kernel!r}")
        self.kernel = kernel

    def forward(self, mask: torch.Tensor) -> torch.Tensor:
        return clean_mask(mask, self.kernel)
