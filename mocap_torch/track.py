"""``mocap-track``: a capture folder in, the 3D joint trajectory out (and its errors when there is ground truth).

Run ``mocap-track`` for the embedded default scene, ``mocap-track
capture.path=DIR`` for a capture folder; every choice is a Hydra override
(see ``conf/track.yaml`` and :mod:`mocap_torch.config`). The run folder
(``hydra.run.dir``) gets the files of :mod:`mocap_torch.outputs` and
``run.json`` (package version, git commit, seed, device, capture, timings,
the cameras skipped and for how many frames).

Every file is written atomically (a temporary file, then a rename), and only
once the capture has been read and checked: a malformed capture ends with one
line naming the file and the problem (exit code 2) and leaves no outputs. An
interrupted run (Ctrl-C, SIGTERM or SIGHUP from a killed job) writes the
trajectory of the frames done and prints the command that goes on from there
(exit code 130, or 128 + the signal).

This module is the thin entry point: the per-frame loop is
:class:`mocap_torch.tracker.Tracker`, the writers are :mod:`mocap_torch.outputs`,
signals, resuming and provenance are :mod:`mocap_torch.bookkeeping`.
"""

from __future__ import annotations

if __name__ == "__main__":  # python -m mocap_torch.track: the decoding process starts before the imports below
    from mocap_torch._warm import start as _start_decoder

    _start_decoder()

import dataclasses
import itertools
import json
import logging
import math
import os
import signal
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from tqdm import tqdm

from . import _warm
from ._exit import exit_now
from .bookkeeping import (
    STEADY_AFTER, SignalGuard, config_hash, discard_hydra_only, git_commit, is_complete, provenance, resume_command, steady_fps,
)  # fmt: skip
from .body import read_shape, write_shape
from .calibcheck import check_capture, frame_indices
from .capture import Trc, load_capture
from .capture.prefetch import ProcessFrames, can_spawn
from .config import ConfigError, TrackSettings, register, shape_groups, smoothing, validate
from .errors import CaptureError
from .metrics import evaluate, summarise
from .observe import estimate_capture_background, processing_size
from .observe.person import PersonModelMissing, person_detections, person_model_available
from .outputs import RunWriter, write_background, write_json
from .paths import config_dir
from .scores import allow_recompiles
from .smooth import smooth_trajectory
from .synth import cached_scene, default_scene
from .tracker import Tracker

log = logging.getLogger("mocap_torch.track")

__all__ = ["run", "main", "resolve_capture", "git_commit", "config_hash", "is_complete"]


def resolve_capture(cfg) -> Path:
    """The capture folder a config names: ``capture.path``, a generated preset, or the default scene."""
    c = cfg.capture
    if c.path:
        return Path(os.path.expanduser(str(c.path)))
    if c.preset:
        kw = {"preset": c.preset, "seed": c.scene_seed}
        if c.scene_frames:
            kw["frames"] = c.scene_frames
        return Path(cached_scene(**kw))
    return Path(default_scene())


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device=cuda was asked for but torch sees no CUDA device; use device=cpu or device=auto")
    return torch.device(name)


def _decode_mode(cfg) -> str:
    """``capture.decode``, or ``thread`` where this process cannot start the decoding process (a joblib worker)."""
    if cfg.capture.decode == "process" and not can_spawn():
        log.debug("frames decoded in threads: this process cannot start the decoding process")
        return "thread"
    return cfg.capture.decode


def run(cfg, out_dir: str | Path) -> dict:
    """Track the capture ``cfg`` names; write the outputs into ``out_dir``; return the summary dict.

    The capture is loaded and checked before ``out_dir`` is touched (a
    :class:`CaptureError` leaves it as it was). Cameras absent from a frame
    (missing, blank or unreadable) are left out of that frame's scores; the
    summary, ``run.json`` and ``states.csv`` say which and how often.
    """
    settings = validate(cfg)
    out = Path(out_dir)
    device = _device(cfg.device.name)
    decode = _decode_mode(cfg)
    if cfg.device.threads:
        torch.set_num_threads(int(cfg.device.threads))
    elif decode == "process" and device.type == "cpu":
        # the decoding process keeps a core busy: torch's threads waiting on it at
        # every parallel region cost more than they give (2 cores: 26.5 frames/s
        # with 1 thread, 18.8 with 2, scripts/benchmark.py)
        torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
    allow_recompiles()  # one process may track several configs (a joblib worker, a benchmark)
    torch.manual_seed(cfg.seed)
    path = resolve_capture(cfg)
    capture = load_capture(path)  # every check of the folder, before anything is written
    try:
        settings, reduce = plan(cfg, settings, capture)  # the processing sizes: a bad scale fails here, before anything is written
        try:
            smoothing(cfg).check_rate(capture.fps)
        except ValueError as e:
            raise ConfigError(f"output.{e}") from None
        with SignalGuard() as guard:
            return _track(cfg, settings, capture, path, out, device, guard, decode, reduce)
    finally:
        capture.close()
        _warm.dismiss()  # a decoding process started early and not taken (one frame, decoded in threads): ended


def plan(cfg, s: TrackSettings, capture) -> tuple[TrackSettings, int]:
    """The one processing scale of the capture's cameras, and how much its frames are shrunk as they are decoded.

    The scale is ``observe``'s for the largest camera (:meth:`ObserveSettings.rig_scale`:
    halved while the maps' longest side exceeds ``observe.max_side``), applied to every
    camera. A capture whose scale is ``1 / k`` (k an integer that divides every
    camera's size) is decoded straight to it (``capture.reduce``): videos by the
    decoder's area filter, which costs nothing beside its colour conversion, where
    converting and moving full-size frames and shrinking them cost most of a frame's
    time at 1088x1920; image files by ``k x k`` block means in the decoding process,
    as float32 equal to the bit to the tracker's own resize of the full-size frames
    (:func:`~mocap_torch.capture.png._shrink`), where that resize cost 3 ms of a
    640x480 four-camera frame. The settings returned then observe those frames at
    the scale left (1). ``observe.background_method=auto`` becomes ``shadow`` for image files
    and ``difference`` for videos: on a video-only capture (libx264, yuv420p) of our default
    scene the shadow's colour test made a 60-frame run worse (Pelvis / LKnee / LAnkle 4.2 / 4.5
    / 7.5 -> 4.8 / 6.1 / 9.5 cm), where on its PNG frames it made it better (with the plates
    4.4 / 4.5 / 6.8 -> 4.1 / 4.5 / 5.4; without, 5.3 / 7.3 / 14.3 -> 4.5 / 5.0 / 8.3).

    Raises:
        ConfigError: a scale that gives a camera a fractional processing size.
    """
    sizes = list(capture.image_sizes)
    try:
        scale = s.observe.rig_scale(sizes)
    except ValueError as e:
        shown = ", ".join(sorted({f"{w}x{h}" for w, h in sizes}))
        raise ConfigError(
            f"observe: {e} (the cameras are {shown}): choose an observe.scale that every camera's width and height "
            "times it is a whole number of, such as 0.5 or 0.25"
        ) from None
    k = 1
    n = round(1.0 / scale)
    if getattr(cfg.capture, "reduce", True) and n >= 2 and abs(1.0 / scale - n) < 1e-9 and capture.reduces(n):
        k = n
    observe = dataclasses.replace(s.observe, scale=scale * k, size=None, max_side=None)
    observe = dataclasses.replace(observe, background_method=observe.plate_method(videos=capture.source == "videos"))
    proc = [processing_size(w, h, scale)[0] for w, h in sizes]
    groups: dict = {}
    for name, (w, h), p in zip(capture.camera_names, sizes, proc):
        groups.setdefault(((w, h), p), []).append(name)
    asked = f"observe.size={list(s.observe.size)}" if s.observe.size is not None else f"observe.scale={s.observe.scale:g}"
    log.info(
        "processing at scale %g (%s%s): %s%s", scale, asked,
        "" if s.observe.size is not None or scale == s.observe.scale else f", halved for observe.max_side={s.observe.max_side}",
        "; ".join(f"{w}x{h} -> {p[0]}x{p[1]} ({', '.join(ns)})" for ((w, h), p), ns in groups.items()),
        f"; frames decoded at 1/{k}" if k > 1 else "",
    )  # fmt: skip
    return dataclasses.replace(s, observe=observe), k


def _uses_person(s: TrackSettings, capture) -> bool:
    """Whether the run needs the person model: ``observe.silhouette=person``, K, or ``auto`` on a capture without masks where it is installed.

    Fails (:class:`~mocap_torch.config.ConfigError`) when it is asked for and not
    installed, and when ``observe.silhouette=masks`` but the capture has none.
    """
    source = s.observe.silhouette
    if source == "masks" and not capture.has_masks:
        raise ConfigError(f"observe.silhouette=masks but {capture.root} has no masks/ (use auto, background or person)")
    wanted = [w for w, on in (("observe.silhouette=person", source == "person"), ("scores with K", "K" in s.likelihood.selected)) if on]
    if wanted:
        if not person_model_available():
            raise ConfigError(f"{' and '.join(wanted)} need the person model, which is not installed: pip install -e \".[person]\" (mediapipe==0.10.14)")
        return True
    return source == "auto" and not capture.has_masks and person_model_available()


def _person(s: TrackSettings, capture, start: int, stop: int, out: Path, progress: bool, reduce: int = 1):
    """The person model over the frames tracked, cached in the run folder (and the shared cache): (detections, seconds) or (None, 0)."""
    if not _uses_person(s, capture):
        return None, 0.0
    t0 = time.perf_counter()
    size, _ = s.observe.resolution(capture.image_size[0] // reduce, capture.image_size[1] // reduce)
    try:
        d = person_detections(capture, size, start, stop, run_dir=out, progress=progress)
    except PersonModelMissing as e:
        raise ConfigError(str(e)) from None
    return d.reduced(reduce), time.perf_counter() - t0  # the keypoints in the pixels of the frames tracked


class _IndexedObserver:
    """The tracker's observation stage for the calibration check, which reads frames ``indices`` in order (the person model's masks need the index)."""

    def __init__(self, tracker: Tracker, indices) -> None:
        self.tracker, self.indices = tracker, iter(indices)

    def __call__(self, images, masks=None, sizes=None):  # sizes: the tracker keeps its own
        return self.tracker.observe(images, masks, next(self.indices, None))[0]


def _background(s: TrackSettings, capture, device, out: Path, reduce: int = 1):
    """The plate: ``background/`` if the capture has one, else estimated from the frames and saved to the run folder.

    ``s`` observes the frames read with ``reduce`` (:func:`plan`). None where the
    silhouettes do not need one: the capture's masks (``auto``, ``masks``) or the
    person model's (``person``).
    """
    kw = {"reduce": reduce} if reduce != 1 else {}
    bg = capture.background(device=device, **kw)
    source = s.observe.silhouette
    if bg is not None or source == "person" or (capture.has_masks and source in ("auto", "masks")):
        return bg
    W, H = capture.image_size[0] // reduce, capture.image_size[1] // reduce
    size, scale = s.observe.resolution(W, H)
    bg = estimate_capture_background(capture, size, s.observe.background_samples, device=device, **kw)
    sizes = [processing_size(w // reduce, h // reduce, scale)[0] for w, h in capture.image_sizes]
    folder = write_background(out, capture.camera_names, bg, sizes if len(set(sizes)) > 1 else None)
    log.info("no background plates: estimated from %d frames at %s, saved to %s", min(s.observe.background_samples, capture.n_frames),
             "/".join(sorted({f"{w}x{h}" for w, h in sizes})), folder)  # fmt: skip
    return bg


def _shape_seconds(cfg, capture, start: int, stop: int) -> int:
    """``body.shape_seconds`` in frames of the run."""
    return max(1, min(stop - start, round(float(cfg.body.shape_seconds) * capture.fps)))


def _shape_stride(cfg, capture) -> int:
    """The start pass tracks every k-th frame: the smallest k that brings ``capture.fps`` to at most
    ``body.shape_rate`` (1 for a capture at or below it, or a rate of 0)."""
    rate = float(getattr(cfg.body, "shape_rate", 0.0) or 0.0)
    return max(1, math.ceil(capture.fps / rate - 1e-6)) if rate > 0 else 1


def _shape_window(cfg, s: TrackSettings, capture, start: int, stop: int) -> int:
    """How many of the first frames :func:`_body_shape` tracks: 0 where it tracks none (``body.shape=none``,
    too few frames to fit, a body file without ``filter.start=backward``)."""
    b = cfg.body
    if b.shape == "none":
        return 0
    n = _shape_seconds(cfg, capture, start, stop)
    tracked = len(range(0, n, _shape_stride(cfg, capture)))
    if b.shape != "auto":
        return n if tracked >= 2 and s.filter.start == "backward" else 0
    return n if tracked >= 3 else 0


def _body_shape(cfg, tracker: Tracker, capture, start: int, stop: int, device, out: Path, reduce: int = 1, batches=None, resume: bool = False) -> dict | None:
    """``body.shape``: fit the subject's proportions to the first seconds (``auto``), read them (a file), or keep the table (``none``).

    Returns what ``run.json`` records (None for ``none``); ``auto`` writes ``body_shape.json``.
    ``batches``: the frames of the first seconds (:func:`_shape_window` of them) where another
    reader has them (the decoding process); else they are read here.
    """
    b = cfg.body
    if b.shape == "none":
        return None
    t0 = time.perf_counter()
    n = _shape_seconds(cfg, capture, start, stop)
    stride = _shape_stride(cfg, capture)
    tracked = len(range(0, n, stride))  # the frames the start pass tracks
    if batches is None:
        batches = capture.frames(start=start, stop=start + n, step=stride, device=device, masks=True, reduce=reduce)
    if b.shape != "auto":
        try:
            tracker.body.set_shape(read_shape(os.path.expanduser(str(b.shape)), tracker.body))
        except ValueError as e:
            raise ConfigError(f"body.shape={b.shape}: {e}") from None
        log.info("body shape: read from %s", b.shape)
        # filter.start=backward as with auto: the first seconds tracked there and back, without the fit
        back = tracked >= 2 and tracker.start_pass(batches, stride, resume=resume)
        return {"fitted": False, "file": str(b.shape), "shape": tracker.body.shape, "lengths_m": tracker.body.segment_lengths(),
                "start_pass": bool(back), "stride": stride, "seconds": time.perf_counter() - t0}  # fmt: skip
    if tracked < 3:  # calibrate_shape needs three frames seen: do not track the start for nothing
        log.info("body shape: not fitted (%d frame%s tracked; the fit needs 3): the table scaled by the height", tracked, "" if tracked == 1 else "s")
        return {"fitted": False, "seconds": 0.0}
    # the body's size: a height the user gave is kept; scene.toml's is checked against the silhouettes; none known, measured
    height = "keep" if b.height is not None else ("check" if capture.scene.subject_height is not None else "measure")
    groups = shape_groups(b.shape_groups)
    unknown = sorted({n for g in groups for n in g} - set(tracker.body.shape_names))
    if unknown:
        raise ConfigError(f"body.shape_groups: {', '.join(unknown)} not a segment of the {tracker.body.name} model ({', '.join(tracker.body.shape_names)})")
    trade = getattr(b, "shape_trade", None)
    if trade is not None and trade not in tracker.body.shape_names:
        raise ConfigError(f"body.shape_trade: {trade!r} not a segment of the {tracker.body.name} model ({', '.join(tracker.body.shape_names)}), or null")
    if trade is not None and any(trade in g for g in groups):  # asked to be fitted: its own factor, not the groups' trade
        log.info("body shape: %s fitted on its own (body.shape_groups), not traded for the other groups (body.shape_trade)", trade)
        trade = None
    fit = tracker.calibrate_shape(batches, frames=int(b.shape_frames), spread=float(b.shape_spread), height=height, girth=str(getattr(b, "shape_girth", "keep")),
                                  groups=groups, trade=trade, stride=stride, resume=resume)
    seconds = time.perf_counter() - t0
    if fit is None:
        log.info("body shape: not fitted (the subject is not seen by two cameras in enough of the first %d frames): the table scaled by the height", n)
        return {"fitted": False, "seconds": seconds}
    h = fit.height
    if h.get("measured_m") is not None and h.get("scaled", 1.0) != 1.0:
        said = f"scene.toml says {capture.scene.subject_height:.2f} m" if height == "check" else "no height was given"
        (log.warning if height == "check" else log.info)(
            "body height: the silhouettes show a subject %.2f m tall (the top of their hull); %s (a body %.2f m tall): "
            "the body is scaled by %.3f (set body.height to keep a height)", h["measured_m"], said, h["given_m"], h["scaled"])  # fmt: skip
    record = write_shape(out / "body_shape.json", tracker.body, fit.frames, fit.objective, seconds, height=h, girth=fit.girth)
    lengths = ", ".join(f"{k} {v:.3f}" for k, v in record["lengths_m"].items())
    every = "" if stride == 1 else f" (one in {stride} tracked: body.shape_rate={float(b.shape_rate):g})"
    log.info("body shape: fitted on %d frames of the first %d%s in %.1f s (body_shape.json): %s m", len(fit.frames), n, every, seconds, lengths)
    return {"fitted": True, "stride": stride, **record}


def _track(cfg, s: TrackSettings, capture, path: Path, out: Path, device, guard: SignalGuard, decode: str, reduce: int = 1) -> dict:
    start = int(cfg.capture.start)
    if start >= capture.n_frames:
        raise CaptureError(path, f"capture.start={start} but the capture has {capture.n_frames} frames")
    stop = capture.n_frames if cfg.capture.frames is None else min(capture.n_frames, start + int(cfg.capture.frames))
    truth = capture.ground_truth
    _uses_person(s, capture)  # a wrong choice fails before anything is written
    out.mkdir(parents=True, exist_ok=True)
    o = cfg.output
    person, person_s = _person(s, capture, start, stop, out, o.progress, reduce)
    tracker = Tracker.build(
        s, capture.cameras(device=device, reduce=reduce), capture.fps, height=capture.scene.subject_height,
        background=_background(s, capture, device, out, reduce), obstacles=capture.scene.obstacles, seed=int(cfg.seed), person=person,
    )  # fmt: skip
    cams = tracker.cameras
    # overlay.mp4's views at the processing size, at most half the recorded one (320x240 for 640x480 cameras, as before)
    video_scale = min(0.5 * reduce, float(s.observe.scale))
    writer = RunWriter(out, tracker.body, capture.fps, o.overlay_every, o.video, o.plots, truth, video_scale, float(getattr(o, "checkpoint_s", 0.0)))
    # the decoding process starts now: its start-up overlaps with the calibration check, the shape fit and the
    # first frame, which is read here (a child importing torch took 2-3 s, longer than the check: a 1-frame run
    # waited 2 s for it)
    # it decodes the body-shape pass's first seconds but their first frame (which the tracker's own decoding
    # threads slowed: they share its interpreter's lock), then the run from the second frame on; each pass reads
    # its first frame itself, while the child starts or the run's first stretch is still to come
    window = _shape_window(cfg, s, capture, start, stop)
    stride = _shape_stride(cfg, capture)
    # the run takes the start pass's estimates of its frames but the last (Tracker.calibrate_shape's resume), and
    # the writer needs only the images of the overlays among them: the pass keeps those, and the run's stretch is
    # decoded from the pass's last frame (from the second with overlay.mp4, which draws every frame)
    resume = window >= 2 and stride == 1 and s.filter.start == "backward"
    run_from = start + window - 1 if resume and not o.video else start + 1
    head: list = []  # the start pass's batches of the frames before run_from (images only where the writer draws)
    decoder = None
    if decode == "process" and stop - start > 1:
        first = [(start + stride, start + window, stride)] if window else []  # the start pass's frames but its first
        decoder = ProcessFrames(capture, masks=True, reduce=reduce, ranges=first + [(max(run_from, start + 1), stop)])
    try:
        # the calibration check (mocap_torch.calibcheck): do the first second's silhouettes agree in 3D? warns, never fails
        calib_check = None
        if cfg.check.calibration:
            ck = cfg.check
            observer = tracker.observer if person is None else _IndexedObserver(tracker, frame_indices(capture.n_frames, capture.fps, start, int(ck.calibration_frames), 1.0))
            calib_check = check_capture(
                capture, observer, cams, start=start, count=int(ck.calibration_frames), threshold=float(ck.calibration_threshold),
                device=device, logger=log, reduce=reduce,
            ).to_dict()  # fmt: skip
        t_shape = time.perf_counter()
        shape_frames = None
        if decoder is not None and window:
            shape_frames = itertools.chain(
                capture.frames(start=start, stop=start + 1, device=device, masks=True, reduce=reduce), (_on(b, device) for b in decoder)
            )  # fmt: skip
            if run_from > start + 1:
                shape_frames = _keeping(shape_frames, head, run_from, writer.draws)
        shape_record = _body_shape(cfg, tracker, capture, start, stop, device, out, reduce, shape_frames, resume)
        t_shape = time.perf_counter() - t_shape
    except BaseException:
        if decoder is not None:
            decoder.close()
        raise
    frames = []
    names = list(capture.camera_names)
    skipped: dict[str, dict[str, int]] = {}  # camera -> reason -> frames
    t_stage = {"frames": 0.0, "observations": 0.0, "diffusion": 0.0, "likelihood": 0.0, "init": 0.0, "overlays": 0.0, "checkpoints": 0.0, "body_shape": t_shape}
    t_done: list[float] = []  # when each frame was finished
    at_steady: dict[str, float] = {}
    lik = tracker.likelihood
    bar = tqdm(total=stop - start, desc="tracking", unit="frame", disable=not o.progress, file=sys.stderr)
    t_begin = time.perf_counter()
    interrupted = False
    taken = 0  # frames whose estimates the start pass made (Tracker.start_frames)
    try:
        if decode == "process":
            if decoder is None or run_from == start + 1:
                first = capture.frames(start=start, stop=start + 1, device=device, masks=True, reduce=reduce)
            elif all(b.index in tracker.start_frames for b in head) and len(head) == run_from - start:
                first = head  # the start pass's estimates: their images only for the overlays
            else:  # the start pass kept no estimates (too few frames seen to fit): those frames are read here
                first = capture.frames(start=start, stop=run_from, device=device, masks=True, reduce=reduce)
            stream = itertools.chain(first, (_on(b, device) for b in decoder) if decoder is not None else ())
        else:
            stream = capture.frames(start=start, stop=stop, device=device, masks=True, reduce=reduce)
        joints: list = []  # per frame (J, 3), for the checkpoints of trajectory.trc
        t_wait = time.perf_counter()
        for batch in stream:
            t_stage["frames"] += time.perf_counter() - t_wait  # waiting for the decoded frames
            for name, why in batch.dropped:
                per = skipped.setdefault(name, {})
                per[why] = per.get(why, 0) + 1
            from_start = batch.index in tracker.start_frames  # estimated by the start pass: not tracked here
            taken += from_start
            f = tracker.step(batch.images, batch.masks, batch.present, batch.index, (n for n, _ in batch.dropped))
            guard.check()
            for k, v in f.timings.items():
                t_stage[k] = t_stage.get(k, 0.0) + v
            frames.append(f)
            joints.append(f.joints.numpy())
            t2 = time.perf_counter()
            writer.frame(batch.images, cams, batch.index, f.pose)
            t3 = time.perf_counter()
            t_stage["overlays"] += t3 - t2
            if writer.checkpoint(joints, start):
                t_stage["checkpoints"] += time.perf_counter() - t3
            bar.update(1)
            t_wait = time.perf_counter()
            if not from_start:  # fps_steady: the frames tracked here
                t_done.append(t_wait)
            if len(t_done) == STEADY_AFTER:  # the stage times from here on are the steady state's
                at_steady = {**t_stage, **{f"likelihood.{k}": v for k, v in lik.timings.items()}}
            bar.set_postfix(fps=f"{len(frames) / max(t_wait - t_begin, 1e-9):.1f}", fit=f"{f.fit:.2f}")
    except KeyboardInterrupt as e:
        interrupted = getattr(e, "signum", None) or int(signal.SIGINT)
        bar.close()
        if not frames:
            writer.abort()
            raise
        log.warning("interrupted (%s) after %d frames: writing what was tracked", signal.Signals(interrupted).name, len(frames))
    except BaseException:
        writer.abort()
        raise
    finally:
        bar.close()
        if decoder is not None:
            decoder.close()
    if not frames:
        raise RuntimeError("no frame was tracked")
    guard.defer()  # a signal now waits until the results are written
    F = len(frames)
    J = np.stack([f.joints.numpy() for f in frames]).astype(np.float64)  # as tracked
    smooth = smoothing(cfg)
    sm = smooth_trajectory(
        J, capture.fps, smooth, unseen=np.array([f.flag == "unseen" for f in frames]),
        restart=np.array([f.reinitialised for f in frames]), index=np.array([f.index for f in frames]),
    )  # fmt: skip
    try:  # the trajectory first: it is what an interrupted run must not lose
        writer.trajectory(sm.joints, start)
        if smooth.smooth != "none":
            writer.trajectory(J, start, "trajectory_raw.trc")
    finally:
        writer.close_video()
    elapsed = time.perf_counter() - t_begin + (t_shape if taken else 0.0)  # with the start pass that tracked them
    for k, v in lik.timings.items():
        t_stage[f"likelihood.{k}"] = v
    writer.results(sm.joints, frames, sm.status)
    tracked_fps = F / elapsed
    skipped_summary = {n: {"frames": sum(skipped[n].values()), **skipped[n]} for n in names if n in skipped}
    fps_steady = steady_fps(t_done)
    summary = {
        "frames": F, "fps": tracked_fps, "fps_steady": fps_steady, "capture": str(path),
        "interrupted": bool(interrupted), "skipped_cameras": skipped_summary,
    }  # fmt: skip
    if interrupted:
        summary["signal"] = int(interrupted)
    metrics = None
    if truth is not None:
        occ = [(x.start - start, x.end - start) for x in capture.scene.occlusions if x.end > start and x.start < stop]
        sub = truth.select(truth.names)
        sub = Trc(sub.names, sub.xyz[start : start + F], sub.rate, sub.frame_numbers[start : start + F], sub.times[start : start + F])
        metrics = evaluate(sm.joints, list(tracker.body.joint_names), sub, capture.cameras(), occ, capture.fps)  # trajectory.trc's, in pixels of the recorded images
        per_frame = metrics.pop("per_frame")
        metrics.update(fps=tracked_fps, fps_steady=fps_steady, frames=F)
        if smooth.smooth != "none":  # the tracked trajectory's (trajectory_raw.trc), to measure what smoothing did
            raw = evaluate(J, list(tracker.body.joint_names), sub, capture.cameras(), occ, capture.fps)
            raw.pop("per_frame")
            metrics["raw"] = raw
        metrics["smoothing"] = sm.summary(start)
        metrics["occlusions"] = [list(x) for x in occ]
        writer.metrics(metrics, per_frame, start, occ)
        summary["metrics"] = metrics
    info = {
        **provenance(cfg.seed, device),
        "capture": str(path),
        "frames": [start, start + F],
        "elapsed_s": elapsed,
        "fps": tracked_fps,
        "fps_steady": fps_steady,
        "stage_s": t_stage,
        "stage_s_steady": {k: v - at_steady[k] for k, v in t_stage.items() if k in at_steady} if at_steady else None,
        "steady_frames": max(len(t_done) - STEADY_AFTER, 0),
        "start_frames_taken": taken,
        "config_hash": config_hash(cfg),
        "complete": not interrupted,
        "calibration_check": calib_check,
        "body_shape": shape_record,
        "smoothing": sm.summary(start),
        "skipped_cameras": skipped_summary,
        "capture_warnings": list(capture.warnings),
        "processing": {  # the one scale of every camera, and each camera's maps (a rig may mix cameras)
            "scale": float(s.observe.scale) / reduce,
            "decoded_at": 1.0 / reduce,
            "sizes": {n: [round(w * s.observe.scale / reduce), round(h * s.observe.scale / reduce)] for n, (w, h) in zip(names, capture.image_sizes)},
        },
        "person_model": _person_summary(person, person_s, frames),
    }
    write_json(out / "run.json", info)
    late = guard.release()
    if late is not None and not interrupted:  # every frame was tracked: the results are complete
        summary["signal"] = int(late)
    text = summarise(metrics) if metrics else f"frames: {F}  speed: {tracked_fps:.1f} frames/s (no ground truth)"
    print(f"\nmocap-track: {path}\n{text}")
    if smooth.smooth != "none":
        print(_smoothing_text(sm.summary(start), metrics))
    if skipped_summary:
        print(_skipped_text(skipped_summary, F))
    print(f"results in {out}")
    if interrupted:
        remaining = None if cfg.capture.frames is None else stop - (start + F)
        print(
            f"interrupted: trajectory.trc holds frames {start}..{start + F - 1} ({F} of {stop - start}); to go on from frame {start + F}, run:\n"
            f"  {resume_command(start + F, remaining, out)}"
        )
    return summary


def _smoothing_text(s: dict, metrics: dict | None) -> str:
    """``smoothing: butterworth 6 Hz, order 4: 148 frames in 2 runs, 2 frames unseen left empty; raw ...``."""
    text = f"smoothing: {s['method']} {s['cutoff_hz']:g} Hz, order {s['order']}: {s['frames_smoothed']} frames in {len(s['runs'])} run{'' if len(s['runs']) == 1 else 's'}"
    if s["short_runs_left_raw"]:
        text += f", {s['frames_raw']} frames of runs too short ({s['padding_frames']} frames or fewer) left raw"
    if s["frames_empty"]:
        text += f", {s['frames_empty']} frames unseen or missing left empty"
    raw = (metrics or {}).get("raw")
    if raw:
        cells = [raw["joints_cm"].get(j, {}).get("mean") for j in ("Pelvis", "LKnee", "LAnkle")]
        text += "; before smoothing (trajectory_raw.trc) 3D cm mean Pelvis/LKnee/LAnkle " + " / ".join("-" if c is None else f"{c:.1f}" for c in cells)
    return text


def _person_summary(person, seconds: float, frames) -> dict | None:
    """run.json's ``person_model``: the detector, how often it found the subject (and agreed with the estimate), its cost."""
    if person is None:
        return None
    views = [f.person_views for f in frames if f.person_views >= 0]
    V = person.keypoints.shape[1]
    return {
        "detector": person.detector,
        "cache_key": person.key,
        "found_rate": person.detection_rate(),
        "used_rate": float(sum(views) / (V * len(views))) if views else None,
        "seconds": seconds,
    }


def _skipped_text(skipped: dict, frames: int) -> str:
    """``cameras skipped: cam2 for 12 of 60 frames (8 missing, 4 blank)``."""
    parts = []
    for name, d in skipped.items():
        why = ", ".join(f"{d[r]} {r}" for r in ("missing", "blank", "unreadable") if d.get(r))
        parts.append(f"{name} for {d['frames']} of {frames} frames ({why})")
    return "cameras skipped: " + "; ".join(parts)


def _keeping(batches, kept: list, stop: int, draws):
    """``batches`` as they come, each one before frame ``stop`` kept in ``kept`` too: its images and masks only
    where the writer ``draws(k)`` the ``k``-th frame of the run."""
    for k, b in enumerate(batches):
        if b.index < stop:
            kept.append(b if draws(k) else b._replace(images=None, masks=None))
        yield b


def _on(batch, device):
    """A frame batch on ``device`` (the decoding process hands CPU tensors over)."""
    if device.type == "cpu":
        return batch
    masks = None if batch.masks is None else batch.masks.to(device)
    return batch._replace(images=batch.images.to(device), masks=masks)


def _hydra_entry():
    register()

    @hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="track")
    def _main(cfg) -> float | None:
        """One job; returns the mean 3D Pelvis error in cm (the value a sweeper such as Optuna minimises), None without ground truth."""
        out_dir = HydraConfig.get().runtime.output_dir
        if cfg.resume and is_complete(out_dir, cfg):
            print(f"mocap-track: {out_dir} already holds this run's complete results: skipped (resume=false reruns it)")
            m = Path(out_dir) / "metrics.json"
            return json.loads(m.read_text())["joints_cm"]["Pelvis"]["mean"] if m.is_file() else None
        try:
            summary = run(cfg, out_dir)
        except (CaptureError, ConfigError) as e:
            discard_hydra_only(out_dir, HydraConfig.get().job.name)
            print(f"mocap-track: {e}", file=sys.stderr)
            sys.exit(2)
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", int(signal.SIGINT))
            discard_hydra_only(out_dir, HydraConfig.get().job.name)
            print(f"mocap-track: interrupted ({signal.Signals(signum).name}) before any frame was tracked: no results", file=sys.stderr)
            sys.exit(128 + signum)
        if "signal" in summary:  # interrupted: the frames done are written, the exit code says which signal
            sys.exit(128 + summary["signal"])
        return summary.get("metrics", {}).get("joints_cm", {}).get("Pelvis", {}).get("mean")

    _main()


def main() -> None:
    """Console entry point. A run that returns normally ends without the interpreter's teardown
    (:func:`~mocap_torch._exit.exit_now`: 1.6-2.0 s saved a command); one that exits with a code leaves as usual."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _hydra_entry()
    exit_now(0)


if __name__ == "__main__":
    main()
