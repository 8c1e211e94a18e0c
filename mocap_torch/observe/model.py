"""The observation stage: images (and masks or a background plate) -> silhouettes, edges, distance maps.

Per frame, batched over the ``V`` cameras, on the images' device (CPU or CUDA,
the same code), at a processing resolution set by ``scale`` (or ``size``):

1. resize the images to the processing resolution (:mod:`.resize`: area for
   ``1 / scale`` integer, bilinear with ``align_corners=False`` otherwise; the
   pixel-centre convention of ``Cameras.scaled(scale)``, so the caller projects
   with ``cameras.scaled(obs.scale)``);
2. silhouettes, from the source ``silhouette`` names (:data:`SILHOUETTE_SOURCES`):
   the given masks, resized (optionally cleaned), or background subtraction
   against the plate resized likewise, then the clean-up (opening then closing
   with a ``morph_kernel`` square), or the person model's mask
   (:mod:`.person`), or, with ``auto`` where both a plate and the person model
   are there, the two combined (:func:`combine_person`);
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
from ._checks import check_choice, check_images, check_masks
from .background import BACKGROUND_METHODS, _foreground
from .distance import DISTANCE_METHODS, _METHODS as _DISTANCE, _check_max_distance
from .edges import EDGE_METHODS, EDGE_MODES, _edges
from .morphology import _clean, dilate
from .resize import processing_size, resize_images, resize_masks, resize_rig, size_groups

__all__ = ["Observations", "observe", "ObservationModel", "ObserveSettings", "SILHOUETTE_SOURCES", "combine_person"]

# where the silhouettes come from: ``auto`` takes the masks, else the background difference
# (combined with the person model where it is there), else the person model alone
SILHOUETTE_SOURCES = ("auto", "background", "person", "masks")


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
            :func:`.background.subtract_background`. ``background_method`` ``"auto"``
            (the default) is ``"shadow"`` here; ``mocap-track`` makes it ``"difference"``
            for a capture of videos (:func:`~mocap_torch.track.plan`), whose codecs keep
            the colour at half resolution, so that the shadow's colour test takes the
            subject's border for the plate's.
        morph_kernel: odd side of the clean-up's square (1: none).
        clean_masks: clean given masks too (they are taken as they are otherwise).
        edge_method, edge_threshold, edges, band: see :func:`.edges.edge_map`.
        distance_method, max_distance: see :func:`.distance.distance_map`
            (``max_distance`` in processing pixels).
        background_samples: frames sampled across the capture when its
            background is estimated (:func:`.background.estimate_capture_background`).
        silhouette: where the silhouettes come from, one of :data:`SILHOUETTE_SOURCES`:
            ``masks`` (the capture's), ``background`` (difference against the
            plates, given or estimated), ``person`` (the person model, the
            optional ``person`` extra), ``auto`` (the masks if the capture has
            them, else the background difference, combined with the person
            model where it is installed: :func:`combine_person`).
        person_band: with ``auto``, background-difference pixels within this
            many processing pixels of the person model's mask are added to it
            (:func:`combine_person`); 0, the default: the model's mask alone
            where it found the subject (the best on our scenes).
    """

    scale: float | None = 0.5
    size: tuple[int, int] | None = None
    max_side: int | None = 640
    threshold: float = 0.1
    background_method: str = "auto"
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
    silhouette: str = "auto"
    person_band: int = 0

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
        check_choice(self.background_method, (*BACKGROUND_METHODS, "auto"), "background_method")
        object.__setattr__(self, "max_distance", _check_max_distance(self.max_distance))
        check_positive(self.background_samples, "background_samples", integer=True)
        check_choice(self.silhouette, SILHOUETTE_SOURCES, "silhouette")
        if not isinstance(self.person_band, int) or self.person_band < 0:
            raise ValueError(f"person_band must be a non-negative integer, got {self.person_band!r}")

    def plate_method(self, videos: bool = False) -> str:
        """The ``background_method`` the plate is compared with: ``"auto"`` is ``"difference"`` for a capture
        of ``videos`` (their codecs' half-resolution colour misleads the shadow's test) and ``"shadow"``
        otherwise; any other method as it is."""
        if self.background_method != "auto":
            return self.background_method
        return "difference" if videos else "shadow"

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
    person: torch.Tensor | None = None,
    person_found: torch.Tensor | None = None,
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
        person: ``(V, 1, h, w)`` the person model's masks at the processing
            resolution (:mod:`.person`), or None; ``person_found (V,)`` bool,
            False for cameras where it found nobody (or someone else than the
            tracked subject); all True when None.

    Which of them make the silhouettes is ``settings.silhouette``'s choice
    (:data:`SILHOUETTE_SOURCES`); a source it needs and is not given is a ValueError.

    Returns:
        :class:`Observations` on the images' device.
    """
    settings = settings if settings is not None else ObserveSettings()
    s = dataclasses.replace(settings, **overrides) if overrides else settings
    if _mixed(images, sizes):
        return _observe_rig(images, masks, background, s, sizes, person, person_found)
    return _observe(images, masks, background, s, person, person_found)


def _mixed(images: torch.Tensor, sizes) -> bool:
    """Whether ``sizes`` says that the cameras of ``images`` differ from the batch's size."""
    if sizes is None:
        return False
    groups = size_groups(sizes)
    return not (len(groups) == 1 and next(iter(groups)) == (images.shape[-1], images.shape[-2]))


def _observe_rig(images: torch.Tensor, masks, background, s: ObserveSettings, sizes, person=None, person_found=None) -> Observations:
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
        if idx == list(range(idx[0], idx[-1] + 1)):  # cameras next to each other: views, not copies (read only)
            idx = slice(idx[0], idx[-1] + 1)
        o = _observe(
            images[idx, :, :h, :w], part(masks, w, h, pw, ph, idx), part(background, w, h, pw, ph, idx), one,
            part(person, w, h, pw, ph, idx), None if person_found is None else person_found[idx],
        )  # fmt: skip
        sil[idx, :, :ph, :pw] = o.silhouette
        edges[idx, :, :ph, :pw] = o.edges
        dist[idx, :, :ph, :pw] = o.distance
        area[idx] = o.silhouette_area
    return Observations(silhouette=sil, edges=edges, distance=dist, scale=scale, size=(wc, hc), silhouette_area=area)


def combine_person(foreground: torch.Tensor, person: torch.Tensor, found: torch.Tensor | None, band: int) -> torch.Tensor:
    """The ``auto`` rule: background difference and person model, ``(V, 1, h, w)`` bool each -> the silhouettes.

    Where the model found the subject in a camera, the silhouette is its mask
    plus the background-difference pixels within ``band`` pixels of it (limbs
    the model cut short; none with ``band`` 0); background-difference pixels
    farther away (shadows, reflections, someone else) are dropped. Where it
    found nobody the background difference stands alone.

    Measured against the true masks (IoU at 320x240, 30 frames x 4 cameras per
    scene; the synthetic ``home`` walk, and the foreign scenes F1, F2, F3):
    this rule with ``band`` 0 gave 0.89 / 0.73 / 0.97 / 0.81, the background
    difference alone 0.77 / 0.70 / 0.73 / 0.74, the model's mask AND the
    difference (where found) 0.87 / 0.73 / 0.95 / 0.81, their OR 0.79 / 0.70 /
    0.75 / 0.75. Where it found the subject, its mask alone: 0.96 / 0.90 / 0.98 / 0.88.
    """
    person = person > 0.5
    near = dilate(person, 2 * band + 1) if band > 0 else person
    both = person | (foreground & near)
    if found is None:
        return both
    f = found.to(torch.bool).view(-1, 1, 1, 1)
    return torch.where(f, both, foreground)


def _person_masks(person, found, like: torch.Tensor, size) -> torch.Tensor:
    """The person masks as bool ``(V, 1, h, w)``, nobody's cameras empty."""
    w, h = size
    if tuple(person.shape) != (like.shape[0], 1, h, w):
        raise ValueError(f"person masks must have shape {(like.shape[0], 1, h, w)} (the processing size), got {tuple(person.shape)}")
    p = person.to(like.device) > 0.5
    if found is not None:
        p = p & found.to(device=like.device, dtype=torch.bool).view(-1, 1, 1, 1)
    return p


def _observe(images: torch.Tensor, masks, background, s: ObserveSettings, person=None, person_found=None) -> Observations:
    """:func:`observe` with checked settings."""
    check_images(images)
    V, C, H, W = images.shape
    (w, h), scale = s.resolution(W, H)
    img = resize_images(images, (w, h))
    source = s.silhouette
    if source == "masks" and masks is None:
        raise ValueError("observe.silhouette=masks but no masks were given (the capture has no masks/)")
    if source == "person" and person is None:
        raise ValueError("observe.silhouette=person but no person masks were given")
    if source == "background" and background is None:
        raise ValueError("observe.silhouette=background but no background plate was given")
    if source in ("background", "person"):
        masks = None
    if source == "person":
        sil = _person_masks(person, person_found, img, (w, h))
    elif masks is not None:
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
        from ..scores import native  # the C library of the lattice kernel: on the CPU, the same booleans, several times faster

        method = s.plate_method()
        if bg.dtype == img.dtype and native.supports_images(img):
            sil = native.plate_silhouette_native(img, bg, s.threshold, s.morph_kernel, method, s.shadow_range, s.chroma_threshold)
        else:
            fg = _foreground(img, bg, s.threshold, method, s.shadow_range, s.chroma_threshold)
            sil = _clean(fg, s.morph_kernel)
        if source == "auto" and person is not None:
            sil = combine_person(sil, _person_masks(person, None, img, (w, h)), person_found, s.person_band)
    elif person is not None:  # auto without masks or plate
        sil = _person_masks(person, person_found, img, (w, h))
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
    truncated "fast" distance, 30 px) cost about 4 ms per frame of four
    640x480 cameras on the project's 2-core CPUs with a background plate
    (``scripts/bench_observe.py``): on the CPU the silhouettes from the plate
    and the edges come from the C library of the lattice kernel
    (:func:`~mocap_torch.scores.native.plate_silhouette_native`,
    :func:`~mocap_torch.scores.native.sobel_near_native`; the same booleans
    as the tensor path, which took 8.7 ms for all of it).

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

    def forward(
        self, images: torch.Tensor, masks: torch.Tensor | None = None, sizes=None, person: torch.Tensor | None = None, person_found: torch.Tensor | None = None
    ) -> Observations:
        """``images (V, C, H, W)``, optional ``masks (V, 1, H, W)`` and person masks ``(V, 1, h, w)`` -> :class:`Observations`; ``sizes``: see :func:`observe`."""
        use_bg = masks is None or self.settings.silhouette == "background"
        bg = self._resized_background(images, sizes) if use_bg else None
        if _mixed(images, sizes):
            return _observe_rig(images, masks, bg, self.settings, sizes, person, person_found)
        return _observe(images, masks, bg, self.settings, person, person_found)

    def extra_repr(self) -> str:
        s = self.settings
        res = f"scale={s.scale}" if s.size is None else f"size={s.size}"
        return (
            f"{res}, threshold={s.threshold}, morph_kernel={s.morph_kernel}, edge_method={s.edge_method!r}, "
            f"edges={s.edges!r}, distance_method={s.distance_method!r}, max_distance={s.max_distance}"
        )
