"""Videos of a capture folder: :class:`_VideoSource`, one camera's video demuxed at load
and decoded on demand by frame slot (a dropped frame leaves an empty slot).

PyAV is imported on first use; its errors become a
:class:`~mocap_torch.errors.CaptureError` naming the file (:func:`_av_problem`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError

__all__ = ["VIDEO_EXTENSIONS"]

VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv")


def _av_problem(e: Exception) -> str:
    """A PyAV error in a few words, without the path that the message names already."""
    strerror = getattr(e, "strerror", None)
    if strerror:
        return f"{strerror}; not a video, or a truncated or damaged one"
    return f"{type(e).__name__}: {e}"


class _VideoSource:
    """One video, addressed by frame slot: slot ``i`` is the frame shown at ``i`` frame periods after the first.

    At load the packets are read without decoding (cheap) to get every frame's
    timestamp; the frame period is their median spacing, so a dropped frame (a
    jump of two periods or more) leaves an empty slot instead of shifting the
    rest of the video out of step. Frames are then decoded in order with one open
    container, seeking (to the keyframe before, then decoding forward) only for
    random access.
    """

    SKIP = 48  # decode forward through at most this many frames instead of seeking

    def __init__(self, path: Path, size: tuple[int, int], name: str) -> None:
        """``size``: the calibrated ``(w, h)``; the video's own is :attr:`size` after the scan."""
        self.path, self.name = path, name
        self.calibrated = tuple(size)
        self.size: tuple[int, int] = tuple(size)  # the video's frames, read from the stream at the scan
        self.crop: tuple[int, int] = tuple(size)  # the camera's image: the frames are cropped to it (right, bottom)
        self._container = None
        self._decoder = None
        self._stream = None
        self._next: int | None = 0  # decode index of the frame the decoder yields next (None: unknown after a seek)
        self._last: tuple[int, np.ndarray] | None = None
        self.damaged: str | None = None  # the demuxer stopped early: why
        self._scan()

    @staticmethod
    def _av():
        import av

        return av

    def _scan(self) -> None:
        av = self._av()
        pts: list[int | None] = []
        try:
            with av.open(str(self.path)) as c:
                if not c.streams.video:
                    raise CaptureError(self.path, "no video stream")
                s = c.streams.video[0]
                w, h = s.codec_context.width, s.codec_context.height
                sized = bool(w and h)
                if sized:
                    self.size = self.crop = (int(w), int(h))
                tb = s.time_base
                try:
                    for p in c.demux(s):
                        if p.size and not getattr(p, "is_discard", False):
                            pts.append(p.pts)
                except Exception as e:  # a damaged file: keep the packets before the damage
                    self.damaged = getattr(e, "strerror", None) or f"{type(e).__name__}: {e}"
        except CaptureError:
            raise
        except Exception as e:
            raise CaptureError(self.path, f"cannot read the video ({_av_problem(e)})") from None
        if not pts:
            raise CaptureError(self.path, "the video has no frames" + (f" ({self.damaged})" if self.damaged else ""))
        if not sized:  # the stream does not say its size: the first frame does
            try:
                with av.open(str(self.path)) as c:
                    f = next(c.decode(c.streams.video[0]))
                    self.size = self.crop = (int(f.width), int(f.height))
            except Exception:
                pass  # taken as calibrated; a frame of another size is an error when it is decoded
        n = len(pts)
        self.fps: float | None = None
        if any(p is None for p in pts) or len(set(pts)) != n:
            # no usable timestamps: frames in decoding order, no gap detection, no seeking
            self._pts: list[int] | None = None
            self._k_of_pts: dict[int, int] = {}
            slots = np.arange(n)
        else:
            order = sorted(pts)
            self._pts = order
            self._k_of_pts = {p: k for k, p in enumerate(order)}
            d = np.diff(np.asarray(order, dtype=np.int64))
            period = float(np.median(d)) if len(d) else 1.0
            if tb and period > 0:
                self.fps = float(1.0 / (period * tb))
            slots = np.rint((np.asarray(order, dtype=np.float64) - order[0]) / period).astype(np.int64) if len(d) else np.zeros(1, np.int64)
            for k in range(1, n):  # jitter never puts two frames in one slot
                if slots[k] <= slots[k - 1]:
                    slots[k] = slots[k - 1] + 1
        self.n_decodable = n
        self._frame_of_slot = np.full(int(slots[-1]) + 1, -1, dtype=np.int64)
        self._frame_of_slot[slots] = np.arange(n)

    def pad(self, n_slots: int) -> None:
        """Extend to ``n_slots`` slots, the ones past the end empty (a video shorter than the others)."""
        if n_slots > len(self._frame_of_slot):
            self._frame_of_slot = np.concatenate([self._frame_of_slot, np.full(n_slots - len(self._frame_of_slot), -1, np.int64)])

    @property
    def n_slots(self) -> int:
        return len(self._frame_of_slot)

    def __len__(self) -> int:
        return self.n_slots

    def has(self, i: int) -> bool:
        return i < self.n_slots and self._frame_of_slot[i] >= 0

    def gaps(self) -> list[int]:
        """Empty slots before the last frame (dropped frames)."""
        last = int(np.nonzero(self._frame_of_slot >= 0)[0][-1])
        return np.nonzero(self._frame_of_slot[:last] < 0)[0].tolist()

    def _open(self) -> None:
        self.close()
        av = self._av()
        try:
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]
            self._stream.thread_type = "AUTO"
        except Exception as e:
            raise CaptureError(self.path, f"cannot open the video ({_av_problem(e)})") from None
        self._decoder = self._container.decode(self._stream)
        self._next = 0

    def _decode(self, want: int) -> tuple[int, object]:
        """The next decoded frame and its decode index."""
        try:
            frame = next(self._decoder)
        except StopIteration:
            raise CaptureError(self.path, f"the video ends before frame {want} of {self.n_decodable}") from None
        except Exception as e:
            raise CaptureError(self.path, f"cannot decode frame {want} ({type(e).__name__}: {e})") from None
        k = self._k_of_pts.get(frame.pts) if self._pts is not None and frame.pts is not None else None
        if k is None:
            if self._next is None:
                raise CaptureError(self.path, f"cannot place a decoded frame (timestamp {frame.pts}) after seeking")
            k = self._next
        self._next = k + 1
        return k, frame

    def _seek(self, k: int) -> None:
        """Position the decoder at or before decode index ``k`` (at the keyframe before it)."""
        if self._pts is None or k == 0:
            self._open()
            return
        try:
            self._container.seek(self._pts[k], stream=self._stream, backward=True, any_frame=False)
            self._decoder = self._container.decode(self._stream)
            self._next = None
        except Exception:
            self._open()

    def _convert(self, frame, k: int, reduce: int = 1) -> np.ndarray:
        """The decoded frame as rgb24, cropped to :attr:`crop` and shrunk ``reduce`` times.

        Shrunk, the decoder's scaler converts and averages in one pass (its area
        filter: the ``k x k`` block means, the pixel-centre convention of
        ``Cameras.scaled(1 / k)``), which costs no more than the conversion alone.
        """
        w, h = frame.width, frame.height
        if (w, h) != self.size:
            says = "calibration.toml says" if self.size == self.calibrated else "the video's first frames are"
            raise CaptureError(self.path, f"frame {k} is {w}x{h} but {says} {self.size[0]}x{self.size[1]}")
        if reduce == 1:
            arr = frame.to_ndarray(format="rgb24")
        else:
            arr = frame.reformat(w // reduce, h // reduce, "rgb24", interpolation="AREA").to_ndarray()
        cw, ch = self.crop[0] // reduce, self.crop[1] // reduce
        return arr if arr.shape[:2] == (ch, cw) else arr[:ch, :cw]

    def read(self, i: int, reduce: int = 1) -> np.ndarray | None:
        """The frame of slot ``i`` (rgb24, cropped to :attr:`crop`, shrunk ``reduce`` times), None for an empty slot."""
        if not self.has(i):
            return None
        k = int(self._frame_of_slot[i])
        if self._last is not None and self._last[0] == (k, reduce):
            return self._last[1]
        try:
            if self._container is None:
                self._open()
            if self._next is None or k < self._next or k - self._next > self.SKIP:
                self._seek(k)
            from_start = self._next == 0
            while True:
                kk, frame = self._decode(k)
                if kk == k:
                    break
                if kk > k:
                    if from_start:  # decoding in order went past it: the decoder dropped it
                        raise CaptureError(self.path, f"frame {k} does not decode (the decoder skipped it)")
                    self._open()  # the seek landed past it: decode from the start
                    from_start = True
        except BaseException:
            self.close()  # a decoder that failed is not trusted: the next read reopens the file
            raise
        arr = self._convert(frame, k) if reduce == 1 else self._convert(frame, k, reduce)
        self._last = ((k, reduce), arr)
        return arr

    def close(self) -> None:
        if self._container is not None:
            try:
                self._container.close()
            except Exception:
                pass
        self._container = self._decoder = self._stream = None
        self._next = 0
        self._last = None
