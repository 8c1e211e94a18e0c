"""Writing a capture folder (``dataset-format.md``): :class:`CaptureWriter`, the PNGs encoded in a
thread pool and every file written atomically (:func:`_save_png`).
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from PIL import Image

from ..errors import CaptureError
from ._io import atomic_write
from .calibration import CameraCalibration, write_calibration
from .scene import Scene, write_scene
from .trc import Trc, write_trc

__all__ = ["CaptureWriter"]


def _save_png(path: Path, arr: np.ndarray) -> None:
    atomic_write(path, lambda f: Image.fromarray(arr).save(f, format="PNG", compress_level=1), sync=False)


class CaptureWriter:
    """Write a capture folder: ``images/<cam>/%06d.png``, ``masks/``, ``background/``, ``ground_truth.trc``.

    PNGs are encoded in a small thread pool (``compress_level=1``), so
    :meth:`write_frame` returns quickly; :meth:`close` waits for them and writes
    ``calibration.toml`` and ``scene.toml``. Usable as a context manager.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        calibrations: Sequence[CameraCalibration],
        scene: Scene | None = None,
        workers: int | None = None,
        calibration_metadata: dict | None = None,
    ) -> None:
        self.root = Path(root)
        self.calibrations = list(calibrations)
        if not self.calibrations:
            raise ValueError("CaptureWriter needs at least one camera")
        names = [c.name for c in self.calibrations]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        self.scene = scene if scene is not None else Scene()
        self.calibration_metadata = calibration_metadata
        self.root.mkdir(parents=True, exist_ok=True)
        workers = workers or max(1, min(8, os.cpu_count() or 1))
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="capture-writer")
        self._max_pending = 4 * workers + len(self.calibrations)
        self._pending: deque[Future] = deque()
        self._dirs: set[Path] = set()
        self._frames: set[int] = set()
        self._mask_frames: set[int] = set()
        self._closed = False

    def _views(self, images, what: str, grey_only: bool) -> list[np.ndarray]:
        if isinstance(images, torch.Tensor):
            images = images.detach().cpu().numpy()
        views = list(images) if not isinstance(images, np.ndarray) else [images[v] for v in range(images.shape[0])]
        if len(views) != len(self.calibrations):
            raise ValueError(f"{what}: expected {len(self.calibrations)} cameras, got {len(views)}")
        out = []
        for c, a in zip(self.calibrations, views):
            a = np.asarray(a)
            if a.dtype == np.bool_:
                a = a.astype(np.uint8) * 255
            if a.dtype != np.uint8:
                raise ValueError(f"{what} of camera {c.name!r} must be uint8, got {a.dtype}")
            ok = a.ndim == 2 or (not grey_only and a.ndim == 3 and a.shape[2] == 3)
            if not ok:
                raise ValueError(f"{what} of camera {c.name!r} must be (H, W){'' if grey_only else ' or (H, W, 3)'}, got {a.shape}")
            if (a.shape[1], a.shape[0]) != (c.width, c.height):
                raise ValueError(f"{what} of camera {c.name!r} is {a.shape[1]}x{a.shape[0]}, calibration says {c.width}x{c.height}")
            out.append(np.array(a, copy=True, order="C"))
        return out

    def _enqueue(self, path: Path, arr: np.ndarray) -> None:
        if self._closed:
            raise RuntimeError("CaptureWriter is closed")
        if path.parent not in self._dirs:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._dirs.add(path.parent)
        self._pending.append(self._pool.submit(_save_png, path, arr))
        while self._pending and (len(self._pending) > self._max_pending or self._pending[0].done()):
            self._pending.popleft().result()

    def write_frame(self, i: int, images, masks=None) -> None:
        """Frame ``i`` of every camera: ``images (V, H, W)`` or ``(V, H, W, 3)`` uint8, ``masks (V, H, W)`` uint8 0/255."""
        i = int(i)
        if i < 0:
            raise ValueError(f"frame index must be >= 0, got {i}")
        views = self._views(images, "images", grey_only=False)
        mviews = self._views(masks, "masks", grey_only=True) if masks is not None else None
        for c, a in zip(self.calibrations, views):
            self._enqueue(self.root / "images" / c.name / f"{i:06d}.png", a)
        self._frames.add(i)
        if mviews is not None:
            for c, a in zip(self.calibrations, mviews):
                self._enqueue(self.root / "masks" / c.name / f"{i:06d}.png", a)
            self._mask_frames.add(i)

    def write_background(self, images) -> None:
        """The empty scene of every camera: ``(V, H, W)`` or ``(V, H, W, 3)`` uint8."""
        for c, a in zip(self.calibrations, self._views(images, "background", grey_only=False)):
            self._enqueue(self.root / "background" / f"{c.name}.png", a)

    def write_ground_truth(self, trc: Trc) -> None:
        write_trc(self.root / "ground_truth.trc", trc)

    def flush(self) -> None:
        """Wait for the PNGs written so far."""
        while self._pending:
            self._pending.popleft().result()

    def close(self) -> None:
        """Finish the PNGs, write ``calibration.toml`` and ``scene.toml``, check the frames are contiguous."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._pool.shutdown(wait=True)
        write_calibration(self.root / "calibration.toml", self.calibrations, self.calibration_metadata)
        write_scene(self.root / "scene.toml", self.scene)
        n = len(self._frames)
        if self._frames and max(self._frames) != n - 1:
            missing = next(k for k in range(n + 1) if k not in self._frames)
            raise CaptureError(self.root / "images", f"frames written are not contiguous from 0: frame {missing} is missing")
        if self._mask_frames and self._mask_frames != self._frames:
            missing = sorted(self._frames ^ self._mask_frames)[0]
            raise CaptureError(self.root / "masks", f"masks were written for some frames only: frame {missing} differs")

    def __enter__(self) -> "CaptureWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            try:
                self.close()
            except Exception:
                pass
