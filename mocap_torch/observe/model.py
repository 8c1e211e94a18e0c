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

A rig that mixes cameras gives its frames padded at the right and bottom to
one batch (``Capture.image_sizes``) and the cameras' sizes as ``sizes``: each
camera is then processed on its own part, at the one scale of the batch (so
that a processing pixel, ``max_distance`` and the scores' temperatures mean the
same in every camera), and its maps padded likewise with what a model point
off the image reads: silhouette and edges 0, distance ``max_distance``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields

import torch
from torch import nn

from .._checks import check_positive, check_range
from ._checks import as_bool_masks, check_choice, check_images, check_masks
from .background import BACKGROUND_METHODS, _foreground
from .distance import DISTANCE_METHODS, _METHODS as _DISTANCE, _check_max_distance
from .edges import EDGE_METHODS, EDGE_MODES, _edges
from .morphology import _clean
from .resize import processing_size, resize_images, resize_masks, resize_rig, size_groups

__all__ = ["Observations", "observe", "ObservationModel", "ObserveSettings"]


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


BACKGROUND_SAMPLES = 25


@dataclass(frozen=True)
class ObserveSettings:
    """The observation stage's settings (the hyperparameters of :func:`observe`), checked once here.

    Attributes:
        scale: processing pixels per input pixel (at most 1); ``size = (w, h)``,
            when given, overrides it.
        max_side: with ``scale``, the longest side of the processing maps in
            processing pixels at most: a larger input has its scale halved until
            it fits (a 1088x1920 video at 0.5 is processed at 0.25, 272x480); None:
            the scale as given. The default leaves 640x480 and 1280x720 cameras at 0.5.
        threshold, background_method, shadow_range, chroma_threshold: see
            :func:`.background.subtract_background`.
        morph_kernel: odd side of the clean-up's square (1: none).
        clean_masks: clean given masks too (they are taken as they are otherwise).
        edge_method, edge_threshold, edges, band: see :func:`.edges.edge_map`.
        distance_method, max_distance: see :func:`.distance.distance_map`
            (``max_distance`` in processing pixels).
        background_samples: frames sampled across the capture when its
            background is estimated (:func:`.background.estimate_capture_background`).
    """

    scale: float | None = 0.5
    size: tuple[int, int] | None = None
    max_side: int | None = 640
    threshold: float = 0.1
    background_method: str = "difference"
    shadow_range: tuple[float, float] = (0.5, 0.95)
    chroma_threshold: float = 0.05
    morph_kernel: int = 3
    clean_masks: bool = False
    edge_method: str = "sobel"
    edge_threshold: float = 0.05
    edges: str = "near_silhouette"
    band: int = 6
    distance_method: str = "fast"
    max_distance: float = 30.0
    background_samples: int = BACKGROUND_SAMPLES

    def __post_init__(self) -> None:
        if self.size is not None:
            if len(self.size) != 2 or min(self.size) < 1:
                raise ValueError(f"size must be (w, h) with positive entries, got {tuple(self.size)!r}")
            object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))
        elif self.scale is None:
            raise ValueError("give scale or size, got neither")
        else:
            check_range(self.scale, 0.0, 1.0, "scale", lo_open=True)
        if self.max_side is not None:
            check_positive(self.max_side, "max_side", integer=True)
        if not self.threshold >= 0:
            raise ValueError(f"threshold must be non-negative, got {self.threshold!r}")
        if not 0 <= self.shadow_range[0] <= self.shadow_range[1]:
            raise ValueError(f"shadow_range must be (lo, hi) with 0 <= lo <= hi, got {tuple(self.shadow_range)!r}")
        object.__setattr__(self, "shadow_range", (float(self.shadow_range[0]), float(self.shadow_range[1])))
        if not isinstance(self.morph_kernel, int) or self.morph_kernel < 1 or self.morph_kernel % 2 == 0:
            raise ValueError(f"morph_kernel must be a positive odd integer, got {self.morph_kernel!r}")
        if not isinstance(self.band, int) or self.band < 0:
            raise ValueError(f"band must be a non-negative integer, got {self.band!r}")
        check_positive(self.edge_threshold, "edge_threshold")
        check_choice(self.edge_method, EDGE_METHODS, "edge_method")
        check_choice(self.edges, EDGE_MODES, "edges")
        check_choice(self.distance_method, DISTANCE_METHODS, "distance_method")
        check_choice(self.background_method, BACKGROUND_METHODS, "background_method")
        object.__setattr__(self, "max_distance", _check_max_distance(self.max_distance))
        check_positive(self.background_samples, "background_samples", integer=True)

    def resolution(self, width: int, height: int) -> tuple[tuple[int, int], float]:
        """The processing size ``(w, h)`` and scale for ``width x height`` input (:func:`.resize.processing_size`)."""
        if self.size is not None:
            return processing_size(width, height, None, self.size)
        return processing_size(width, height, self.rig_scale([(width, height)]))

    def rig_scale(self, sizes) -> float:
        """The one processing scale of cameras of ``sizes`` ``[(w, h), ...]`` (the batch's, padded, first when they differ).

        ``size`` gives it relative to the largest width; else ``scale``, halved while
        the largest side exceeds ``max_side`` and every camera's size stays whole.

        Raises:
            ValueError: a camera whose processing size at that scale is fractional (naming it by its size).
        """
        sizes = [(int(w), int(h)) for w, h in sizes]
        W, H = max(w for w, _ in sizes), max(h for _, h in sizes)
        if self.size is not None:
            _, scale = processing_size(W, H, None, self.size)
        else:
            scale = float(self.scale)
            whole = lambda k: all(abs(n * k - round(n * k)) <= 1e-6 * n for wh in sizes for n in wh)  # noqa: E731
            while self.max_side is not None and max(W, H) * scale > self.max_side and whole(scale / 2) and whole(scale):
                scale /= 2
        for w, h in sizes:
            processing_size(w, h, scale)
        return scale


def observe(
    images: torch.Tensor,
    masks: torch.Tensor | None = None,
    background: torch.Tensor | None = None,
    settings: ObserveSettings | None = None,
    sizes=None,
    **overrides,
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
        settings: an :class:`ObserveSettings` (defaults when None); keyword
            ``overrides`` replace its fields (``scale=``, ``edges=``, ...).
        sizes: ``(V, 2)`` each camera's ``(w, h)``, where a rig mixes cameras and
            the images are padded (see the module docstring); None: all ``(W, H)``.
            The masks and plate are then at the images' size (padded likewise),
            or the plate at the processing size (padded at the processing scale).

    Returns:
        :class:`Observations` on the images' device.
    """
    settings = settings if settings is not None else ObserveSettings()
    s = dataclasses.replace(settings, **overrides) if overrides else settings
    if _mixed(images, sizes):
        return _observe_rig(images, masks, background, s, sizes)
    return _observe(images, masks, background, s)


def _mixed(images: torch.Tensor, sizes) -> bool:
    """Whether ``sizes`` says that the cameras of ``images`` differ from the batch's size."""
    if sizes is None:
        return False
    groups = size_groups(sizes)
    return not (len(groups) == 1 and next(iter(groups)) == (images.shape[-1], images.shape[-2]))


def _observe_rig(images: torch.Tensor, masks, background, s: ObserveSettings, sizes) -> Observations:
    """:func:`observe` of a padded batch of cameras of ``sizes``: each size on its own, at one scale, padded back."""
    check_images(images)
    V, C, H, W = images.shape
    groups = size_groups(sizes)
    if len(sizes) != V or any(w > W or h > H for w, h in groups):
        raise ValueError(f"sizes must give {V} cameras' (w, h) within the images' {W}x{H}, got {list(groups)}")
    scale = s.rig_scale([(W, H), *groups])
    (wc, hc), _ = processing_size(W, H, scale)
    one = dataclasses.replace(s, scale=scale, size=None, max_side=None)
    dev = images.device
    if masks is not None:
        check_masks(masks, "masks", like=images, same_size=False)
        if tuple(masks.shape[-2:]) not in ((H, W), (hc, wc)):
            raise ValueError(f"masks must be {W}x{H} (the images') or {wc}x{hc} (processed) for a mixed rig, got {tuple(masks.shape)}")
    if background is not None:
        check_images(background, "background")
        if background.shape[:2] != images.shape[:2] or tuple(background.shape[-2:]) not in ((H, W), (hc, wc)):
            raise ValueError(f"background must have shape {(V, C, H, W)} or {(V, C, hc, wc)}, got {tuple(background.shape)}")
    sil = torch.zeros((V, 1, hc, wc), dtype=torch.float32, device=dev)
    edges = torch.zeros_like(sil)
    dist = torch.full_like(sil, s.max_distance)
    area = torch.zeros(V, dtype=torch.float32, device=dev)

    def part(x, w, h, pw, ph, idx):
        if x is None:
            return None
        x = x.to(dev)
        return x[idx, :, :h, :w] if tuple(x.shape[-2:]) == (H, W) else x[idx, :, :ph, :pw]

    for (w, h), idx in groups.items():
        (pw, ph), _ = processing_size(w, h, scale)
        o = _observe(images[idx, :, :h, :w], part(masks, w, h, pw, ph, idx), None if masks is not None else part(background, w, h, pw, ph, idx), one)
        for j, v in enumerate(idx):
            sil[v, :, :ph, :pw] = o.silhouette[j]
            edges[v, :, :ph, :pw] = o.edges[j]
            dist[v, :, :ph, :pw] = o.distance[j]
            area[v] = o.silhouette_area[j]
    return Observations(silhouette=sil, edges=edges, distance=dist, scale=scale, size=(wc, hc), silhouette_area=area)


def _observe(images: torch.Tensor, masks, background, s: ObserveSettings) -> Observations:
    """:func:`observe` with checked settings."""
    check_images(images)
    V, C, H, W = images.shape
    (w, h), scale = s.resolution(W, H)
    img = resize_images(images, (w, h))
    if masks is not None:
        check_masks(masks, "masks", like=images, same_size=False)
        sil = resize_masks(masks.to(images.device), (w, h))
        if s.clean_masks:
            sil = _clean(sil, s.morph_kernel)
    elif background is not None:
        check_images(background, "background")
        if background.shape[:2] != images.shape[:2] or (
            background.shape[-2:] != images.shape[-2:] and background.shape[-2:] != (h, w)
        ):
            raise ValueError(
                f"background must have shape {(V, C, H, W)} or {(V, C, h, w)}, got {tuple(background.shape)}"
            )
        bg = resize_images(background.to(images.device), (w, h))
        fg = _foreground(img, bg, s.threshold, s.background_method, s.shadow_range, s.chroma_threshold)
        sil = _clean(fg, s.morph_kernel)
    else:
        raise ValueError("observe needs masks or a background plate, got neither")
    e = _edges(img, sil, s.edge_method, s.edges, s.edge_threshold, s.band)
    dist = _DISTANCE[s.distance_method](e, s.max_distance)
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
    """The observation stage as a module: holds an :class:`ObserveSettings` and a plate, ``forward`` calls :func:`observe`.

    Args:
        settings: the settings (defaults when None); keyword ``overrides``
            replace its fields, e.g. ``ObservationModel(scale=0.5, edges="image")``.
        background: the plate ``(V, C, H, W)``, optional: a non-persistent
            buffer, so ``.to(device)`` moves it; its resized copy is cached per
            processing size and device. Set a new one with :meth:`set_background`.

    The defaults (scale 0.5, Sobel edges near the silhouette, the exact
    truncated "fast" distance, 30 px) cost about 5 ms per frame of four
    640x480 cameras on the project's 2-core CPUs (``scripts/bench_observe.py``).

    Example::

        model = ObservationModel(scale=0.5, background=estimate_background(frames))
        obs = model(capture.frame(i, device))           # or model(images, masks)
        cams = cameras.scaled(obs.scale)                 # project into obs.* directly
    """

    def __init__(self, settings: ObserveSettings | None = None, background: torch.Tensor | None = None, **overrides) -> None:
        super().__init__()
        settings = settings if settings is not None else ObserveSettings()
        self.settings = dataclasses.replace(settings, **overrides) if overrides else settings
        self.register_buffer("background", None, persistent=False)
        self._bg_cache: tuple | None = None
        if background is not None:
            self.set_background(background)

    @property
    def max_distance(self) -> float:
        return self.settings.max_distance

    def set_background(self, background: torch.Tensor | None) -> None:
        """Replace the background plate ``(V, C, H, W)`` (None: masks only)."""
        if background is not None:
            check_images(background, "background")
        self.background = background
        self._bg_cache = None

    def _resized_background(self, images: torch.Tensor, sizes=None) -> torch.Tensor | None:
        bg = self.background
        if bg is None:
            return None
        W, H = images.shape[-1], images.shape[-2]
        mixed = _mixed(images, sizes)
        if mixed:
            groups = size_groups(sizes)
            scale = self.settings.rig_scale([(W, H), *groups])
            (w, h), _ = processing_size(W, H, scale)
        else:
            (w, h), scale = self.settings.resolution(W, H)
        key = (bg.data_ptr(), tuple(bg.shape), images.device, (w, h), tuple(images.shape[-2:]), mixed and tuple(size_groups(sizes)))
        if self._bg_cache is None or self._bg_cache[0] != key:
            if bg.shape[-2:] == images.shape[-2:]:
                small = resize_rig(bg.to(images.device), sizes, scale) if mixed else resize_images(bg.to(images.device), (w, h))
            else:
                small = bg.to(images.device)  # already at processing size, or observe() reports the mismatch
            self._bg_cache = (key, small)
        return self._bg_cache[1]

    def forward(self, images: torch.Tensor, masks: torch.Tensor | None = None, sizes=None) -> Observations:
        """``images (V, C, H, W)``, optional ``masks (V, 1, H, W)`` -> :class:`Observations`; ``sizes``: see :func:`observe`."""
        bg = self._resized_background(images, sizes) if masks is None else None
        if _mixed(images, sizes):
            return _observe_rig(images, masks, bg, self.settings, sizes)
        return _observe(images, masks, bg, self.settings)

    def extra_repr(self) -> str:
        s = self.settings
        res = f"scale={s.scale}" if s.size is None else f"size={s.size}"
        return (
            f"{res}, threshold={s.threshold}, morph_kernel={s.morph_kernel}, edge_method={s.edge_method!r}, "
            f"edges={s.edges!r}, distance_method={s.distance_method!r}, max_distance={s.max_distance}"
        )
