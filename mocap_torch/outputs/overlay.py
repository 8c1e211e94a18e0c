"""The model drawn over the cameras' images: PNG mosaics every few frames, and ``overlay.mp4``."""

from __future__ import annotations

import queue as _queue
import threading
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import torch.nn.functional as F
from PIL import Image

from ..capture._io import atomic_path, atomic_write
from ..render.draw import draw_model, draw_parts, model_geometry, mosaic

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
    the video costs a small part of a run. :meth:`add` takes the model's
    geometry on the caller's thread (the body model is the tracker's) and
    leaves the shrinking, drawing and encoding to a thread of its own, up to
    ``queue`` frames behind (each holds its images): they overlap with the
    tracking of the next frames.
    Written under a temporary name (``capture._io.atomic_path``) and renamed to
    its path when closed; dropped by :meth:`abort`. An error of the thread is
    raised by the next :meth:`add` or by :meth:`close`, the video dropped.
    """

    def __init__(self, path: Path, fps: float, scale: float = 0.5, preset: str = "veryfast", queue: int = 4):
        self.path, self.fps, self.scale, self.preset = path, fps, scale, preset
        self._atomic = atomic_path(path)
        self.tmp = self._atomic.__enter__()
        self.container = None
        self.stream = None
        self._done = False
        self._queue: _queue.Queue = _queue.Queue(maxsize=max(1, int(queue)))
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name="mocap-overlay-video", daemon=True)
        self._thread.start()

    def add(self, images, cameras, body, pose) -> None:
        """Queue frame ``images (V, C, H, W)`` with the model at ``pose`` (the caller must not change
        ``images`` afterwards)."""
        self._raise()
        if self._done:
            raise RuntimeError("overlay video: already closed or dropped")
        item = (images, cameras, *model_geometry(body, pose))
        while True:  # bounded: a stalled encoder holds the tracker back rather than the memory growing
            try:
                self._queue.put(item, timeout=0.5)
                return
            except _queue.Full:
                self._raise()
                if not self._thread.is_alive():
                    raise RuntimeError("overlay video: its writing thread ended") from None

    def _raise(self) -> None:
        """The thread's error, raised here; the video, which cannot be finished, dropped first."""
        if self._error is not None:
            err, self._error = self._error, None
            self.abort()
            raise RuntimeError(f"overlay video: {err}") from err

    def _work(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is None or self._stop.is_set():
                    return
                self._encode(*item)
        except BaseException as e:  # raised on the caller's thread by add() or close()
            self._error = e
            while True:  # never leave add() blocked on a full queue
                try:
                    self._queue.get_nowait()
                except _queue.Empty:
                    return

    def _encode(self, images, cameras, axes, radii, joints) -> None:
        if self.scale == 1.0:
            imgs, cams = images, cameras
        else:
            imgs, cams = F.interpolate(images.float(), scale_factor=self.scale, mode="area"), cameras.scaled(self.scale)
        frame = mosaic(draw_parts(imgs, cams, axes, radii, joints))
        if self.container is None:
            self.container = av.open(str(self.tmp), mode="w", format="mp4")
            self.stream = self.container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1000))
            self.stream.width, self.stream.height = frame.shape[1] // 2 * 2, frame.shape[0] // 2 * 2
            self.stream.pix_fmt = "yuv420p"
            self.stream.options = {"preset": self.preset}
        frame = frame[: self.stream.height, : self.stream.width]
        for packet in self.stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self.container.mux(packet)

    def _join(self) -> None:
        """The thread ended: every queued frame encoded (or dropped after :meth:`abort`'s stop)."""
        while self._thread.is_alive():
            try:
                self._queue.put(None, timeout=0.5)
                break
            except _queue.Full:
                continue
        self._thread.join()

    def close(self) -> None:
        if self._done:
            return
        try:
            self._join()
            self._raise()
        except BaseException:
            self.abort()
            raise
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
        self._stop.set()
        self._join()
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
