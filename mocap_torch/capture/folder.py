"""The capture folder (``dataset-format.md``): :func:`load_capture` reads it, :class:`CaptureWriter` writes it.

Frames stream: :meth:`Capture.frames` decodes the next frames in background
threads (one per camera, so a camera's video is always decoded in order by the
same thread) while the caller works on the current one, and never holds more
than a few frames in memory.
"""

from __future__ import annotations

import io
import os
import re
import threading
import zlib
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from fractions import Fraction
from pathlib import Path
from typing import Iterator, NamedTuple, Sequence

import numpy as np
import torch
from PIL import Image

try:  # libspng: the fast path for the common 8-bit PNGs; Pillow reads everything else
    import pyspng as _spng
except ImportError:  # pragma: no cover - a platform without pyspng wheels
    _spng = None

from ..cameras import Cameras
from ..errors import CaptureError
from .calibration import CameraCalibration, read_calibration, write_calibration
from .scene import Scene, read_scene, write_scene
from .trc import Trc, read_trc, write_trc

__all__ = ["Capture", "CaptureWriter", "FrameBatch", "load_capture", "VIDEO_EXTENSIONS"]

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv")
_FRAME_RE = re.compile(r"^(\d+)\.png$", re.IGNORECASE)
_LUMA = (0.299, 0.587, 0.114)  # ITU-R BT.601, as PIL's convert("L")


class FrameBatch(NamedTuple):
    """One frame of every camera: ``images (V, C, H, W)`` float in [0, 1], ``masks (V, 1, H, W)`` in {0, 1} or None."""

    index: int
    images: torch.Tensor
    masks: torch.Tensor | None


# ----------------------------------------------------------------------------- files
def _list_frames(folder: Path, what: str) -> list[Path]:
    """The ``NNNNNN.png`` files of ``folder`` in frame order, checked contiguous from 0."""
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
    nums = sorted(numbered)
    if nums[0] != 0:
        raise CaptureError(folder, f"frame numbering must start at 0, the first file is {numbered[nums[0]].name}")
    if nums[-1] != len(nums) - 1:
        missing = next(k for k in range(len(nums)) if k not in numbered)
        raise CaptureError(
            folder, f"frame numbering is not contiguous: {missing:06d}.png is missing (last file {numbered[nums[-1]].name})"
        )
    return [numbered[k] for k in range(len(nums))]


def _png_intact(data: memoryview) -> bool:
    """Every chunk of a PNG complete with a matching CRC, up to ``IEND`` (libspng as pyspng builds it does not check)."""
    pos, size = 8, len(data)
    while pos + 12 <= size:
        n = int.from_bytes(data[pos : pos + 4], "big")
        end = pos + 12 + n
        if end > size or zlib.crc32(data[pos + 4 : pos + 8 + n]) != int.from_bytes(data[pos + 8 + n : end], "big"):
            return False
        if data[pos + 4 : pos + 8] == b"IEND":
            return True
        pos = end
    return False


def _decode_fast(data: bytes) -> np.ndarray | None:
    """8-bit grey or RGB, non-interlaced PNGs through libspng (pyspng), about 1.5x faster than Pillow; None for others."""
    if _spng is None or len(data) < 33 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    depth, colour, interlace = data[24], data[25], data[28]
    if depth != 8 or colour not in (0, 2) or interlace != 0:
        return None
    if not _png_intact(memoryview(data)):
        raise ValueError("broken PNG (a chunk is truncated or its CRC does not match)")
    return _spng.load(data)


def _read_image(path: Path, expect: tuple[int, int], what: str) -> np.ndarray:
    """A PNG as ``(H, W)`` or ``(H, W, 3)``: uint8, or float32 in [0, 1] for 16-bit files; size checked."""
    try:
        data = path.read_bytes()
        arr = _decode_fast(data)
        if arr is not None:
            arr = arr[..., 0] if arr.ndim == 3 and arr.shape[-1] == 1 else arr
            h, w = arr.shape[:2]
            if (w, h) != expect:
                raise CaptureError(path, f"{what} is {w}x{h} but calibration.toml says {expect[0]}x{expect[1]}")
            return arr
        with Image.open(io.BytesIO(data)) as im:
            im.load()
            mode = im.mode
            if mode in ("L", "RGB"):
                arr = np.asarray(im)
            elif mode.startswith("I;16") or mode == "I":
                arr = np.asarray(im).astype(np.float32) / 65535.0
            elif mode in ("1", "LA", "La"):
                arr = np.asarray(im.convert("L"))
            else:
                arr = np.asarray(im.convert("RGB"))
    except FileNotFoundError:
        raise CaptureError(path, f"missing {what}") from None
    except CaptureError:
        raise
    except Exception as e:  # PIL raises OSError, SyntaxError, ValueError, zlib.error ...; pyspng RuntimeError
        raise CaptureError(path, f"cannot read the {what} ({type(e).__name__}: {e})") from None
    if not arr.flags.writeable:  # np.asarray(PIL image) is read-only; torch wants writable arrays
        arr = arr.copy()
    h, w = arr.shape[:2]
    if (w, h) != expect:
        raise CaptureError(path, f"{what} is {w}x{h} but calibration.toml says {expect[0]}x{expect[1]}")
    return arr


def _fill_image(out: torch.Tensor, arr: np.ndarray) -> torch.Tensor:
    """Write image ``arr`` into ``out (C, H, W)`` float32 in [0, 1]: C = 3 (rgb) or 1 (grey, BT.601 luma).

    Runs in the decoding threads, so the conversion is done in numpy (single
    threaded) for CPU tensors: a torch operation in a foreign thread starts an
    OpenMP team of its own there, whose idle spinning slows the main thread's
    parallel work several times over. A CUDA tensor gets the raw array
    uploaded and converted on the device.
    """
    a = arr[..., None] if arr.ndim == 2 else arr  # (H, W, c)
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


def _channels(mode: str) -> int:
    return 3 if mode == "rgb" else 1


class _ImageSource:
    def __init__(self, paths: list[Path], size: tuple[int, int], name: str) -> None:
        self.paths, self.size, self.name = paths, size, name

    def __len__(self) -> int:
        return len(self.paths)

    def read(self, i: int) -> np.ndarray:
        return _read_image(self.paths[i], self.size, f"image of camera {self.name!r}")

    def close(self) -> None:
        pass


class _VideoSource:
    """One video; decoded in order with one open container, seeking only for random access."""

    SKIP = 48  # decode forward through at most this many frames instead of seeking

    def __init__(self, path: Path, size: tuple[int, int], name: str) -> None:
        self.path, self.size, self.name = path, size, name
        self._container = None
        self._decoder = None
        self._stream = None
        self._next = 0  # index of the frame the decoder yields next
        self._last: tuple[int, np.ndarray] | None = None
        self._first_pts: int | None = None
        self._cfr = True  # pts agree with frame counts so far: seeking by time is safe
        self.n_frames = self._count()

    def _av(self):
        import av

        return av

    def _count(self) -> int:
        av = self._av()
        try:
            with av.open(str(self.path)) as c:
                if not c.streams.video:
                    raise CaptureError(self.path, "no video stream")
                s = c.streams.video[0]
                w, h = s.codec_context.width, s.codec_context.height
                if (w, h) != self.size and w and h:
                    raise CaptureError(
                        self.path, f"video is {w}x{h} but calibration.toml says {self.size[0]}x{self.size[1]}"
                    )
                n = int(s.frames or 0)
                if n <= 0:
                    n = sum(1 for p in c.demux(s) if p.size)
        except CaptureError:
            raise
        except Exception as e:
            raise CaptureError(self.path, f"cannot read the video ({type(e).__name__}: {e})") from None
        if n <= 0:
            raise CaptureError(self.path, "the video has no frames")
        return n

    def __len__(self) -> int:
        return self.n_frames

    def _open(self) -> None:
        self.close()
        av = self._av()
        try:
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]
            self._stream.thread_type = "AUTO"
        except Exception as e:
            raise CaptureError(self.path, f"cannot open the video ({type(e).__name__}: {e})") from None
        self._decoder = self._container.decode(self._stream)
        self._next = 0

    def _index_of(self, frame) -> int | None:
        s = self._stream
        rate = s.average_rate or s.guessed_rate
        if frame.pts is None or self._first_pts is None or not rate or not s.time_base:
            return None
        return int(round((frame.pts - self._first_pts) * s.time_base * Fraction(rate)))

    def _decode(self, want: int):
        try:
            frame = next(self._decoder)
        except StopIteration:
            raise CaptureError(
                self.path, f"the video ends after {self._next} frames; frame {want} was asked for"
            ) from None
        except Exception as e:
            raise CaptureError(self.path, f"cannot decode frame {self._next} ({type(e).__name__}: {e})") from None
        if self._next == 0 and self._first_pts is None:
            self._first_pts = frame.pts
        elif self._cfr and self._index_of(frame) != self._next:
            self._cfr = False
        self._next += 1
        return frame

    def _seek(self, i: int) -> None:
        """Position the decoder so that it yields frame ``i`` next, by time when pts are regular."""
        s = self._stream
        rate = s.average_rate or s.guessed_rate
        if self._cfr and self._first_pts is not None and rate and s.time_base and i > 0:
            target = self._first_pts + int((Fraction(i) / Fraction(rate)) / s.time_base)
            try:
                self._container.seek(target, stream=s, backward=True, any_frame=False)
                self._decoder = self._container.decode(s)
                frame = next(self._decoder)
                k = self._index_of(frame)
            except Exception:
                k = None
            if k is not None and 0 <= k <= i:
                self._next = k + 1
                self._last = (k, self._convert(frame, k))
                return
        self._open()

    def _convert(self, frame, i: int) -> np.ndarray:
        arr = frame.to_ndarray(format="rgb24")
        h, w = arr.shape[:2]
        if (w, h) != self.size:
            raise CaptureError(self.path, f"frame {i} is {w}x{h} but calibration.toml says {self.size[0]}x{self.size[1]}")
        return arr

    def read(self, i: int) -> np.ndarray:
        if self._last is not None and self._last[0] == i:
            return self._last[1]
        if self._container is None:
            self._open()
        if i < self._next or i - self._next > self.SKIP:
            self._seek(i)
            if self._last is not None and self._last[0] == i:
                return self._last[1]
        frame = None
        while self._next <= i:
            frame = self._decode(i)
        arr = self._convert(frame, i)
        self._last = (i, arr)
        return arr

    def close(self) -> None:
        if self._container is not None:
            try:
                self._container.close()
            except Exception:
                pass
        self._container = self._decoder = self._stream = None
        self._last = None


# ----------------------------------------------------------------------------- reading
class Capture:
    """A capture folder, checked at load; frames are read on demand.

    Attributes:
        root: the folder.
        calibrations: the cameras of ``calibration.toml``.
        camera_names: their names, the order of the ``V`` axis everywhere.
        scene: ``scene.toml`` (defaults without one).
        n_frames: frames per camera.
        image_size: ``(W, H)``.
        has_masks, has_background: whether ``masks/`` and ``background/`` exist.
        ground_truth: ``ground_truth.trc`` in metres, or None.
        source: ``"images"`` or ``"videos"``.
    """

    def __init__(self, root: str | os.PathLike, validate_images: bool = True) -> None:
        root = Path(root)
        if not root.is_dir():
            raise CaptureError(root, "not a capture folder (no such folder)" if not root.exists() else "not a folder")
        self.root = root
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
        sources: list[_ImageSource | _VideoSource] = []
        if images_dir.is_dir():
            self.source = "images"
            frames_dir = images_dir
            if not any(images_dir.iterdir()):
                raise CaptureError(images_dir, "empty images/ folder (expected one folder per camera)")
            for c in self.calibrations:
                d = images_dir / c.name
                if not d.is_dir():
                    raise CaptureError(d, f"missing image folder for camera {c.name!r} of calibration.toml")
                sources.append(_ImageSource(_list_frames(d, "camera"), size, c.name))
        elif videos_dir.is_dir():
            self.source = "videos"
            frames_dir = videos_dir
            for c in self.calibrations:
                found = [videos_dir / f"{c.name}{e}" for e in VIDEO_EXTENSIONS if (videos_dir / f"{c.name}{e}").is_file()]
                if not found:
                    raise CaptureError(
                        videos_dir / f"{c.name}.mp4",
                        f"missing video for camera {c.name!r} of calibration.toml (looked for {', '.join(VIDEO_EXTENSIONS)})",
                    )
                sources.append(_VideoSource(found[0], size, c.name))
        else:
            raise CaptureError(root, "no images/ or videos/ folder")
        counts = [len(s) for s in sources]
        if len(set(counts)) > 1:
            raise CaptureError(
                frames_dir,
                "cameras have different frame counts: "
                + ", ".join(f"{n} has {k}" for n, k in zip(self.camera_names, counts)),
            )
        self._sources = sources
        self.n_frames: int = counts[0]

        masks_dir = root / "masks"
        self.has_masks: bool = masks_dir.is_dir()
        self._mask_paths: list[list[Path]] = []
        if self.has_masks:
            for c in self.calibrations:
                d = masks_dir / c.name
                if not d.is_dir():
                    raise CaptureError(d, f"missing mask folder for camera {c.name!r} (masks/ exists, so every camera needs one)")
                paths = _list_frames(d, "mask")
                if len(paths) != self.n_frames:
                    raise CaptureError(d, f"has {len(paths)} masks but the capture has {self.n_frames} frames")
                self._mask_paths.append(paths)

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
            for v in range(len(sources)):
                sources[v].read(0)
                if self.has_masks:
                    _read_image(self._mask_paths[v][0], size, f"mask of camera {self.camera_names[v]!r}")
            if self.has_background:
                self._background_arrays()

        self.scene: Scene = read_scene(root / "scene.toml", self.n_frames)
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

    def image_path(self, camera: int | str, i: int) -> Path:
        """The file of frame ``i`` of a camera (its video for a video capture)."""
        v = self._camera(camera)
        s = self._sources[v]
        return s.paths[self._index(i)] if isinstance(s, _ImageSource) else s.path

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
                        ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"capture-{n}") for n in self.camera_names
                    ]
        return self._pools[v]

    def _load_view(self, v: int, i: int, img_out: torch.Tensor | None, mask_out: torch.Tensor | None) -> None:
        if img_out is not None:
            _fill_image(img_out[v], self._sources[v].read(i))
        if mask_out is not None:
            arr = _read_image(self._mask_paths[v][i], self.image_size, f"mask of camera {self.camera_names[v]!r}")
            _fill_mask(mask_out[v], arr)

    def _submit(self, i: int, mode: str | None, device, want_mask: bool):
        """Start decoding frame ``i`` (one task per camera, each into its slice of the output)."""
        V, (w, h) = len(self._sources), self.image_size
        img = torch.empty((V, _channels(mode), h, w), dtype=torch.float32, device=device) if mode is not None else None
        mask = torch.empty((V, 1, h, w), dtype=torch.float32, device=device) if want_mask else None
        futs = [self._pool(v).submit(self._load_view, v, i, img, mask) for v in range(V)]
        return futs, img, mask

    @staticmethod
    def _gather(job):
        futs, img, mask = job
        for f in futs:
            f.result()
        return img, mask

    # ------------------------------------------------------------------ frames
    def frame(self, i: int, device=None, mode: str = "rgb") -> torch.Tensor:
        """Frame ``i`` of every camera: ``(V, C, H, W)`` float32 in [0, 1]; C = 3 (rgb) or 1 (grey)."""
        i, mode = self._index(i), self._mode(mode)
        return self._gather(self._submit(i, mode, device, False))[0]

    def mask(self, i: int, device=None) -> torch.Tensor | None:
        """Foreground masks of frame ``i``: ``(V, 1, H, W)`` float32 in {0, 1}, or None without ``masks/``."""
        i = self._index(i)
        if not self.has_masks:
            return None
        return self._gather(self._submit(i, None, device, True))[1]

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
    ) -> Iterator[FrameBatch]:
        """Stream ``FrameBatch(index, images, masks)`` over ``range(n_frames)[start:stop:step]``.

        The next ``prefetch`` frames are decoded in background threads while the
        caller works on the current one; ``masks`` is None without ``masks/`` or
        when ``masks=False``.
        """
        mode = self._mode(mode)
        indices = range(self.n_frames)[slice(start, stop, step)]
        return self._stream(indices, device, mode, bool(masks) and self.has_masks, max(0, int(prefetch)))

    def _stream(self, indices: range, device, mode: str, want_mask: bool, prefetch: int) -> Iterator[FrameBatch]:
        it = iter(indices)
        pending: deque = deque()

        def submit_next() -> None:
            i = next(it, None)
            if i is not None:
                pending.append((i, self._submit(i, mode, device, want_mask)))

        try:
            for _ in range(prefetch + 1):
                submit_next()
            while pending:
                i, job = pending.popleft()
                submit_next()
                imgs, ms = self._gather(job)
                yield FrameBatch(i, imgs, ms)
        finally:
            for _, (futs, _img, _mask) in pending:
                for f in futs:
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


# ----------------------------------------------------------------------------- writing
def _save_png(path: Path, arr: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        Image.fromarray(arr).save(tmp, format="PNG", compress_level=1)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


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
