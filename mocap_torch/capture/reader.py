"""Reading a capture folder (``dataset-format.md``): :func:`load_capture` / :class:`Capture`, the
:class:`FrameBatch` stream, and the per-camera image sources (videos are in :mod:`.video`, PNG
checks and decoding in :mod:`.png`, writing in :mod:`.writer`).

Frames stream: :meth:`Capture.frames` decodes the next frames in background
threads (one per camera, so a camera's video is always decoded in order by the
same thread) while the caller works on the current one, and never holds more
than a few frames in memory.

Frame ``i`` of every camera was taken at the same instant (the contract), so a
camera that lacks frame ``i`` (a gap in ``images/<cam>/`` numbering, a video
that is shorter than the others or whose timestamps jump over a frame) has
*dropped* that frame: the capture says so at load (a warning naming the camera
and the frames), and the :class:`FrameBatch` of frame ``i`` marks the camera
absent (``present[v]`` False) so that the tracker goes on with the others. A
frame that cannot be decoded during the run, or that is blank (black or one
flat colour), is marked absent the same way. What cannot be used at all (a
folder, calibration, scene or ground truth that is malformed, a PNG that is
truncated or not a PNG, a video that does not open) is a :class:`CaptureError`
at load, one line naming the file and the problem.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterator, NamedTuple, Sequence

import numpy as np
import torch

from ..cameras import Cameras
from ..errors import CaptureError
from .calibration import CameraCalibration, read_calibration
from .png import _check_png, _read_image
from .scene import Scene, read_scene
from .trc import Trc, read_trc
from .video import VIDEO_EXTENSIONS, _VideoSource

__all__ = ["Capture", "FrameBatch", "load_capture", "DROP_REASONS"]

log = logging.getLogger("mocap_torch.capture")

_FRAME_RE = re.compile(r"^(\d+)\.png$", re.IGNORECASE)
_LUMA = (0.299, 0.587, 0.114)  # ITU-R BT.601, as PIL's convert("L")
DROP_REASONS = ("missing", "blank", "unreadable")  # why a camera is absent from a frame
_MAX_UNREADABLE_LOGGED = 3  # per camera; the rest are counted in the tracker's summary


class FrameBatch(NamedTuple):
    """One frame of every camera.

    Attributes:
        index: the frame number.
        images: ``(V, C, H, W)`` float in [0, 1] (zeros for an absent camera).
        masks: ``(V, 1, H, W)`` in {0, 1}, or None.
        present: ``(V,)`` bool on the CPU, False for a camera that dropped this frame
            (None: all present, for batches made by hand).
        dropped: ``(camera name, reason)`` of the absent cameras, reason one of
            :data:`DROP_REASONS`: ``missing`` (no such frame in the folder or video),
            ``blank`` (a black or flat frame), ``unreadable`` (it did not decode).
    """

    index: int
    images: torch.Tensor
    masks: torch.Tensor | None
    present: torch.Tensor | None = None
    dropped: tuple[tuple[str, str], ...] = ()


# ----------------------------------------------------------------------------- files
def _numbered(folder: Path, what: str) -> dict[int, Path]:
    """The ``NNNNNN.png`` files of ``folder`` by frame number (gaps allowed; none at all is an error)."""
    numbered: dict[int, Path] = {}
    try:
        entries = list(os.scandir(folder))
    except OSError as e:
        raise CaptureError(folder, f"cannot list the folder ({e.strerror or e})") from None
    for e in entries:
        m = _FRAME_RE.match(e.name)
        if m and e.is_file():
            n = int(m.group(1))
            if n in numbered:
                raise CaptureError(folder, f"two files for frame {n}: {numbered[n].name} and {e.name}")
            numbered[n] = Path(e.path)
    if not numbered:
        raise CaptureError(folder, f"empty {what} folder (no numbered .png frames such as 000000.png)")
    return numbered


def _ranges(frames: Sequence[int], limit: int = 4) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``; at most ``limit`` runs, then ``"and N more"``."""
    runs: list[list[int]] = []
    for f in sorted(frames):
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    text = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit]]
    rest = sum(b - a + 1 for a, b in runs[limit:])
    return ", ".join(text) + (f" and {rest} more" if rest else "")


def _fill_image(out: torch.Tensor, arr: np.ndarray) -> torch.Tensor:
    """Write image ``arr`` into ``out (C, H, W)`` float32 in [0, 1]: C = 3 (rgb) or 1 (grey, BT.601 luma).

    Runs in the decoding threads, so the conversion is done in numpy (single
    threaded) for CPU tensors: a torch operation in a foreign thread starts an
    OpenMP team of its own there, whose idle spinning slows the main thread's
    parallel work several times over. A CUDA tensor gets the raw array
    uploaded and converted on the device.
    """
    a = arr[..., None] if arr.ndim == 2 else arr  # (H, W, c)
    if out.dtype == torch.uint8:  # the 8-bit values as they are (16-bit files rounded), rgb only
        if a.dtype != np.uint8:
            a = np.rint(a * 255.0).clip(0, 255).astype(np.uint8)
        out.numpy()[...] = np.moveaxis(a, -1, 0)
        return out
    if out.device.type != "cpu":
        t = torch.from_numpy(np.ascontiguousarray(a)).to(out.device, non_blocking=False).permute(2, 0, 1)
        if t.shape[0] == 3 and out.shape[0] == 1:
            w = torch.tensor(_LUMA, dtype=out.dtype, device=out.device)
            t = (t.to(out.dtype) * w[:, None, None]).sum(0, keepdim=True)
        out.copy_(t.expand_as(out))
        if arr.dtype == np.uint8:
            out.div_(255.0)
        return out
    o = out.numpy()  # shares memory with out
    if a.shape[-1] == 3 and out.shape[0] == 1:
        g = a.astype(np.float32) @ np.asarray(_LUMA, dtype=np.float32)
        o[0] = g
    else:
        o[...] = np.moveaxis(a, -1, 0)
    if arr.dtype == np.uint8:
        np.divide(o, np.float32(255.0), out=o)
    return out


def _fill_mask(out: torch.Tensor, arr: np.ndarray) -> torch.Tensor:
    """Write mask ``arr`` into ``out (1, H, W)`` float32 in {0, 1}: pixel > 127 (any channel) is the subject."""
    fg = arr > 127 if arr.dtype == np.uint8 else arr > 127.0 / 255.0
    if fg.ndim == 3:
        fg = fg.any(-1)
    if out.device.type == "cpu":
        out.numpy()[0] = fg  # numpy, not torch, in the decoding threads (see _fill_image)
    else:
        out[0].copy_(torch.from_numpy(fg).to(out.device))
    return out


def _zero(out: torch.Tensor) -> None:
    """``out[...] = 0``, in numpy for CPU tensors (the decoding threads run no torch ops, see :func:`_fill_image`)."""
    if out.device.type == "cpu":
        out.numpy()[...] = 0
    else:
        out.zero_()


def _blank(arr: np.ndarray, dark: float, flat: float) -> bool:
    """A frame with nothing in it: all dark (max <= ``dark``) or one flat colour (max - min <= ``flat``), on a 1/4 lattice.

    ``arr`` as read (uint8, or float in [0, 1]); numpy only, it runs in the decoding threads.
    """
    x = arr[::4, ::4]
    unit = 255.0 if arr.dtype == np.uint8 else 1.0
    hi, lo = float(x.max()) / unit, float(x.min()) / unit
    return hi <= dark or hi - lo <= flat


def _background_priority() -> None:
    """Lower this decoding thread's scheduling priority (Linux, where niceness is per thread).

    Decoding ahead must not take the cores from the thread that uses the frames:
    with one decoding thread per camera, four of them runnable beside the
    tracker on two cores left it a fraction of one, and its observation stage
    ran 2.5x slower than alone. Niced, they fill the cores the tracker leaves idle.
    """
    if sys.platform.startswith("linux"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except (OSError, AttributeError):
            pass


def _channels(mode: str) -> int:
    return 3 if mode == "rgb" else 1


class _ImageSource:
    """One camera's PNGs by frame number; ``None`` where the camera has no file for the frame."""

    def __init__(self, paths: list[Path | None], size: tuple[int, int], name: str) -> None:
        self.paths, self.size, self.name = paths, size, name

    def __len__(self) -> int:
        return len(self.paths)

    def has(self, i: int) -> bool:
        return i < len(self.paths) and self.paths[i] is not None

    def read(self, i: int) -> np.ndarray | None:
        p = self.paths[i] if i < len(self.paths) else None
        return None if p is None else _read_image(p, self.size, f"image of camera {self.name!r}")

    def close(self) -> None:
        pass


# ----------------------------------------------------------------------------- reading
class Capture:
    """A capture folder, checked at load; frames are read on demand.

    Attributes:
        root: the folder.
        calibrations: the cameras of ``calibration.toml``.
        camera_names: their names, the order of the ``V`` axis everywhere.
        scene: ``scene.toml`` (defaults without one; for videos without an
            ``fps`` in it, the videos' frame rate).
        n_frames: frames of the capture: the longest camera's.
        image_size: ``(W, H)``.
        has_masks, has_background: whether ``masks/`` and ``background/`` exist.
        ground_truth: ``ground_truth.trc`` in metres, or None.
        source: ``"images"`` or ``"videos"``.
        available: ``(n_frames, V)`` bool, False where a camera has no frame
            (a gap in its numbering, a dropped or missing video frame).
        warnings: what the load noticed and tolerated, one line each (also logged).
        blank_dark, blank_flat: a frame is blank (the camera is absent from it)
            when its brightest pixel is at most ``blank_dark``, or when all its
            pixels lie within ``blank_flat`` of each other.
    """

    blank_dark = 8.0 / 255.0
    blank_flat = 4.0 / 255.0

    def __init__(self, root: str | os.PathLike, validate_images: bool = True) -> None:
        root = Path(root)
        if not root.is_dir():
            raise CaptureError(root, "not a capture folder (no such folder)" if not root.exists() else "not a folder")
        self.root = root
        self.warnings: list[str] = []
        calib_path = root / "calibration.toml"
        if not calib_path.is_file():
            raise CaptureError(calib_path, "missing (a capture folder needs calibration.toml)")
        self.calibrations: list[CameraCalibration] = read_calibration(calib_path)
        self.camera_names: list[str] = [c.name for c in self.calibrations]
        c0 = self.calibrations[0]
        size = (c0.width, c0.height)
        for c in self.calibrations[1:]:
            if (c.width, c.height) != size:
                raise CaptureError(
                    calib_path,
                    f"camera {c.name!r} is {c.width}x{c.height} but {c0.name!r} is {size[0]}x{size[1]}; "
                    "all cameras must have the same image size",
                )
        self.image_size: tuple[int, int] = size

        images_dir, videos_dir = root / "images", root / "videos"
        sources: list[_ImageSource | _VideoSource]
        if images_dir.is_dir():
            self.source = "images"
            sources = self._image_sources(images_dir)
        elif videos_dir.is_dir():
            self.source = "videos"
            sources = self._video_sources(videos_dir)
        else:
            raise CaptureError(root, "no images/ or videos/ folder")
        self._sources = sources
        self.n_frames: int = len(sources[0])
        self.available: np.ndarray = np.array([[s.has(i) for s in sources] for i in range(self.n_frames)], dtype=bool).reshape(
            self.n_frames, len(sources)
        )

        masks_dir = root / "masks"
        self.has_masks: bool = masks_dir.is_dir()
        self._mask_paths: list[list[Path | None]] = []
        if self.has_masks:
            for v, c in enumerate(self.calibrations):
                d = masks_dir / c.name
                if not d.is_dir():
                    raise CaptureError(d, f"missing mask folder for camera {c.name!r} (masks/ exists, so every camera needs one)")
                got = _numbered(d, "mask")
                want = set(np.nonzero(self.available[:, v])[0].tolist())
                if set(got) != want:
                    extra = sorted(set(got) - want)
                    if extra:
                        raise CaptureError(
                            got[extra[0]], f"a mask for frame {extra[0]}, which camera {c.name!r} does not have"
                            + (f" (the capture has {self.n_frames} frames)" if extra[0] >= self.n_frames else "")
                        )
                    lack = sorted(want - set(got))
                    raise CaptureError(d, f"no mask for frame {lack[0]} ({len(lack)} missing: {_ranges(lack)}); every frame of the camera needs one")
                self._mask_paths.append([got.get(i) for i in range(self.n_frames)])

        bg_dir = root / "background"
        self.has_background: bool = bg_dir.is_dir()
        self._bg_paths: list[Path] = []
        if self.has_background:
            for c in self.calibrations:
                p = bg_dir / f"{c.name}.png"
                if not p.is_file():
                    raise CaptureError(p, f"missing background image for camera {c.name!r} (background/ exists, so every camera needs one)")
                self._bg_paths.append(p)
        self._bg_cache: list[np.ndarray] | None = None

        if validate_images:
            self._check_files()
            for v, src in enumerate(sources):
                first = int(np.argmax(self.available[:, v]))
                src.read(first)  # decodes: a first frame that does not is an error at load, not a dropped camera
                if self.has_masks:
                    _read_image(self._mask_paths[v][first], size, f"mask of camera {self.camera_names[v]!r}")
            if self.has_background:
                self._background_arrays()

        self.scene: Scene = read_scene(root / "scene.toml", self.n_frames)
        if self.source == "videos":
            self._video_rate(sources)
        gt_path = root / "ground_truth.trc"
        self.ground_truth: Trc | None = None
        if gt_path.exists():
            gt = read_trc(gt_path, to_metres=True)
            if gt.n_frames > self.n_frames:
                raise CaptureError(gt_path, f"has {gt.n_frames} frames but the capture has {self.n_frames}")
            bad = (gt.frame_numbers < 1) | (gt.frame_numbers > self.n_frames)
            if bad.any():
                raise CaptureError(
                    gt_path,
                    f"frame number {int(gt.frame_numbers[bad][0])} is outside 1..{self.n_frames} (Frame# k is image k - 1)",
                )
            self.ground_truth = gt

        self._pools: list[ThreadPoolExecutor] | None = None
        self._pools_lock = threading.Lock()
        self._unreadable = [0] * len(sources)
        for w in self.warnings:
            log.warning("%s", w)

    # ------------------------------------------------------------------ load-time checks
    def _warn(self, text: str) -> None:
        self.warnings.append(text)

    def _image_sources(self, images_dir: Path) -> list[_ImageSource]:
        if not any(images_dir.iterdir()):
            raise CaptureError(images_dir, "empty images/ folder (expected one folder per camera)")
        numbered = []
        for c in self.calibrations:
            d = images_dir / c.name
            if not d.is_dir():
                raise CaptureError(d, f"missing image folder for camera {c.name!r} of calibration.toml")
            numbered.append(_numbered(d, "camera"))
        n = max(max(got) for got in numbered) + 1
        if not any(0 in got for got in numbered):
            first = min(numbered[0])
            raise CaptureError(
                images_dir / self.camera_names[0], f"frame numbering must start at 0, the first file is {numbered[0][first].name}"
            )
        for c, got in zip(self.calibrations, numbered):
            self._check_gaps(images_dir / c.name, c.name, len(got), max(got))
            lack = [i for i in range(n) if i not in got]
            if lack:
                self._warn(
                    f"{images_dir / c.name}: {len(lack)} of {n} frames missing ({_ranges(lack)}): "
                    f"camera {c.name!r} is skipped for them"
                )
        return [_ImageSource([got.get(i) for i in range(n)], self.image_size, c.name) for c, got in zip(self.calibrations, numbered)]

    def _video_sources(self, videos_dir: Path) -> list[_VideoSource]:
        sources = []
        for c in self.calibrations:
            found = [videos_dir / f"{c.name}{e}" for e in VIDEO_EXTENSIONS if (videos_dir / f"{c.name}{e}").is_file()]
            if not found:
                raise CaptureError(
                    videos_dir / f"{c.name}.mp4",
                    f"missing video for camera {c.name!r} of calibration.toml (looked for {', '.join(VIDEO_EXTENSIONS)})",
                )
            sources.append(_VideoSource(found[0], self.image_size, c.name))
        n = max(s.n_slots for s in sources)
        longest = max(sources, key=lambda s: s.n_slots)
        for c, s in zip(self.calibrations, sources):
            self._check_gaps(s.path, c.name, s.n_decodable, s.n_slots - 1)
            if s.damaged:
                self._warn(f"{s.path}: the file is damaged after {s.n_decodable} frames ({s.damaged})")
            gaps = s.gaps()
            if gaps:
                self._warn(
                    f"{s.path}: {len(gaps)} frames dropped (gaps in the timestamps at frames {_ranges(gaps)}): "
                    f"camera {c.name!r} is skipped for them"
                )
            if s.n_slots < n:
                self._warn(
                    f"{s.path}: {s.n_slots} frames but {longest.path.name} has {n}: "
                    f"camera {c.name!r} is skipped for the last {n - s.n_slots}"
                )
            s.pad(n)
        return sources

    def _check_gaps(self, where: Path, name: str, have: int, last: int) -> None:
        """Numbering (or timestamps) so sparse that it is a mistake rather than dropped frames."""
        if have < (last + 1) / 2 and last + 1 - have > 10:
            raise CaptureError(
                where,
                f"camera {name!r} has {have} frames spread over frames 0..{last}: more than half are missing "
                "(frames are numbered from 0 in steps of 1)",
            )

    def _check_files(self) -> None:
        """Every PNG checked cheaply (signature, size, not truncated) without decoding; in parallel, I/O bound."""
        jobs = []
        for v, name in enumerate(self.camera_names):
            src = self._sources[v]
            if isinstance(src, _ImageSource):
                jobs += [(p, f"image of camera {name!r}") for p in src.paths if p is not None]
            if self.has_masks:
                jobs += [(p, f"mask of camera {name!r}") for p in self._mask_paths[v] if p is not None]
        if not jobs:
            return
        with ThreadPoolExecutor(max_workers=min(8, len(jobs)), thread_name_prefix="capture-check") as pool:
            for f in [pool.submit(_check_png, p, self.image_size, what) for p, what in jobs]:
                f.result()  # the first problem, in file order

    def _video_rate(self, sources: list[_VideoSource]) -> None:
        rates = [s.fps for s in sources if s.fps]
        if not rates:
            return
        rate = float(np.median(rates))
        for s in sources:
            if s.fps and abs(s.fps - rate) > 0.01 * rate:
                self._warn(f"{s.path}: runs at {s.fps:.3g} frames/s but the other videos at {rate:.3g}")
        if not self.scene.fps_given:
            self.scene.fps = rate
            self.scene.fps_given = True
            log.info("no fps in scene.toml: using the videos' %.4g frames/s", rate)
        elif abs(self.scene.fps - rate) > 0.01 * rate:
            self._warn(f"{self.root / 'scene.toml'}: fps = {self.scene.fps:g} but the videos run at {rate:.4g} frames/s; using scene.toml's")

    # ------------------------------------------------------------------ basics
    @property
    def fps(self) -> float:
        return self.scene.fps

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        return (
            f"Capture({str(self.root)!r}, cameras={self.camera_names}, n_frames={self.n_frames}, "
            f"size={self.image_size[0]}x{self.image_size[1]}, source={self.source!r}, masks={self.has_masks}, "
            f"background={self.has_background}, ground_truth={self.ground_truth is not None})"
        )

    def cameras(self, device=None, dtype: torch.dtype = torch.float32) -> Cameras:
        """The calibrated cameras, in ``camera_names`` order."""
        return Cameras.from_calibration(self.calibrations, dtype=dtype, device=device)

    def image_path(self, camera: int | str, i: int) -> Path | None:
        """The file of frame ``i`` of a camera (its video for a video capture); None where the camera has no such frame."""
        v = self._camera(camera)
        s = self._sources[v]
        i = self._index(i)
        if isinstance(s, _ImageSource):
            return s.paths[i]
        return s.path if s.has(i) else None

    def mask_path(self, camera: int | str, i: int) -> Path | None:
        if not self.has_masks:
            return None
        return self._mask_paths[self._camera(camera)][self._index(i)]

    def _camera(self, camera: int | str) -> int:
        if isinstance(camera, str):
            try:
                return self.camera_names.index(camera)
            except ValueError:
                raise KeyError(f"no camera {camera!r} in {self.root} (cameras: {', '.join(self.camera_names)})") from None
        return range(len(self.camera_names))[camera]

    def _index(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} out of range: {self.root} has {self.n_frames} frames")
        return i

    @staticmethod
    def _mode(mode: str) -> str:
        if mode not in ("rgb", "grey"):
            raise ValueError(f"mode must be 'rgb' or 'grey', got {mode!r}")
        return mode

    # ------------------------------------------------------------------ threads
    def _pool(self, v: int) -> ThreadPoolExecutor:
        if self._pools is None:
            with self._pools_lock:
                if self._pools is None:
                    self._pools = [
                        ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"capture-{n}", initializer=_background_priority)
                        for n in self.camera_names
                    ]
        return self._pools[v]

    def _unreadable_frame(self, v: int, i: int, e: CaptureError) -> None:
        self._unreadable[v] += 1
        k = self._unreadable[v]
        if k <= _MAX_UNREADABLE_LOGGED:
            more = "" if k < _MAX_UNREADABLE_LOGGED else " (further ones of this camera are counted, not shown)"
            log.warning("%s; camera %r is skipped for frame %d%s", e, self.camera_names[v], i, more)

    def _load_view(self, v: int, i: int, img_out: torch.Tensor | None, mask_out: torch.Tensor | None, why: list) -> None:
        """Frame ``i`` of camera ``v`` into its slices; ``why[v]`` set to the reason when the camera is absent."""
        reason = None if self.available[i, v] else "missing"
        if img_out is not None and reason is None:
            try:
                arr = self._sources[v].read(i)
            except CaptureError as e:
                self._unreadable_frame(v, i, e)
                reason = "unreadable"
            else:
                if arr is None:
                    reason = "missing"
                else:
                    _fill_image(img_out[v], arr)
                    if _blank(arr, self.blank_dark, self.blank_flat):
                        reason = "blank"
        if mask_out is not None:
            if reason is None:
                try:
                    arr = _read_image(self._mask_paths[v][i], self.image_size, f"mask of camera {self.camera_names[v]!r}")
                except CaptureError as e:
                    self._unreadable_frame(v, i, e)
                    reason = "unreadable"
                else:
                    _fill_mask(mask_out[v], arr)
            if reason is not None:
                _zero(mask_out[v])
        if reason is not None and img_out is not None and reason != "blank":
            _zero(img_out[v])
        why[v] = reason

    def _submit(self, i: int, mode: str | None, device, want_mask: bool, dtype: torch.dtype = torch.float32):
        """Start decoding frame ``i`` (one task per camera, each into its slice of the output)."""
        V, (w, h) = len(self._sources), self.image_size
        img = torch.empty((V, _channels(mode), h, w), dtype=dtype, device=device) if mode is not None else None
        mask = torch.empty((V, 1, h, w), dtype=torch.float32, device=device) if want_mask else None
        why: list = [None] * V
        futs = [self._pool(v).submit(self._load_view, v, i, img, mask, why) for v in range(V)]
        return futs, img, mask, why

    def _gather(self, i: int, job) -> FrameBatch:
        futs, img, mask, why = job
        for f in futs:
            f.result()
        present = torch.tensor([w is None for w in why], dtype=torch.bool)
        dropped = tuple((n, w) for n, w in zip(self.camera_names, why) if w is not None)
        return FrameBatch(i, img, mask, present, dropped)

    # ------------------------------------------------------------------ frames
    def read(self, i: int, device=None, mode: str = "rgb", masks: bool = True) -> FrameBatch:
        """Frame ``i`` of every camera as a :class:`FrameBatch` (with which cameras are present)."""
        i, mode = self._index(i), self._mode(mode)
        return self._gather(i, self._submit(i, mode, device, bool(masks) and self.has_masks))

    def frame(self, i: int, device=None, mode: str = "rgb") -> torch.Tensor:
        """Frame ``i`` of every camera: ``(V, C, H, W)`` float32 in [0, 1]; C = 3 (rgb) or 1 (grey); zeros for an absent camera."""
        return self.read(i, device, mode, masks=False).images

    def mask(self, i: int, device=None) -> torch.Tensor | None:
        """Foreground masks of frame ``i``: ``(V, 1, H, W)`` float32 in {0, 1}, or None without ``masks/``."""
        i = self._index(i)
        if not self.has_masks:
            return None
        return self._gather(i, self._submit(i, None, device, True)).masks

    def _background_arrays(self) -> list[np.ndarray]:
        if self._bg_cache is None:
            self._bg_cache = [
                _read_image(p, self.image_size, f"background of camera {n!r}") for p, n in zip(self._bg_paths, self.camera_names)
            ]
        return self._bg_cache

    def background(self, device=None, mode: str = "rgb") -> torch.Tensor | None:
        """The empty-scene images ``(V, C, H, W)``, or None without ``background/``."""
        mode = self._mode(mode)
        if not self.has_background:
            return None
        arrays = self._background_arrays()
        out = torch.empty((len(arrays), _channels(mode), self.image_size[1], self.image_size[0]), dtype=torch.float32, device=device)
        for v, a in enumerate(arrays):
            _fill_image(out[v], a)
        return out

    def frames(
        self,
        start: int = 0,
        stop: int | None = None,
        step: int = 1,
        device=None,
        mode: str = "rgb",
        masks: bool = True,
        prefetch: int = 2,
        dtype: torch.dtype = torch.float32,
    ) -> Iterator[FrameBatch]:
        """Stream :class:`FrameBatch` items over ``range(n_frames)[start:stop:step]``.

        ``dtype=torch.uint8`` (CPU, rgb) gives the images as their 8-bit values
        instead of float32 in [0, 1]: a quarter of the bytes to move, no
        conversion in the decoding threads (the decoding process uses it).

        The next ``prefetch`` frames are decoded in background threads while the
        caller works on the current one; ``masks`` is None without ``masks/`` or
        when ``masks=False``. A camera that lacks a frame, or whose frame is blank
        or does not decode, is marked absent in ``present`` (its image zeros),
        never an exception.
        """
        mode = self._mode(mode)
        if dtype not in (torch.float32, torch.uint8) or (dtype == torch.uint8 and (mode != "rgb" or torch.device(device or "cpu").type != "cpu")):
            raise ValueError(f"frames come as torch.float32, or torch.uint8 for rgb on the CPU; got {dtype}, mode {mode!r}, device {device}")
        indices = range(self.n_frames)[slice(start, stop, step)]
        return self._stream(indices, device, mode, bool(masks) and self.has_masks, max(0, int(prefetch)), dtype)

    def _stream(self, indices: range, device, mode: str, want_mask: bool, prefetch: int, dtype=torch.float32) -> Iterator[FrameBatch]:
        it = iter(indices)
        pending: deque = deque()

        def submit_next() -> None:
            i = next(it, None)
            if i is not None:
                pending.append((i, self._submit(i, mode, device, want_mask, dtype)))

        try:
            for _ in range(prefetch + 1):
                submit_next()
            while pending:
                i, job = pending.popleft()
                submit_next()
                yield self._gather(i, job)
        finally:
            for _, job in pending:
                for f in job[0]:
                    f.cancel()

    def __iter__(self) -> Iterator[FrameBatch]:
        return self.frames()

    # ------------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Stop the decoding threads and close the videos (a later read reopens them)."""
        pools, self._pools = self._pools, None
        if pools:
            for p in pools:
                p.shutdown(wait=True, cancel_futures=True)
        for s in self._sources:
            s.close()

    def __enter__(self) -> "Capture":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def load_capture(path: str | os.PathLike, validate_images: bool = True) -> Capture:
    """Open and check a capture folder (see :class:`Capture`); problems are :class:`CaptureError`."""
    return Capture(path, validate_images=validate_images)
