"""The model drawn over the cameras' images: PNG mosaics every few frames, and ``overlay.mp4``."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import torch.nn.functional as F
from PIL import Image

from ..capture._io import atomic_path, atomic_write
from ..render.draw import draw_model, mosaic

__all__ = ["write_overlay", "VideoWriter"]


def write_overlay(folder: Path, index: int, images, cameras, body, pose, truth=None) -> Path:
    """``folder/frame_<index>.png``: the model at ``pose`` over ``images (V, C, H, W)``, a mosaic of the views.

    ``truth (J, 3)`` (NaN where unknown), when given, is drawn as red dots.
    """
    folder.mkdir(exist_ok=True)
    img = Image.fromarray(mosaic(draw_model(images, cameras, body, pose, truth=truth)))
    path = folder / f"frame_{index:06d}.png"
    # zlib level 1: a fifth of the default level's time (0.3 s against 1.5 s for four 640x480 views here), 5 % larger
    atomic_write(path, lambda f: img.save(f, format="PNG", compress_level=1), sync=False)
    return path


class VideoWriter:
    """The overlay mosaic of every frame into an mp4 (PyAV, H.264), at ``scale`` of the images' size.

    The model is drawn at the video's size, not the images' (the images are
    shrunk first), and x264 encodes with ``preset`` ("veryfast": a quarter of
    the default's time, for files about as small at this content), so that
    the video costs a small part of a run. Written under a temporary name
    (``capture._io.atomic_path``) and renamed to its path when closed; dropped
    by :meth:`abort`.
    """

    def __init__(self, path: Path, fps: float, scale: float = 0.5, preset: str = "veryfast"):
        self.path, self.fps, self.scale, self.preset = path, fps, scale, preset
        self._atomic = atomic_path(path)
        self.tmp = self._atomic.__enter__()
        self.container = None
        self.stream = None
        self._done = False

    def add(self, images, cameras, body, pose) -> None:
        if self.scale == 1.0:
            imgs, cams = images, cameras
        else:
            imgs, cams = F.interpolate(images.float(), scale_factor=self.scale, mode="area"), cameras.scaled(self.scale)
        frame = mosaic(draw_model(imgs, cams, body, pose))
        if self.container is None:
            self.container = av.open(str(self.tmp), mode="w", format="mp4")
            self.stream = self.container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1000))
            self.stream.width, self.stream.height = frame.shape[1] // 2 * 2, frame.shape[0] // 2 * 2
            self.stream.pix_fmt = "yuv420p"
            self.stream.options = {"preset": self.preset}
        frame = frame[: self.stream.height, : self.stream.width]
        for packet in self.stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self.container.mux(packet)

    def close(self) -> None:
        if self._done:
            return
        if self.container is None:  # no frame: no video
            self.abort()
            return
        try:
            for packet in self.stream.encode():
                self.container.mux(packet)
            self.container.close()
            self.container = None
        except BaseException:
            self.abort()
            raise
        self._done = True
        self._atomic.__exit__(None, None, None)  # synced, renamed to overlay.mp4

    def abort(self) -> None:
        """Drop the unfinished video (nothing half-written is left in the run folder)."""
        if self._done:
            return
        self._done = True
        if self.container is not None:
            try:
                self.container.close()
            except Exception:
                pass
            self.container = None
        err = RuntimeError("overlay video abandoned")
        try:
            self._atomic.__exit__(RuntimeError, err, None)  # removes the temporary file
        except RuntimeError:
            pass
