"""Frames decoded in a child process and handed over through shared memory.

:meth:`Capture.frames` decodes ahead in threads of the caller's process. PNG
and video decoders hold Python's GIL for part of their work, and every time
the tracker's thread gives the GIL up around a torch operation (thousands per
frame) a decoding thread may take it and keep it until the interpreter's
switch interval: measured on two cores, the tracker's observation stage ran
1.5 to 3x slower beside its own decoding threads than alone. A child process
has a GIL of its own.

:func:`process_frames` yields the same :class:`~.reader.FrameBatch` stream as
``Capture.frames``: the child opens the capture (already checked by the
caller), streams it with its decoding threads and copies each frame into one
of its shared-memory slots (8-bit, a quarter of the bytes; up to 64 frames
ahead, :func:`slot_count`), which the caller converts to float32 and gives back. Errors in the child come back as the same
exception (a :class:`~mocap_torch.errors.CaptureError` stays one); a child
that dies is reported, never waited for forever.
"""

from __future__ import annotations

import logging
import math
import os
import queue
from pathlib import Path
from typing import Iterator

import torch

from .. import _warm
from .._warm import can_spawn
from ..errors import CaptureError
from .reader import Capture, FrameBatch

__all__ = ["process_frames", "ProcessFrames", "can_spawn", "slot_count", "shared_empty"]

_POLL_S = 0.5  # how often a waiting side checks that the other is still there
SLOT_BUDGET = 256 * 2**20  # bytes of shared memory the slots may take (and at most half of what /dev/shm has free)
MAX_SLOTS = 64


def slot_count(slot_bytes: int, frames: int, budget: int = SLOT_BUDGET, shm: str = "/dev/shm") -> int:
    """How many frames the child may decode ahead: as many slots of ``slot_bytes`` as ``budget`` holds (and half
    the free space of ``shm`` where it exists: a container's is often 64 MB), at most :data:`MAX_SLOTS` and
    ``frames``, at least 3. While the tracker is busy elsewhere (its start, the calibration check, the shape fit,
    the pass back to the first frame) the child decodes into them; with 3 slots it waited, and the tracker then
    waited for the frames it would have decoded (decoding four 640x480 PNGs took longer than tracking them)."""
    try:
        st = os.statvfs(shm)
        budget = min(budget, st.f_bavail * st.f_frsize // 2)
    except (OSError, AttributeError):
        pass
    return int(max(3, min(MAX_SLOTS, frames, budget // max(int(slot_bytes), 1))))


def shared_empty(shape: tuple, dtype: torch.dtype) -> torch.Tensor:
    """An uninitialised CPU tensor in shared memory, made there: ``torch.empty(shape).share_memory_()`` makes the
    tensor in private memory, then a shared copy of it, touching every page twice (the 64 slots of a 640x480
    capture decoded at 1/2, 236 MB, took 0.25-0.39 s of the command, against 0.07 made in place). Where torch has
    no ``UntypedStorage._new_shared`` (its own multiprocessing's maker), the copy it is."""
    new_shared = getattr(torch.UntypedStorage, "_new_shared", None)
    if new_shared is None:
        return torch.empty(shape, dtype=dtype).share_memory_()
    n = math.prod(shape)
    storage = new_shared(n * torch.empty((), dtype=dtype).element_size())
    return torch.empty(0, dtype=dtype).set_(storage, 0, shape)


def _child(root: str, ranges: tuple, want_masks: bool, images, masks, free, ready, parent: int, reduce: int = 1) -> None:
    """The decoding process: stream the capture's ``ranges`` of frames, one after the other, into the shared slots."""
    _warm.ignore_group_signals()
    logging.getLogger("mocap_torch").setLevel(logging.ERROR)  # the parent has said what loading says
    torch.set_num_threads(1)
    cap = None
    try:
        cap = Capture(root, validate_images=False)
        for part, (start, stop, step) in enumerate(ranges):
            for batch in cap.frames(start=start, stop=stop, step=step, masks=want_masks, dtype=images.dtype, reduce=reduce):
                k = _warm.get_while(free, parent)
                if k is None or k is _warm.GONE:
                    return
                images[k].copy_(batch.images)
                if want_masks and batch.masks is not None:
                    masks[k].copy_(batch.masks)
                present = None if batch.present is None else batch.present.tolist()
                ready.put(("frame", k, batch.index, batch.masks is not None, present, tuple(batch.dropped), part))
            ready.put(("end", part))
    except BaseException as e:  # noqa: BLE001 - everything goes back to the parent
        try:
            ready.put(("error", e))
        except Exception:
            ready.put(("error", RuntimeError(f"{type(e).__name__}: {e}")))
    finally:
        if cap is not None:
            cap.close()


class ProcessFrames:
    """``capture.frames(start, stop, masks=masks, reduce=reduce)`` decoded in a child process that starts now,
    or in the one the command's entry point started before its imports (:mod:`mocap_torch._warm`).

    Made before other work (a calibration check, a body-shape fit), the
    child's start-up (a fresh interpreter importing torch: seconds) overlaps
    with it and the first frames are ready when asked for. Iterate it once;
    :meth:`close` (or ``with``) ends the child, iterated or not.

    ``ranges`` (``[(start, stop), ...]`` or ``(start, stop, step)``, instead of ``start`` and ``stop``): several
    stretches of the capture, decoded one after the other by the same child (the
    body-shape pass's first seconds, then the run): each iteration yields the next
    stretch (the rest of one left unread is skipped), and the child ends after the last.
    """

    def __init__(self, capture: Capture, start: int = 0, stop: int | None = None, masks: bool = True, slots: int | None = None, reduce: int = 1,
                 ranges=None):  # fmt: skip
        self.capture = capture
        if ranges is None:
            ranges = [(start, stop)]
        ranges = tuple((int(r[0]), capture.n_frames if r[1] is None else min(int(r[1]), capture.n_frames), int(r[2]) if len(r) > 2 else 1) for r in ranges)
        if any(step < 1 for *_, step in ranges):
            raise ValueError(f"ProcessFrames: a range's step must be >= 1, got {ranges}")
        if not ranges:
            raise ValueError("ProcessFrames needs at least one range of frames")
        self._parts, self._next = len(ranges), 0  # stretches in all; the next one to yield
        reduce = capture._reduce(reduce)
        V, (w, h) = len(capture.camera_names), capture.image_size
        w, h = w // reduce, h // reduce
        want_masks = bool(masks) and capture.has_masks
        # 8-bit: a quarter of the bytes; image files decoded at 1/k come as float32 block means (as many bytes as
        # the full-size 8-bit frame), whose 8-bit rounding moved the accuracy suite's errors
        self._float = reduce > 1 and capture.source != "videos"
        if slots is None:  # by memory (see slot_count): 4 bytes a value as float32, 1 as 8-bit; the masks float32
            slot_bytes = V * h * w * (3 * (4 if self._float else 1) + (4 if want_masks else 0))
            slots = slot_count(slot_bytes, sum(len(range(a, b, k)) for a, b, k in ranges))
        self.slots = int(slots)
        self.images = shared_empty((slots, V, 3, h, w), torch.float32 if self._float else torch.uint8)
        self.masks = shared_empty((slots, V, 1, h, w), torch.float32) if want_masks else None
        warm = _warm.take()  # the process the command's entry point started before its imports, where it did
        if warm is not None:
            # the job queue is kept as long as the child: a queue freed before a child just spawned has read
            # its handles unlinks their semaphores under it
            self.proc, self._jobs, self.free, self.ready = warm
            self._jobs.put((str(capture.root), ranges, want_masks, self.images, self.masks, reduce))
        else:
            ctx = torch.multiprocessing.get_context("spawn")
            self._jobs = None
            self.free, self.ready = ctx.Queue(), ctx.Queue()
            self.proc = ctx.Process(
                target=_child,
                args=(str(capture.root), ranges, want_masks, self.images, self.masks, self.free, self.ready, os.getpid(), reduce),
                daemon=True,
                name="mocap-decode",
            )
            self.proc.start()
        for k in range(slots):
            self.free.put(k)
        self._closed = False

    def __enter__(self) -> "ProcessFrames":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[FrameBatch]:
        part, self._next = self._next, self._next + 1
        if part >= self._parts:
            raise RuntimeError(f"ProcessFrames has {self._parts} range(s) of frames, all of them iterated")
        done = False  # this stretch read (or left), with stretches after it: the child goes on
        try:
            while True:
                while True:
                    try:
                        msg = self.ready.get(timeout=_POLL_S)
                        break
                    except queue.Empty:
                        if not self.proc.is_alive():
                            raise CaptureError(Path(self.capture.root), f"the frame decoding process died (exit code {self.proc.exitcode})") from None
                if msg[0] == "error":
                    raise msg[1]
                if msg[0] == "end":
                    if msg[1] < part:  # an earlier stretch, left unread
                        continue
                    done = part + 1 < self._parts
                    return
                _, k, index, has_masks, present, dropped, of = msg
                if of < part:
                    self.free.put(k)
                    continue
                batch = FrameBatch(
                    index,
                    self.images[k].clone() if self._float else self.images[k].float().div_(255.0),  # as Capture.frames gives them (the same float32 values)
                    self.masks[k].clone() if has_masks else None,
                    None if present is None else torch.tensor(present, dtype=torch.bool),
                    dropped,
                )
                self.free.put(k)  # copied out: the child may decode into it again
                try:
                    yield batch
                except GeneratorExit:  # left unread: the stretches after it may still be read
                    done = part + 1 < self._parts
                    raise
        finally:
            if not done:
                self.close()

    def close(self) -> None:
        """End the child (it stops at its next frame) and release the queues; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.free.put(None)
        except Exception:
            pass
        self.proc.join(timeout=2.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=2.0)
        for q in (self.free, self.ready, *([self._jobs] if self._jobs is not None else [])):
            q.cancel_join_thread()  # nothing left in them matters
            q.close()


def process_frames(
    capture: Capture, start: int = 0, stop: int | None = None, masks: bool = True, slots: int | None = None, reduce: int = 1
) -> Iterator[FrameBatch]:
    """``capture.frames(start, stop, masks=masks, reduce=reduce)`` (CPU float32 frames), decoded in a child process.

    The child sends 8-bit frames; the batches hold float32 images in [0, 1],
    the same values ``Capture.frames`` gives. The child starts at the first
    ``next()``; :class:`ProcessFrames` starts it at once.
    """
    with ProcessFrames(capture, start, stop, masks, slots, reduce) as frames:
        yield from frames
