"""The observation stage: images (and masks or a background plate) -> silhouettes, edges, distance maps.

Per frame, batched over the ``V`` cameras, on the images' device (CPU or CUDA,
the same code), at a processing resolution set by ``scale`` (or ``size``):

1. resize the images to the processing resolution (:mod:`.resize`: area for
   ``1 / scale`` integer, bilinear with ``align_corners=False`` otherwise; the
   pixel-centre convention of ``Cameras.scaled(scale)``, so the caller projects
   with ``cameras.scaled(obs.scale)``);
2. silhouettes: the given masks, resized (optionally cleaned), or background
   subtraction against the plate resized likewise, then the clean-up (opening
   then closing with a ``morph_kernel`` square);
3. edges (:func:`.edges.edge_map`) and their distance map
   (:func:`.distance.distance_map`), in processing pixels, truncated at ``max_distance``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from torch import nn

from ._checks import as_bool_masks, check_choice, check_images, check_masks
from .background import BACKGROUND_METHODS, _foreground
from .distance import DISTANCE_METHODS, _METHODS as _DISTANCE, _check_max_distance
from .edges import EDGE_METHODS, EDGE_MODES, _edges
from .morphology import _clean
from .resize import processing_size, resize_images, resize_masks

__all__ = ["Observations", "observe", "ObservationModel"]


@dataclass(frozen=True)
class Observations:
    """What the scores read from one frame of ``V`` cameras, at processing resolution.

    Attributes:
        silhouette: ``(V, 1, H, W)`` float32 in {0, 1}.
        edges: ``(V, 1, H, W)`` float32 in {0, 1}.
        distance: ``(V, 1, H, W)`` float32, processing pixels to the nearest edge
            pixel, in ``[0, max_distance]``.
        scale: processing pixels per input pixel, the same along both axes
            (give it to ``Cameras.scaled``; ``w / W`` when a ``size`` was asked for).
        size: ``(W, H)`` of the maps.
        silhouette_area: ``(V,)`` float32, foreground pixels per camera.
    """

    silhouette: torch.Tensor
    edges: torch.Tensor
    distance: torch.Tensor
    scale: float
    size: tuple[int, int]
    silhouette_area: torch.Tensor

    def __post_init__(self) -> None:
        V = self.silhouette.shape[0]
        shape = (V, 1, self.size[1], self.size[0])
        for name in ("silhouette", "edges", "distance"):
            x = getattr(self, name)
            if tuple(x.shape) != shape:
                raise ValueError(f"Observations.{name} must have shape {shape}, got {tuple(x.shape)}")
        if tuple(self.silhouette_area.shape) != (V,):
            raise ValueError(f"Observations.silhouette_area must have shape ({V},), got {tuple(self.silhouette_area.shape)}")

    def __len__(self) -> int:
        return self.silhouette.shape[0]

    @property
    def device(self) -> torch.device:
        return self.silhouette.device

    def to(self, device=None) -> "Observations":
        """The same observations on ``device``."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        for k, v in kw.items():
            if isinstance(v, torch.Tensor):
                kw[k] = v.to(device)
        return Observations(**kw)


def _check_params(morph_kernel, edge_method, edges, distance_method, max_distance, background_method, band):
    if not isinstance(morph_kernel, int) or morph_kernel < 1 or morph_kernel % 2 == 0:
        raise ValueError(f"morph_kernel must be a positive odd integer, got {morph_kernel!r}")
    if not isinstance(band, int) or band < 0:
        raise ValueError(f"band must be a non-negative integer, got {band!r}")
    check_choice(edge_method, EDGE_METHODS, "edge method")
    check_choice(edges, EDGE_MODES, "edges mode")
    check_choice(distance_method, DISTANCE_METHODS, "distance method")
    check_choice(background_method, BACKGROUND_METHODS, "background subtraction method")
    return _check_max_distance(max_distance)


def observe(
    images: torch.Tensor,
    masks: torch.Tensor | None = None,
    background: torch.Tensor | None = None,
    scale: float | None = 0.5,
    size: tuple[int, int] | None = None,
    threshold: float = 0.1,
    background_method: str = "difference",
    shadow_range: tuple[float, float] = (0.5, 0.95),
    chroma_threshold: float = 0.05,
    morph_kernel: int = 3,
    clean_masks: bool = False,
    edge_method: str = "sobel",
    edge_threshold: float = 0.05,
    edges: str = "near_silhouette",
    band: int = 6,
    distance_method: str = "fast",
    max_distance: float = 30.0,
) -> Observations:
    """Silhouettes, edges and distance maps of one frame of ``V`` cameras.

    Args:
        images: ``(V, C, H, W)``, C = 1 or 3, float in [0, 1] (or uint8).
        masks: ``(V, 1, H', W')`` foreground masks (bool, float in [0, 1] as
            ``Capture.mask`` gives, or uint8 {0, 255}), usually at the input
            resolution; when given they are the silhouettes (resized to the
            processing resolution; cleaned only with ``clean_masks``).
        background: ``(V, C, H, W)`` plate at the input resolution, or already at
            the processing resolution; needed when ``masks`` is None.
        scale, size: the processing resolution: ``scale`` (processing pixels per input
            pixel), or ``size = (w, h)``, which overrides it when given.
        threshold, background_method, shadow_range, chroma_threshold: see
            :func:`.background.subtract_background` (computed at processing resolution).
        morph_kernel: odd side of the clean-up's square (1: none).
        edge_method, edge_threshold, edges, band: see :func:`.edges.edge_map`.
        distance_method, max_distance: see :func:`.distance.distance_map`;
            ``max_distance`` is in processing pixels.

    Returns:
        :class:`Observations` on the images' device.
    """
    check_images(images)
    max_distance = _check_params(morph_kernel, edge_method, edges, distance_method, max_distance, background_method, band)
    V, C, H, W = images.shape
    (w, h), scale = processing_size(W, H, None if size is not None else scale, size)
    img = resize_images(images, (w, h))
    if masks is not None:
        check_masks(masks, "masks", like=images, same_size=False)
        sil = resize_masks(masks.to(images.device), (w, h))
        if clean_masks:
            sil = _clean(sil, morph_kernel)
    elif background is not None:
        check_images(background, "background")
        if background.shape[:2] != images.shape[:2] or (
            background.shape[-2:] != images.shape[-2:] and background.shape[-2:] != (h, w)
        ):
            raise ValueError(
                f"background must have shape {(V, C, H, W)} or {(V, C, h, w)}, got {tuple(background.shape)}"
            )
        bg = resize_images(background.to(images.device), (w, h))
        fg = _foreground(img, bg, threshold, background_method, shadow_range, chroma_threshold)
        sil = _clean(fg, morph_kernel)
    else:
        raise ValueError("observe needs masks or a background plate, got neither")
    e = _edges(img, sil, edge_method, edges, edge_threshold, band)
    dist = _DISTANCE[distance_method](e, max_distance)
    silf = sil.float()
    return Observations(
        silhouette=silf,
        edges=e.float(),
        distance=dist,
        scale=scale,
        size=(w, h),
        silhouette_area=silf.sum((1, 2, 3)),
    )


class ObservationModel(nn.Module):
    """The observation stage as a module: stores and checks the settings, ``forward`` calls :func:`observe`.

    ``size = (w, h)``, when given, overrides ``scale``. The background plate
    (``(V, C, H, W)``, optional) is a non-persistent buffer, so ``.to(device)``
    moves it; its resized copy is cached per processing size and device. Set a
    new one with :meth:`set_background`. The hyperparameters are those of
    :func:`observe`; the defaults (scale 0.5, Sobel edges near the silhouette,
    the exact truncated "fast" distance, 30 px) cost about 5 ms per frame of
    four 640x480 cameras on the project's 2-core CPUs (``scripts/bench_observe.py``).

    Example::

        model = ObservationModel(scale=0.5, background=estimate_background(frames))
        obs = model(capture.frame(i, device))           # or model(images, masks)
        cams = cameras.scaled(obs.scale)                 # project into obs.* directly
    """

    def __init__(
        self,
        scale: float | None = 0.5,
        threshold: float = 0.1,
        morph_kernel: int = 3,
        edge_method: str = "sobel",
        edges: str = "near_silhouette",
        distance_method: str = "fast",
        max_distance: float = 30.0,
        background: torch.Tensor | None = None,
        *,
        size: tuple[int, int] | None = None,
        background_method: str = "difference",
        shadow_range: tuple[float, float] = (0.5, 0.95),
        chroma_threshold: float = 0.05,
        clean_masks: bool = False,
        edge_threshold: float = 0.05,
        band: int = 6,
    ) -> None:
        super().__init__()
        if size is not None:
            if len(size) != 2 or min(size) < 1:
                raise ValueError(f"size must be (w, h) with positive entries, got {tuple(size)!r}")
            scale = None  # size overrides scale
        elif scale is None:
            raise ValueError("give scale or size, got neither")
        elif not scale > 0:
            raise ValueError(f"scale must be positive, got {scale!r}")
        if not threshold >= 0:
            raise ValueError(f"threshold must be non-negative, got {threshold!r}")
        if not edge_threshold > 0:
            raise ValueError(f"edge_threshold must be positive, got {edge_threshold!r}")
        self.max_distance = _check_params(
            morph_kernel, edge_method, edges, distance_method, max_distance, background_method, band
        )
        self.scale = None if scale is None else float(scale)
        self.size = None if size is None else (int(size[0]), int(size[1]))
        self.threshold, self.morph_kernel = float(threshold), morph_kernel
        self.edge_method, self.edges, self.distance_method = edge_method, edges, distance_method
        self.background_method = background_method
        self.shadow_range, self.chroma_threshold = (float(shadow_range[0]), float(shadow_range[1])), float(chroma_threshold)
        self.clean_masks, self.edge_threshold, self.band = bool(clean_masks), float(edge_threshold), band
        self.register_buffer("background", None, persistent=False)
        self._bg_cache: tuple | None = None
        if background is not None:
            self.set_background(background)

    def set_background(self, background: torch.Tensor | None) -> None:
        """Replace the background plate ``(V, C, H, W)`` (None: masks only)."""
        if background is not None:
            check_images(background, "background")
        self.background = background
        self._bg_cache = None

    def _resized_background(self, images: torch.Tensor) -> torch.Tensor | None:
        bg = self.background
        if bg is None:
            return None
        (w, h), _ = processing_size(images.shape[-1], images.shape[-2], self.scale, self.size)
        key = (bg.data_ptr(), tuple(bg.shape), images.device, (w, h), tuple(images.shape[-2:]))
        if self._bg_cache is None or self._bg_cache[0] != key:
            if bg.shape[-2:] == images.shape[-2:]:
                small = resize_images(bg.to(images.device), (w, h))
            else:
                small = bg.to(images.device)  # already at processing size, or observe() reports the mismatch
            self._bg_cache = (key, small)
        return self._bg_cache[1]

    def forward(self, images: torch.Tensor, masks: torch.Tensor | None = None) -> Observations:
        """``images (V, C, H, W)``, optional ``masks (V, 1, H, W)`` -> :class:`Observations`."""
        check_images(images)
        return observe(
            images,
            masks,
            self._resized_background(images) if masks is None else None,
            scale=self.scale,
            size=self.size,
            threshold=self.threshold,
            background_method=self.background_method,
            shadow_range=self.shadow_range,
            chroma_threshold=self.chroma_threshold,
            morph_kernel=self.morph_kernel,
            clean_masks=self.clean_masks,
            edge_method=self.edge_method,
            edge_threshold=self.edge_threshold,
            edges=self.edges,
            band=self.band,
            distance_method=self.distance_method,
            max_distance=self.max_distance,
        )

    def extra_repr(self) -> str:
        res = f"scale={self.scale}" if self.scale is not None else f"size={self.size}"
        return (
            f"{res}, threshold={self.threshold}, morph_kernel={self.morph_kernel}, edge_method={self.edge_method!r}, "
            f"edges={self.edges!r}, distance_method={self.distance_method!r}, max_distance={self.max_distance}"
        )
