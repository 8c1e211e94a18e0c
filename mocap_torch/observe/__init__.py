"""The observation stage: silhouettes, edge images and distance maps per camera.

Pure functions plus thin modules (kornia style), batched over cameras ``V``
(shape letters and pixel conventions: :mod:`mocap_torch.cameras`):

- :func:`subtract_background` / :class:`BackgroundSubtraction`, :func:`estimate_background`,
  :func:`estimate_capture_background` (the plates of a capture that has none);
- :func:`clean_mask` / :class:`CleanMask` (opening then closing), :func:`dilate`,
  :func:`erode`, :func:`mask_boundary`;
- :func:`edge_map` / :class:`EdgeMap` (``"sobel" | "canny"``; ``edges="image" |
  "silhouette" | "near_silhouette"``);
- :func:`distance_map` / :class:`DistanceMap` (``"fast" | "coarse" | "scipy" |
  "kornia" | "opencv"``);
- :func:`observe` / :class:`ObservationModel` -> :class:`Observations`, the whole
  stage at a processing resolution (:mod:`.resize`: the convention of ``Cameras.scaled``);
  ``silhouette=`` one of :data:`SILHOUETTE_SOURCES`;
- :mod:`.person`: the optional person model (silhouettes and 2D joints without a
  plate; ``pip install -e ".[person]"``), run once per capture and cached.
"""

from .background import BACKGROUND_METHODS, BackgroundSubtraction, estimate_background, estimate_capture_background, subtract_background
from .distance import DISTANCE_METHODS, DistanceMap, distance_map, squared_distance_truncated
from .edges import EDGE_METHODS, EDGE_MODES, EdgeMap, edge_map, sobel_gradient, to_grey
from .model import SILHOUETTE_SOURCES, ObservationModel, Observations, ObserveSettings, combine_person, observe
from .morphology import CleanMask, clean_mask, closing, dilate, erode, mask_boundary, opening
from .resize import processing_size, resize_images, resize_masks

__all__ = [
    "BACKGROUND_METHODS",
    "DISTANCE_METHODS",
    "EDGE_METHODS",
    "EDGE_MODES",
    "BackgroundSubtraction",
    "CleanMask",
    "DistanceMap",
    "EdgeMap",
    "ObservationModel",
    "Observations",
    "ObserveSettings",
    "SILHOUETTE_SOURCES",
    "combine_person",
    "clean_mask",
    "closing",
    "dilate",
    "distance_map",
    "edge_map",
    "erode",
    "estimate_background",
    "estimate_capture_background",
    "mask_boundary",
    "observe",
    "opening",
    "processing_size",
    "resize_images",
    "resize_masks",
    "sobel_gradient",
    "squared_distance_truncated",
    "subtract_background",
    "to_grey",
]
