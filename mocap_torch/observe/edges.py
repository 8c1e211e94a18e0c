"""Edge images ``(V, 1, H, W)`` from the images and, optionally, the silhouettes.

Detectors (``method``):

- ``"sobel"``: the Sobel gradient (normalised: a ramp of slope ``s`` per pixel gives
  ``s``, a step of contrast ``c`` about ``c / 2``), thinned by a cheap
  non-maximum suppression along the dominant gradient axis, thresholded at
  ``threshold``. Shifted slices only, so it is the same few elementwise passes on
  CPU and CUDA.
- ``"canny"``: :func:`kornia.filters.canny` (Gaussian 5x5, sigma 1, full
  non-maximum suppression, hysteresis) with ``low = 5 * threshold`` and
  ``high = 10 * threshold``: kornia's unnormalised Sobel after its blur gives a
  step of contrast ``c`` about ``2.6 c`` against ``c / 2`` here, so a step passes
  the low threshold at the same contrast as with ``"sobel"``, and the strong
  threshold at twice it.

Which edges are kept (``edges``):

- ``"image"``: the image edges anywhere;
- ``"silhouette"``: the silhouette's own boundary (:func:`mask_boundary`), no image edges;
- ``"near_silhouette"``: the image edges inside the silhouette dilated by ``band``
  pixels (so the internal edges of the body, between limbs and torso, are kept
  and the furniture's away from the subject are not), plus the silhouette boundary.

Colour images are turned to grey with the Rec. 601 weights (0.299, 0.587, 0.114).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ._checks import as_bool_masks, as_float_images, check_choice, check_images, check_masks
from .morphology import _morph, box_around, mask_boundary

__all__ = ["to_grey", "sobel_gradient", "edge_map", "EdgeMap", "EDGE_METHODS", "EDGE_MODES"]

EDGE_METHODS = ("sobel", "canny")
EDGE_MODES = ("image", "silhouette", "near_silhouette")


def to_grey(images: torch.Tensor) -> torch.Tensor:
    """``(V, 1|3, H, W)`` -> grey ``(V, 1, H, W)``, float in [0, 1]."""
    check_images(images)
    x = as_float_images(images)
    if x.shape[1] == 1:
        return x
    w = torch.tensor([0.299, 0.587, 0.114], dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x * w).sum(1, keepdim=True)


def _sobel_raw(grey: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unnormalised Sobel ``(gx, gy)`` (8 times the normalised one), replicate border; no checks."""
    p = F.pad(grey, (1, 1, 1, 1), mode="replicate")
    dx = p[..., 2:] - p[..., :-2]  # (H + 2, W)
    gx = dx[..., :-2, :] + dx[..., 2:, :]
    gx.add_(dx[..., 1:-1, :], alpha=2.0)
    sy = p[..., :-2] + p[..., 2:]
    sy.add_(p[..., 1:-1], alpha=2.0)
    gy = sy[..., 2:, :] - sy[..., :-2, :]
    return gx, gy


def sobel_gradient(grey: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised Sobel gradient ``(gx, gy)`` of ``grey (V, 1, H, W)``, replicate border, each ``(V, 1, H, W)``.

    Normalised: a ramp of slope ``s`` per pixel gives ``s``.
    """
    check_masks(grey, "grey")
    gx, gy = _sobel_raw(grey)
    return gx.mul_(0.125), gy.mul_(0.125)


def _sobel_edges(grey: torch.Tensor, threshold: float) -> torch.Tensor:
    # float compares and torch.where are slow on CPU, bool logic and min/max are not: the pixel is kept when
    # its squared magnitude is above the threshold and a ridge along the dominant gradient axis, i.e.
    # strictly above its left (upper) neighbour and at least its right (lower) one, as in OpenCV's Canny.
    gx, gy = _sobel_raw(grey)
    mag = gx * gx
    mag.addcmul_(gy, gy)
    m = F.pad(mag, (1, 1, 1, 1))
    ms = m * (1.0 - 1e-6)  # "at least" as "strictly above a hair less"
    c = m[..., 1:-1, 1:-1]
    t2 = (8.0 * threshold) ** 2
    nx = torch.maximum(m[..., 1:-1, :-2], ms[..., 1:-1, 2:]).clamp_min_(t2)
    ny = torch.maximum(m[..., :-2, 1:-1], ms[..., 2:, 1:-1]).clamp_min_(t2)
    along_x = gx.abs_() >= gy.abs_()
    return (along_x & (c > nx)) | (~along_x & (c > ny))


def _canny_edges(grey: torch.Tensor, threshold: float) -> torch.Tensor:
    import kornia

    _, e = kornia.filters.canny(grey, low_threshold=5.0 * threshold, high_threshold=10.0 * threshold)
    return e > 0.5


def _edges(
    images: torch.Tensor, silhouette: torch.Tensor | None, method: str, edges: str, threshold: float, band: int, use_native: bool = True
) -> torch.Tensor:
    """Bool ``(V, 1, H, W)``; no checks. ``use_native=False``: the tensor path even where the C library could compute them."""
    if edges == "silhouette":
        return mask_boundary(silhouette)
    if edges == "near_silhouette":
        sil = as_bool_masks(silhouette)
        if method == "sobel" and use_native:
            from ..scores import native  # the C library of the lattice kernel: on the CPU, the same booleans, several times faster

            if native.supports_images(images):
                return native.sobel_near_native(images, sil, threshold, band)
        # only edges near the silhouette are kept: computed on the box around it with band + 2 px more (one
        # size for the batch, each image's at its place), where the dilation, the boundary, each pixel's
        # gradient and its neighbours' are those of the whole image: the same edges, a fraction of the work
        box = box_around(sil[:, 0], band + 2, 0.6) if method == "sobel" else None
        if box is not None:
            ri, ci = box
            n = torch.arange(images.shape[0], device=images.device)[:, None, None]
            s_part = sil[:, 0][n, ri, ci][:, None]
            grey = to_grey(images[n[..., None], torch.arange(images.shape[1], device=images.device)[:, None, None], ri[:, None], ci[:, None]])
            e = torch.zeros(sil.shape, dtype=torch.bool, device=sil.device)
            e[:, 0][n, ri, ci] = ((_sobel_edges(grey, threshold) & _morph(s_part, 2 * band + 1, True)) | mask_boundary(s_part))[:, 0]
            return e
    grey = to_grey(images)
    e = _sobel_edges(grey, threshold) if method == "sobel" else _canny_edges(grey, threshold)
    if edges == "near_silhouette":
        e = (e & _morph(sil, 2 * band + 1, True)) | mask_boundary(sil)
    return e


def edge_map(
    images: torch.Tensor,
    silhouette: torch.Tensor | None = None,
    method: str = "sobel",
    edges: str = "image",
    threshold: float = 0.05,
    band: int = 6,
) -> torch.Tensor:
    """The edge image of ``images`` (see the module docstring for ``method`` and ``edges``).

    Args:
        images: ``(V, C, H, W)``, C = 1 or 3, in [0, 1].
        silhouette: ``(V, 1, H, W)`` in {0, 1}; needed unless ``edges="image"``.
        threshold: gradient threshold in intensity per pixel (see the module docstring).
        band: half-width in pixels of the band around the silhouette for ``"near_silhouette"``.

    Returns:
        float ``(V, 1, H, W)`` in {0, 1}.
    """
    check_images(images)
    check_choice(method, EDGE_METHODS, "edge method")
    check_choice(edges, EDGE_MODES, "edges mode")
    if edges != "image":
        if silhouette is None:
            raise ValueError(f"edges={edges!r} needs the silhouette, got None")
        check_masks(silhouette, "silhouette", like=images)
    if band < 0:
        raise ValueError(f"band must be non-negative, got {band!r}")
    return _edges(images, silhouette, method, edges, threshold, band).float()


class EdgeMap(nn.Module):
    """Module form of :func:`edge_map`."""

    def __init__(self, method: str = "sobel", edges: str = "image", threshold: float = 0.05, band: int = 6) -> None:
        super().__init__()
        check_choice(method, EDGE_METHODS, "edge method")
        check_choice(edges, EDGE_MODES, "edges mode")
        if not threshold > 0:
            raise ValueError(f"threshold must be positive, got {threshold!r}")
        if not isinstance(band, int) or band < 0:
            raise ValueError(f"band must be a non-negative integer, got {band!r}")
        self.method, self.edges, self.threshold, self.band = method, edges, float(threshold), band

    def forward(self, images: torch.Tensor, silhouette: torch.Tensor | None = None) -> torch.Tensor:
        return edge_map(images, silhouette, self.method, self.edges, self.threshold, self.band)
