"""Background subtraction against a plate, and the plate's estimate from the frames.

Images and plates are ``(V, C, H, W)`` floating point in [0, 1] (8-bit integers
are divided by 255), ``C`` = 1 (grey) or 3 (colour), compared at whatever
resolution they are given (the observation model resizes both first).
"""

from __future__ import annotations


import torch
from torch import nn

from ..errors import CaptureError
from ._checks import as_float_images, check_choice, check_images
from .resize import resize_images, resize_rig

__all__ = ["subtract_background", "estimate_background", "estimate_capture_background", "BackgroundSubtraction", "BACKGROUND_METHODS"]

BACKGROUND_METHODS = ("difference", "shadow")


def _check_plate(images: torch.Tensor, background: torch.Tensor) -> None:
    check_images(images, "images")
    check_images(background, "background")
    if background.shape != images.shape:
        raise ValueError(f"background must have the images' shape {tuple(images.shape)}, got {tuple(background.shape)}")


def _foreground(
    images: torch.Tensor,
    background: torch.Tensor,
    threshold: float,
    method: str,
    shadow_range: tuple[float, float],
    chroma_threshold: float,
) -> torch.Tensor:
    """Bool ``(V, 1, H, W)``; no checks."""
    x, b = as_float_images(images), as_float_images(background).to(images.device)
    diff = (x - b).abs_()
    fg = (diff if diff.shape[1] == 1 else diff.amax(1, keepdim=True)) > threshold
    if method == "shadow":
        lo, hi = shadow_range
        if x.shape[1] == 1:  # grey: only the brightness ratio
            alpha = x / b.clamp_min(1e-6)
            shadow = (alpha >= lo) & (alpha <= hi)
        else:
            bb = (b * b).sum(1, keepdim=True)
            alpha = (x * b).sum(1, keepdim=True) / bb.clamp_min(1e-6)
            r = x - alpha * b
            # chromaticity distortion |I - alpha B| / (alpha |B|) <= chroma_threshold, squared
            cd2 = (r * r).sum(1, keepdim=True)
            shadow = (alpha >= lo) & (alpha <= hi) & (cd2 <= (chroma_threshold * chroma_threshold) * alpha * alpha * bb)
        fg &= ~shadow
    return fg


def subtract_background(
    images: torch.Tensor,
    background: torch.Tensor,
    threshold: float = 0.1,
    method: str = "difference",
    shadow_range: tuple[float, float] = (0.5, 0.95),
    chroma_threshold: float = 0.05,
) -> torch.Tensor:
    """Foreground masks by comparing each pixel with the background plate.

    - ``"difference"``: foreground where the largest absolute channel difference
      ``max_c |I_c - B_c|`` exceeds ``threshold``.
    - ``"shadow"``: the same, less the pixels that look like the plate in shadow
      (after Horprasert et al.): brightness ratio ``alpha = <I, B> / |B|^2`` within
      ``shadow_range`` (darker than the plate, not black) and chromaticity
      distortion ``|I - alpha B| / (alpha |B|)`` at most ``chroma_threshold``. On grey
      images the chromaticity test always passes, so a pixel darker than the
      plate by a ratio within ``shadow_range`` is background.

    Args:
        images: ``(V, C, H, W)``, C = 1 or 3.
        background: ``(V, C, H, W)``, the same shape.
        threshold: difference threshold, in the [0, 1] intensity units.

    Returns:
        float ``(V, 1, H, W)`` in {0, 1}.
    """
    _check_plate(images, background)
    check_choice(method, BACKGROUND_METHODS, "background subtraction method")
    return _foreground(images, background, threshold, method, shadow_range, chroma_threshold).float()


class BackgroundSubtraction(nn.Module):
    """Module form of :func:`subtract_background`; the plate is given to ``forward``."""

    def __init__(
        self,
        threshold: float = 0.1,
        method: str = "difference",
        shadow_range: tuple[float, float] = (0.5, 0.95),
        chroma_threshold: float = 0.05,
    ) -> None:
        super().__init__()
        check_choice(method, BACKGROUND_METHODS, "background subtraction method")
        if not threshold >= 0:
            raise ValueError(f"threshold must be non-negative, got {threshold!r}")
        if not 0 <= shadow_range[0] <= shadow_range[1]:
            raise ValueError(f"shadow_range must be (lo, hi) with 0 <= lo <= hi, got {tuple(shadow_range)!r}")
        self.threshold, self.method = float(threshold), method
        self.shadow_range, self.chroma_threshold = (float(shadow_range[0]), float(shadow_range[1])), float(chroma_threshold)

    def forward(self, images: torch.Tensor, background: torch.Tensor) -> torch.Tensor:
        return subtract_background(images, background, self.threshold, self.method, self.shadow_range, self.chroma_threshold)


def estimate_background(frames, samples: int = 25) -> torch.Tensor:
    """The background plate as the per-pixel temporal median of frames sampled across the sequence.

    Args:
        frames: a tensor ``(F, V, C, H, W)``, or an iterable of ``(V, C, H, W)``
            tensors (or of objects with an ``images`` attribute, such as the
            ``FrameBatch`` items of ``Capture.frames()``).
        samples: how many frames to take. From a tensor or a sized sequence,
            ``samples`` frames evenly spaced from the first to the last; from an
            unsized iterator, every ``stride``-th frame, the stride doubling
            whenever ``2 * samples`` are held, so that between ``samples`` and
            ``2 * samples`` frames spread over the whole sequence are kept.

    Returns:
        ``(V, C, H, W)``, the input's dtype and device (float in [0, 1] for 8-bit input).
        Where fewer than half the sampled frames show the background at a pixel
        (a subject standing still), the median shows the subject.
    """
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples!r}")
    if isinstance(frames, torch.Tensor):
        if frames.ndim != 5 or frames.shape[2] not in (1, 3) or frames.shape[0] < 1:
            raise ValueError(f"frames must have shape (F, V, 1|3, H, W), got {tuple(frames.shape)}")
        n = frames.shape[0]
        idx = torch.linspace(0, n - 1, min(samples, n)).round().long().unique()
        stack = as_float_images(frames[idx.to(frames.device)])
        return stack.median(dim=0).values

    def unwrap(f):
        f = getattr(f, "images", f)
        check_images(f, "each frame")
        return f

    if hasattr(frames, "__len__") and hasattr(frames, "__getitem__"):
        n = len(frames)
        if n < 1:
            raise ValueError("frames must hold at least one frame, got an empty sequence")
        idx = torch.linspace(0, n - 1, min(samples, n)).round().long().unique().tolist()
        kept = [unwrap(frames[i]) for i in idx]
    else:
        kept, stride, count = [], 1, 0
        for f in frames:
            if count % stride == 0:
                kept.append(unwrap(f))
                if len(kept) >= 2 * samples:
                    kept = kept[::2]
                    stride *= 2
            count += 1
        if not kept:
            raise ValueError("frames must hold at least one frame, got an empty iterator")
    shape = kept[0].shape
    for f in kept:
        if f.shape != shape:
            raise ValueError(f"every frame must have the shape {tuple(shape)} of the first, got {tuple(f.shape)}")
    return as_float_images(torch.stack(kept)).median(dim=0).values


def estimate_capture_background(capture, size: tuple[int, int], samples: int = 25, device=None, reduce: int = 1) -> torch.Tensor:
    """The plate of every camera of a capture that has none, estimated from its frames: ``(V, C, h, w)``.

    The estimate samples ``samples`` frames across the capture (evenly, first
    to last), each shrunk at once to the processing size ``size = (w, h)`` and
    kept as 8 bits, so a long high-resolution video costs a few frames' memory;
    per camera only the frames it has (present, not blank) are used, and the
    plate is their temporal median (:func:`estimate_background`), at the
    processing resolution (which the observation model takes as it is).

    Args:
        capture: a :class:`~mocap_torch.capture.Capture`.
        reduce: the frames read shrunk so (``Capture.read``), as the tracker reads them.

    A rig that mixes cameras gets each camera's plate at its own processing size,
    padded at the right and bottom to ``size`` (as its frames are).

    Raises:
        CaptureError: a camera has no usable frame among those sampled.
    """
    n = capture.n_frames
    W, H = capture.image_size[0] // reduce, capture.image_size[1] // reduce
    sizes = [(w // reduce, h // reduce) for w, h in getattr(capture, "image_sizes", [capture.image_size] * len(capture.camera_names))]
    mixed = len(set(sizes)) > 1
    kw = {"reduce": reduce} if reduce != 1 else {}
    k = max(1, min(int(samples), n))
    idx = sorted(set(torch.linspace(0, n - 1, k, dtype=torch.float64).round().long().tolist()))
    V = len(capture.camera_names)
    kept: list[list[torch.Tensor]] = [[] for _ in range(V)]
    for i in idx:
        b = capture.read(i, device=device, masks=False, **kw)
        small = resize_rig(b.images, sizes, size[0] / W) if mixed else resize_images(b.images, size)
        small = (small * 255.0).round_().clamp_(0, 255).to(torch.uint8)
        for v in range(V):
            if bool(b.present[v]):
                kept[v].append(small[v])
        del b, small
    plates = []
    for v, name in enumerate(capture.camera_names):
        if not kept[v]:
            raise CaptureError(capture.image_path(v, 0) or capture.root, f"camera {name!r} has no usable frame among the {len(idx)} sampled for its background")
        plates.append(estimate_background(torch.stack(kept[v])[:, None])[0])
    return torch.stack(plates)
