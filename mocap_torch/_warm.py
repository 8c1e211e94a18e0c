"""The frame decoding process, started before a command's own imports.

A ``mocap-track`` command of a 150-frame 640x480 capture spent its first 3.8 s
importing torch, Hydra and the package and building the tracker before it
started the decoding process (:class:`~mocap_torch.capture.prefetch.ProcessFrames`),
whose fresh interpreter then took another 2.2 s to import torch and decode a
frame: the body-shape pass waited 1.4 s for its frames (the suite's F1, on our
2-core machines). :func:`start`, called by the command's entry point before
anything heavy is imported, spawns that process at once; it imports what
decoding needs beside the parent's own imports (on the other core) and waits
for its job. The first ``ProcessFrames`` of the process takes it
(:func:`take`); a command that decodes in threads, or only one frame, never
does, and :func:`dismiss` (also at exit) ends it.

Only the standard library is imported here: the point is to start before torch.
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import os
import queue
import signal

__all__ = ["can_spawn", "start", "take", "dismiss", "track_main", "ignore_group_signals", "get_while", "GONE"]

_POLL_S = 0.5  # how often the waiting child checks that its parent is still there
_held: tuple | None = None  # (process, jobs, free, ready) of the started child, until taken
GONE = object()  # what get_while returns once the parent has gone


def ignore_group_signals() -> None:
    """In the decoding process: Ctrl-C or a killed job reach the whole process group; the parent handles
    them (writes what was tracked) and ends the child, which also ends when the parent is gone."""
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)


def get_while(q, parent: int):
    """In the decoding process: the next item of the queue ``q``, or :data:`GONE` once the process
    ``parent`` is no longer this one's parent."""
    while True:
        try:
            return q.get(timeout=_POLL_S)
        except queue.Empty:
            if os.getppid() != parent:
                return GONE


def can_spawn() -> bool:
    """Whether this process can start the decoding process.

    Not from a daemonic process (which may have no children), nor where another
    library has set a start method of its own (joblib's ``loky`` workers): a
    spawned child re-reads the global start method and fails on one it does not know.
    """
    return not mp.current_process().daemon and mp.get_start_method(allow_none=True) in (None, "spawn", "fork", "forkserver")


def start() -> bool:
    """Spawn the decoding process now, to wait for the job :class:`~mocap_torch.capture.prefetch.ProcessFrames`
    gives it. Returns whether one is started (False: already started, this process cannot spawn, or
    ``MOCAP_TORCH_WARM_DECODER=0``)."""
    global _held
    if _held is not None or os.environ.get("MOCAP_TORCH_WARM_DECODER", "1") == "0" or not can_spawn():
        return False
    ctx = mp.get_context("spawn")
    jobs, free, ready = ctx.Queue(), ctx.Queue(), ctx.Queue()
    proc = ctx.Process(target=_wait, args=(jobs, free, ready, os.getpid()), daemon=True, name="mocap-decode")
    proc.start()
    _held = (proc, jobs, free, ready)
    # before multiprocessing's own exit handler (registered earlier, so run later), which joins its
    # daemonic children without a timeout: a child still waiting for a job would be waited for forever
    atexit.register(dismiss)
    return True


def take() -> tuple | None:
    """The started process and its queues ``(process, jobs, free, ready)``, once; None where none was
    started, it was taken, or it has died."""
    global _held
    held, _held = _held, None
    if held is not None and not held[0].is_alive():
        _close(held)
        return None
    return held


def dismiss() -> None:
    """End a started process that was not taken (idempotent): it holds nothing but its imports."""
    held = take()
    if held is not None:
        held[0].kill()
        held[0].join(timeout=2.0)
        _close(held)


def _close(held: tuple) -> None:
    for q in held[1:]:
        q.cancel_join_thread()
        q.close()


def _wait(jobs, free, ready, parent: int) -> None:
    """The child: import the decoder, wait for its job ``(root, ranges, want_masks, images, masks, reduce)``
    (None: none will come), then decode it into the shared slots as a freshly spawned decoder does."""
    ignore_group_signals()
    from .capture import prefetch  # torch and the readers: the seconds this process is started early for

    job = get_while(jobs, parent)
    if job is None or job is GONE:
        return
    root, ranges, want_masks, images, masks, reduce = job
    prefetch._child(root, ranges, want_masks, images, masks, free, ready, parent, reduce)


def track_main() -> None:
    """``mocap-track``: the decoding process started, then the command (:func:`mocap_torch.track.main`) imported and run."""
    start()
    from .track import main

    main()
