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
from .png import _check_png, _png_size, _read_image, _shrink
from .scene import Scene, read_scene
from .sizes import fit_size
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
        images: ``(V, C, H, W)`` float in [0, 1] (zeros for an absent camera); ``(W, H)``
            is the capture's ``image_size``: a camera whose image is smaller
            (``Capture.image_sizes``, a rig that mixes cameras) fills the top-left
            of its slice, the rest zeros.
        masks: ``(V, 1, H, W)`` in {0, 1}, or None (padded likewise).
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
    """One camera's PNGs by frame number; ``None`` where the camera has no file for the frame.

    ``size``: the files' ``(w, h)`` (the first one's; ``says`` names it in the error of
    one that differs); ``crop``: the camera's image, which they are cropped to.
    """

    def __init__(self, paths: list[Path | None], size: tuple[int, int], name: str, says: str = "calibration.toml says") -> None:
        self.paths, self.size, self.name, self.says = paths, tuple(size), name, says
        self.crop = tuple(size)

    def __len__(self) -> int:
        return len(self.paths)

    def has(self, i: int) -> bool:
        return i < len(self.paths) and self.paths[i] is not None

    def read(self, i: int, reduce: int = 1) -> np.ndarray | None:
        p = self.paths[i] if i < len(self.paths) else None
        if p is None:
            return None
        return _shrink(_read_image(p, self.size, f"image of camera {self.name!r}", self.says), self.crop, reduce)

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
        image_sizes: ``(W, H)`` of each camera's image: its calibrated size, or the
            part of it that its files cover when they are a few pixels off
            (:mod:`.sizes`: padding or a crop at the right or bottom, principal
            point kept; a warning says which). Cameras may differ (a mixed rig).
        image_size: ``(W, H)`` of the frame batches: every camera's where they
            agree, else the largest width and height (the smaller images padded
            at the right and bottom).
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
        self._calibrated: list[tuple[int, int]] = [(c.width, c.height) for c in self.calibrations]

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
        self._fit_sizes(strict=validate_images)

        if validate_images:
            self._check_files()
            for v, src in enumerate(sources):
                first = int(np.argmax(self.available[:, v]))
                src.read(first)  # decodes: a first frame that does not is an error at load, not a dropped camera
                if self.has_masks:
                    self._read_mask(v, first)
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

    def _fit_sizes(self, strict: bool = True) -> None:
        """Each camera's image size: its files' against its calibration (:func:`.sizes.fit_size`), the smallest they cover.

        Not ``strict`` (``validate_images=False``), a PNG whose header cannot be read or
        whose size is too far off is taken as calibrated here: reading it fails later,
        and the camera is skipped for that frame.
        """
        self._mask_size: list[tuple[int, int]] = []
        self._mask_says: list[str] = []
        self._bg_size: list[tuple[int, int]] = []
        self.image_sizes: list[tuple[int, int]] = []

        notes: list = []  # (path, what, size, what is assumed) of a camera's files that are off its calibration

        def png(path: Path, what: str, cal: tuple[int, int], name: str) -> tuple[tuple[int, int], str]:
            try:
                got = _png_size(path, what)
                note = fit_size(path, what, got, cal, name)
            except CaptureError:
                if strict:
                    raise
                return cal, "calibration.toml says"
            if note:
                notes.append((path, what, got, note))
            return got, "calibration.toml says" if got == cal else f"the camera's first {what.split()[0]} ({path.name}) is"

        for v, c in enumerate(self.calibrations):
            cal, name, src = self._calibrated[v], c.name, self._sources[v]
            notes.clear()
            if isinstance(src, _ImageSource):
                src.size, src.says = png(next(p for p in src.paths if p is not None), f"image of camera {name!r}", cal, name)
            else:
                note = fit_size(src.path, "video", src.size, cal, name)
                if note:
                    notes.append((src.path, "video", src.size, note))
            sizes = [cal, src.size]
            if self.has_masks:
                size, says = png(next(p for p in self._mask_paths[v] if p is not None), f"mask of camera {name!r}", cal, name)
                self._mask_size.append(size)
                self._mask_says.append(says)
                sizes.append(size)
            if self.has_background:
                size, _ = png(self._bg_paths[v], f"background of camera {name!r}", cal, name)
                self._bg_size.append(size)
                sizes.append(size)
            size = (min(w for w, _ in sizes), min(h for _, h in sizes))
            src.crop = size
            self.image_sizes.append(size)
            said: dict = {}  # one line per camera and assumption: "... (its mask and background too)"
            for path, what, got, note in notes:
                said.setdefault((got, note), []).append((path, what))
            for (got, note), files in said.items():
                (path, what), rest = files[0], [w.split()[0] for _, w in files[1:]]
                also = f" (its {' and '.join(rest)} too)" if rest else ""
                self._warn(f"{path}: {what} is {got[0]}x{got[1]} but calibration.toml says {cal[0]}x{cal[1]}{also}: {note}")
        self.image_size: tuple[int, int] = (max(w for w, _ in self.image_sizes), max(h for _, h in self.image_sizes))
        if len(set(self.image_sizes)) > 1:
            groups: dict[tuple[int, int], list[str]] = {}
            for n, sz in zip(self.camera_names, self.image_sizes):
                groups.setdefault(sz, []).append(n)
            log.info("cameras of several sizes: %s", "; ".join(f"{w}x{h} ({', '.join(ns)})" for (w, h), ns in groups.items()))

    def reduces(self, k: int) -> bool:
        """Whether frames can be read shrunk ``k`` times (``reduce=k``): every camera's image, and every video, divisible by ``k``."""
        if not isinstance(k, int) or k < 1:
            return False
        for s, (w, h) in zip(self._sources, self.image_sizes):
            if w % k or h % k or (isinstance(s, _VideoSource) and (s.size[0] % k or s.size[1] % k)):
                return False
        return True

    def _reduce(self, k) -> int:
        if k != 1 and not self.reduces(k):
            raise ValueError(f"reduce={k!r}: the cameras' images ({', '.join(f'{w}x{h}' for w, h in self.image_sizes)}) are not all divisible by it")
        return int(k)

    def _read_mask(self, v: int, i: int, reduce: int = 1) -> np.ndarray:
        what = f"mask of camera {self.camera_names[v]!r}"
        arr = _read_image(self._mask_paths[v][i], self._mask_size[v], what, self._mask_says[v])
        return _shrink(arr, self.image_sizes[v], reduce, mask=True)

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
        return [_ImageSource([got.get(i) for i in range(n)], cal, c.name) for c, got, cal in zip(self.calibrations, numbered, self._calibrated)]

    def _video_sources(self, videos_dir: Path) -> list[_VideoSource]:
        sources = []
        for c in self.calibrations:
            found = [videos_dir / f"{c.name}{e}" for e in VIDEO_EXTENSIONS if (videos_dir / f"{c.name}{e}").is_file()]
            if not found:
                raise CaptureError(
                    videos_dir / f"{c.name}.mp4",
                    f"missing video for camera {c.name!r} of calibration.toml (looked for {', '.join(VIDEO_EXTENSIONS)})",
                )
            sources.append(_VideoSource(found[0], (c.width, c.height), c.name))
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
                jobs += [(p, src.size, f"image of camera {name!r}", src.says) for p in src.paths if p is not None]
            if self.has_masks:
                size, says = self._mask_size[v], self._mask_says[v]
                jobs += [(p, size, f"mask of camera {name!r}", says) for p in self._mask_paths[v] if p is not None]
        if not jobs:
            return
        with ThreadPoolExecutor(max_workers=min(8, len(jobs)), thread_name_prefix="capture-check") as pool:
            for f in [pool.submit(_check_png, *job) for job in jobs]:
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
        sizes = sorted(set(self.image_sizes))
        return (
            f"Capture({str(self.root)!r}, cameras={self.camera_names}, n_frames={self.n_frames}, "
            f"size={'/'.join(f'{w}x{h}' for w, h in sizes)}, source={self.source!r}, masks={self.has_masks}, "
            f"background={self.has_background}, ground_truth={self.ground_truth is not None})"
        )

    def cameras(self, device=None, dtype: torch.dtype = torch.float32, reduce: int = 1) -> Cameras:
        """The calibrated cameras, in ``camera_names`` order, each of its ``image_sizes`` size
        (the principal point as calibrated); ``reduce=k``: for the frames read with ``reduce=k``."""
        cams = Cameras.from_calibration(self.calibrations, dtype=dtype, device=device)
        size = torch.tensor(self.image_sizes, dtype=dtype, device=device)
        cams = Cameras(cams.K, cams.dist, cams.R, cams.t, size, cams.names)
        return cams if reduce == 1 else cams.scaled(1.0 / self._reduce(reduce))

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

    def _view(self, out: torch.Tensor, v: int, reduce: int) -> torch.Tensor:
        """Camera ``v``'s part of its slice of a batch; the padding beyond it (a mixed rig) zeroed."""
        w, h = self.image_sizes[v][0] // reduce, self.image_sizes[v][1] // reduce
        o = out[v]
        if o.shape[-2:] == (h, w):
            return o
        _zero(o[:, h:])
        _zero(o[:, :h, w:])
        return o[:, :h, :w]

    def _load_view(self, v: int, i: int, img_out: torch.Tensor | None, mask_out: torch.Tensor | None, why: list, reduce: int = 1) -> None:
        """Frame ``i`` of camera ``v`` into its slices; ``why[v]`` set to the reason when the camera is absent."""
        reason = None if self.available[i, v] else "missing"
        img_v = None if img_out is None else self._view(img_out, v, reduce)
        mask_v = None if mask_out is None else self._view(mask_out, v, reduce)
        if img_out is not None and reason is None:
            try:
                arr = self._sources[v].read(i, reduce)
            except CaptureError as e:
                self._unreadable_frame(v, i, e)
                reason = "unreadable"
            else:
                if arr is None:
                    reason = "missing"
                else:
                    _fill_image(img_v, arr)
                    if _blank(arr, self.blank_dark, self.blank_flat):
                        reason = "blank"
        if mask_out is not None:
            if reason is None:
                try:
                    arr = self._read_mask(v, i, reduce)
                except CaptureError as e:
                    self._unreadable_frame(v, i, e)
                    reason = "unreadable"
                else:
                    _fill_mask(mask_v, arr)
            if reason is not None:
                _zero(mask_v)
        if reason is not None and img_out is not None and reason != "blank":
            _zero(img_v)
        why[v] = reason

    def _submit(self, i: int, mode: str | None, device, want_mask: bool, dtype: torch.dtype = torch.float32, reduce: int = 1):
        """Start decoding frame ``i`` (one task per camera, each into its slice of the output)."""
        V, (w, h) = len(self._sources), self.image_size
        w, h = w // reduce, h // reduce
        img = torch.empty((V, _channels(mode), h, w), dtype=dtype, device=device) if mode is not None else None
        mask = torch.empty((V, 1, h, w), dtype=torch.float32, device=device) if want_mask else None
        why: list = [None] * V
        futs = [self._pool(v).submit(self._load_view, v, i, img, mask, why, reduce) for v in range(V)]
        return futs, img, mask, why

    def _gather(self, i: int, job) -> FrameBatch:
        futs, img, mask, why = job
        for f in futs:
            f.result()
        present = torch.tensor([w is None for w in why], dtype=torch.bool)
        dropped = tuple((n, w) for n, w in zip(self.camera_names, why) if w is not None)
        return FrameBatch(i, img, mask, present, dropped)

    # ------------------------------------------------------------------ frames
    def read(self, i: int, device=None, mode: str = "rgb", masks: bool = True, reduce: int = 1) -> FrameBatch:
        """Frame ``i`` of every camera as a :class:`FrameBatch` (with which cameras are present).

        ``reduce=k`` (where :meth:`reduces` allows it): the images and masks shrunk ``k``
        times as they are decoded (``k x k`` block means, the pixel-centre convention of
        ``cameras(reduce=k)``); a video's decoder does it in its colour conversion, for
        almost nothing, so that no full-size frame is ever converted or moved.
        """
        i, mode = self._index(i), self._mode(mode)
        return self._gather(i, self._submit(i, mode, device, bool(masks) and self.has_masks, reduce=self._reduce(reduce)))

    def frame(self, i: int, device=None, mode: str = "rgb", reduce: int = 1) -> torch.Tensor:
        """Frame ``i`` of every camera: ``(V, C, H, W)`` float32 in [0, 1]; C = 3 (rgb) or 1 (grey); zeros for an absent camera."""
        return self.read(i, device, mode, masks=False, reduce=reduce).images

    def mask(self, i: int, device=None, reduce: int = 1) -> torch.Tensor | None:
        """Foreground masks of frame ``i``: ``(V, 1, H, W)`` float32 in {0, 1}, or None without ``masks/``."""
        i = self._index(i)
        if not self.has_masks:
            return None
        return self._gather(i, self._submit(i, None, device, True, reduce=self._reduce(reduce))).masks

    def _background_arrays(self) -> list[np.ndarray]:
        if self._bg_cache is None:
            self._bg_cache = [
                _read_image(p, self._bg_size[v], f"background of camera {n!r}") for v, (p, n) in enumerate(zip(self._bg_paths, self.camera_names))
            ]
        return self._bg_cache

    def background(self, device=None, mode: str = "rgb", reduce: int = 1) -> torch.Tensor | None:
        """The empty-scene images ``(V, C, H, W)`` (padded as the frames are), or None without ``background/``."""
        mode = self._mode(mode)
        if not self.has_background:
            return None
        reduce = self._reduce(reduce)
        arrays = self._background_arrays()
        out = torch.empty((len(arrays), _channels(mode), self.image_size[1] // reduce, self.image_size[0] // reduce), dtype=torch.float32, device=device)
        for v, a in enumerate(arrays):
            _fill_image(self._view(out, v, reduce), _shrink(a, self.image_sizes[v], reduce))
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
        reduce: int = 1,
    ) -> Iterator[FrameBatch]:
        """Stream :class:`FrameBatch` items over ``range(n_frames)[start:stop:step]``.

        ``dtype=torch.uint8`` (CPU, rgb) gives the images as their 8-bit values
        instead of float32 in [0, 1]: a quarter of the bytes to move, no
        conversion in the decoding threads (the decoding process uses it).

        The next ``prefetch`` frames are decoded in background threads while the
        caller works on the current one; ``masks`` is None without ``masks/`` or
        when ``masks=False``. A camera that lacks a frame, or whose frame is blank
        or does not decode, is marked absent in ``present`` (its image zeros),
        never an exception. ``reduce=k``: shrunk as :meth:`read` says.
        """
        mode = self._mode(mode)
        reduce = self._reduce(reduce)
        if dtype not in (torch.float32, torch.uint8) or (dtype == torch.uint8 and (mode != "rgb" or torch.device(device or "cpu").type != "cpu")):
            raise ValueError(f"frames come as torch.float32, or torch.uint8 for rgb on the CPU; got {dtype}, mode {mode!r}, device {device}")
        indices = range(self.n_frames)[slice(start, stop, step)]
        return self._stream(indices, device, mode, bool(masks) and self.has_masks, max(0, int(prefetch)), dtype, reduce)

    def _stream(self, indices: range, device, mode: str, want_mask: bool, prefetch: int, dtype=torch.float32, reduce: int = 1) -> Iterator[FrameBatch]:
        it = iter(indices)
        pending: deque = deque()

        def submit_next() -> None:
            i = next(it, None)
            if i is not None:
                pending.append((i, self._submit(i, mode, device, want_mask, dtype, reduce)))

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
