"""Resizing to the processing resolution, with the pixel-centre convention of :meth:`Cameras.scaled`.

An image resized by ``scale`` maps input pixel ``u`` to ``(u + 0.5) * scale - 0.5``
(pixel (0, 0) is the centre of the top-left pixel, see :mod:`mocap_torch.cameras`),
which is what ``Cameras.scaled(scale)`` does to the camera matrices. Both resizing
modes used here follow it:

- ``1 / scale`` an integer (0.5, 0.25, 1/3): ``interpolate(mode="area")``, i.e. the mean
  of each ``k x k`` block, whose centre is at ``k * j + (k - 1) / 2``;
- any other factor: ``interpolate(mode="bilinear", align_corners=False)``
  (antialiased when shrinking), whose sample positions are ``(j + 0.5) / scale - 0.5``
  (the antialiasing filter's discrete weights are not quite symmetric about them:
  on a linear ramp the result is off by at most about 0.02 input pixels).

So the caller scales the intrinsics with ``cameras.scaled(obs.scale)`` and projects
into the processing-resolution maps directly.

A rig that mixes cameras (:func:`resize_rig`) has its images padded at the right
and bottom to one batch; each camera is resized on its own part, by the same
scale, and the results padded likewise, so that no padding is blended into an
image's last pixels.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ._checks import as_bool_masks, as_float_images, check_images, check_masks

__all__ = ["processing_size", "resize_images", "resize_masks", "resize_rig", "size_groups"]


def processing_size(
    width: int, height: int, scale: float | None = None, size: tuple[int, int] | None = None
) -> tuple[tuple[int, int], float]:
    """The processing size ``(w, h)`` and scale for an input of ``width x height``.

    Exactly one of ``scale`` (processing pixels per input pixel) and ``size``
    (``(w, h)``) is given. The scale must be the same along both axes, and the
    processing size ``(width * scale, height * scale)`` must be whole numbers, so
    that ``Cameras.scaled(scale)`` describes the resized images exactly.

    Raises:
        ValueError: both or neither given, a non-positive scale, a size that
            changes the aspect ratio or a scale that gives a fractional size.
    """
    if (scale is None) == (size is None):
        raise ValueError(f"give exactly one of scale and size, got scale={scale!r}, size={size!r}")
    if size is not None:
        if len(size) != 2 or min(size) < 1:
            raise ValueError(f"size must be (w, h) with positive entries, got {tuple(size)!r}")
        w, h = int(size[0]), int(size[1])
        scale = w / width
        if abs(height * scale - h) > 1e-6 * height:
            raise ValueError(
                f"size must keep the aspect ratio of the {width}x{height} input (one scale for both axes), got {(w, h)}"
            )
        return (w, h), float(scale)
    scale = float(scale)
    if not (scale > 0 and math.isfinite(scale)):
        raise ValueError(f"scale must be positive and finite, got {scale!r}")
    w, h = width * scale, height * scale
    if abs(w - round(w)) > 1e-6 * width or abs(h - round(h)) > 1e-6 * height:
        raise ValueError(
            f"scale must give a whole processing size for a {width}x{height} input, got scale={scale} -> {w}x{h}"
        )
    return (int(round(w)), int(round(h))), scale


def _integer_factor(in_size: int, out_size: int) -> int | None:
    return in_size // out_size if out_size * (in_size // out_size) == in_size else None


def _block_mean(x: torch.Tensor, k: int) -> torch.Tensor:
    """Mean of each ``k x k`` block, as strided sums (several times faster than ``avg_pool2d`` on CPU)."""
    a = x[..., 0::k]
    for i in range(1, k):
        a = a + x[..., i::k]
    b = a[..., 0::k, :]
    for i in range(1, k):
        b = b + a[..., i::k, :]
    return b.mul_(1.0 / (k * k))


def resize_images(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize images ``(V, C, H, W)`` to ``size = (w, h)``; floating point in [0, 1] out.

    Area (block mean, equal to ``interpolate(mode="area")``) for integer shrink factors, bilinear with
    ``align_corners=False`` otherwise (see the module docstring). Same size: returned as is.
    """
    check_images(images, "images", channels=range(1, 1 << 16))
    x = as_float_images(images)
    w, h = size
    H, W = x.shape[-2:]
    if (w, h) == (W, H):
        return x
    kx, ky = _integer_factor(W, w), _integer_factor(H, h)
    if kx is not None and kx == ky:
        return _block_mean(x, kx) if kx > 1 else x
    return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=(w < W))


def resize_masks(masks: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize masks ``(V, 1, H, W)`` to ``size``: bool ``(V, 1, h, w)``.

    Masks may be bool, floating point in [0, 1] (as ``Capture.mask`` gives) or
    8-bit {0, 255} (as the PNG files hold). The mask is resized as a [0, 1] image
    (see :func:`resize_images`) and thresholded at 0.5: a processing pixel is
    foreground when at least half of what it covers is.
    """
    check_masks(masks)
    if tuple(masks.shape[-2:]) == (size[1], size[0]):
        return as_bool_masks(masks)
    return resize_images(masks.float() if masks.dtype == torch.bool else masks, size) >= 0.5


def size_groups(sizes) -> dict[tuple[int, int], list[int]]:
    """The cameras of each image size: ``{(w, h): [v, ...]}`` from ``sizes`` ``(V, 2)`` (a tensor or pairs)."""
    if isinstance(sizes, torch.Tensor):
        sizes = sizes.round().long().tolist()
    groups: dict[tuple[int, int], list[int]] = {}
    for v, (w, h) in enumerate(sizes):
        groups.setdefault((int(w), int(h)), []).append(v)
    return groups


def resize_rig(images: torch.Tensor, sizes, scale: float, fill: float = 0.0) -> torch.Tensor:
    """Resize a padded batch ``(V, C, H, W)`` whose camera ``v`` fills its top-left ``sizes[v] = (w, h)`` by ``scale``.

    Each camera's part is resized on its own (:func:`resize_images`) and the
    results padded at the right and bottom with ``fill`` to the batch's size
    at that scale (:func:`processing_size`, which must be whole, as each camera's).
    """
    check_images(images, "images", channels=range(1, 1 << 16))
    V, C, H, W = images.shape
    (wc, hc), scale = processing_size(W, H, scale=scale)
    groups = size_groups(sizes)
    if len(groups) == 1 and next(iter(groups)) == (W, H):
        return resize_images(images, (wc, hc))
    out = torch.full((V, C, hc, wc), float(fill), dtype=torch.float32 if not images.is_floating_point() else images.dtype, device=images.device)
    for (w, h), idx in groups.items():
        size, _ = processing_size(w, h, scale=scale)
        small = resize_images(images[idx, :, :h, :w], size)
        out[idx, :, : size[1], : size[0]] = small
    return out
