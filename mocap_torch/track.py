"""``mocap-track``: a capture folder in, the 3D joint trajectory out (and its errors when there is ground truth).

Run ``mocap-track`` for the embedded default scene, ``mocap-track
capture.path=DIR`` for a capture folder; every choice is a Hydra override
(see ``conf/track.yaml`` and :mod:`mocap_torch.config`). Into the run folder
(``hydra.run.dir``) it writes:

- ``trajectory.trc``: the tracked joints (OpenSim TRC, metres, Z up), and
  ``trajectory.c3d`` (the same in millimetres, for biomechanics tools);
- ``overlay.mp4`` with ``output.video=true``: the model over the four views,
  a 2x2 mosaic at half resolution, every frame;
- ``states.csv``: per frame the pose, fit, ESS, cameras that saw the subject,
  the cameras skipped (absent from that frame: missing, blank or unreadable),
  and a ``flag`` (``ok``, ``weak``: the model explains the silhouettes poorly,
  ``unseen``: fewer than two cameras saw the subject, ``reinit``: searched anew);
- ``metrics.json`` and ``errors.csv`` when the capture has ground truth;
- ``error_over_time.png`` (occlusion intervals shaded), ``overlays/*.png``;
- ``run.json``: package version, git commit, seed, device, capture, timings,
  the cameras skipped and for how many frames.

Every file is written atomically (a temporary file, then a rename), and only
once the capture has been read and checked: a malformed capture ends with one
line naming the file and the problem (exit code 2) and leaves no outputs. An
interrupted run (Ctrl-C, SIGTERM or SIGHUP from a killed job) writes the
trajectory of the frames done and prints the command that goes on from there
(exit code 130, or 128 + the signal).
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .calibcheck import check_capture
from .errors import CaptureError

log = logging.getLogger("mocap_torch.track")

__all__ = ["run", "main", "resolve_capture", "git_commit", "config_hash", "is_complete"]


def config_hash(cfg) -> str:
    """A hash of everything that decides a run's result (the config without output and launcher settings)."""
    import hashlib

    from omegaconf import OmegaConf

    d = OmegaConf.to_container(cfg, resolve=True)
    for k in ("output", "hydra", "check"):  # what is written and checked, not what is computed
        d.pop(k, None)
    d.get("device", {}).pop("threads", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def is_complete(out_dir: str | Path, cfg) -> bool:
    """``out_dir`` already holds the finished results of this very config (a sweep being resumed)."""
    try:
        info = json.loads((Path(out_dir) / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(info.get("complete")) and info.get("config_hash") == config_hash(cfg) and (Path(out_dir) / "trajectory.trc").is_file()


def git_commit() -> str | None:
    """The commit of the source tree this package runs from, if it is a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5)
            return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return None


def resolve_capture(cfg) -> Path:
    """The capture folder a config names: ``capture.path``, a generated preset, or the default scene."""
    c = cfg.capture
    if c.path:
        return Path(os.path.expanduser(str(c.path)))
    from .synth import cached_scene, default_scene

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


def _atomic_json(path: Path, data) -> None:
    from .capture._io import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=2))


def _atomic_csv(path: Path, rows) -> None:
    """Write ``rows`` (header first) as CSV through a temporary file and a rename."""
    import io

    from .capture._io import atomic_write_text

    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _build(cfg, capture, device):
    from .body import load_body
    from .filter import FactoredFilter, make_diffusion
    from .scores import Likelihood

    height = cfg.body.height if cfg.body.height is not None else capture.scene.subject_height
    body = load_body(cfg.body.name, height=height, device=device)
    T = cfg.temperatures
    lk = cfg.likelihood
    lik = Likelihood(
        body, cfg.scores.name, T_P=T.P, T_C=T.C, T_O=T.O, path=lk.path, lookup=lk.lookup,
        n_along=lk.n_along, n_across=lk.n_across, n_outline=lk.n_outline, sigma=lk.sigma,
        union=lk.union, compile=lk.compile, profile=lk.profile,
    )  # fmt: skip
    lik.device_sync = device.type == "cuda"
    d = cfg.diffusion
    if d.name == "static":
        diffusion = make_diffusion("static", survivors=d.particles // d.points, points=d.points, span=d.span)
    else:
        diffusion = make_diffusion("adaptive", particles=d.particles, noise=d.noise, scheme=d.scheme)
    f = cfg.filter
    filt = FactoredFilter(
        body, lik, diffusion, capture.fps, estimate=f.estimate, orientation_lag=f.orientation_lag,
        predict=f.predict, predict_gain=f.predict_gain, turn_speed=f.turn_speed, lost_fit=f.lost_fit, lost_frames=f.lost_frames,
        init_grid=f.init_grid, init_passes=f.init_passes, root_parts=f.root_parts, seed=cfg.seed,
    )  # fmt: skip
    return body, lik, filt


def _background(cfg, capture, device, out_dir: Path):
    """The plate: ``background/`` if the capture has one, else estimated from the frames (and saved).

    The estimate samples ``observe.background_samples`` frames across the capture,
    each shrunk at once to the processing resolution (``observe.scale``) and kept
    as 8 bits, so a long high-resolution video costs a few frames' memory; per
    camera only the frames it has (present, not blank) are used. The plate is at
    the processing resolution, which the observation model takes as it is.
    """
    bg = capture.background(device=device)
    if bg is not None or capture.has_masks:
        return bg
    from PIL import Image

    from .capture._io import atomic_write
    from .observe import estimate_background
    from .observe.resize import processing_size, resize_images

    n = capture.n_frames
    k = max(1, min(cfg.observe.background_samples, n))
    idx = sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))
    (w, h), _ = processing_size(capture.image_size[0], capture.image_size[1], cfg.observe.scale)
    V = len(capture.camera_names)
    kept: list[list[torch.Tensor]] = [[] for _ in range(V)]
    for i in idx:
        b = capture.read(i, device=device, masks=False)
        small = (resize_images(b.images, (w, h)) * 255.0).round_().clamp_(0, 255).to(torch.uint8)
        for v in range(V):
            if bool(b.present[v]):
                kept[v].append(small[v])
        del b, small
    plates = []
    for v, name in enumerate(capture.camera_names):
        if not kept[v]:
            raise CaptureError(capture.image_path(v, 0) or capture.root, f"camera {name!r} has no usable frame among the {len(idx)} sampled for its background")
        plates.append(estimate_background(torch.stack(kept[v])[:, None])[0])
    bg = torch.stack(plates)
    folder = out_dir / "background"
    for name, img in zip(capture.camera_names, bg):
        arr = (img.permute(1, 2, 0).cpu().numpy() * 255).round().clip(0, 255).astype(np.uint8)
        pil = Image.fromarray(arr.squeeze(-1) if arr.shape[-1] == 1 else arr)
        atomic_write(folder / f"{name}.png", lambda f, pil=pil: pil.save(f, format="PNG"))
    log.info("no background plates: estimated from %d frames at %dx%d, saved to %s", len(idx), w, h, folder)
    return bg


class _Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP, turned into the KeyboardInterrupt path of Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _SignalGuard:
    """SIGINT, SIGTERM and SIGHUP (Ctrl-C, a killed job, a closed terminal) while tracking: a KeyboardInterrupt.

    While the results are written (:meth:`defer`), a first signal only says to wait
    and is remembered (:meth:`release` returns it); a second one interrupts.
    Installed only in the main thread (elsewhere Python allows no handlers).
    """

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self._old: dict = {}
        self._defer = False
        self.pending: int | None = None

    def _handler(self, signum, frame):
        if self._defer and self.pending is None:
            self.pending = signum
            print(f"mocap-track: {signal.Signals(signum).name}: writing the results of the frames done first (again to abort)", file=sys.stderr)
            return
        raise _Interrupted(signum)

    def __enter__(self) -> "_SignalGuard":
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name, None)
                if sig is None:
                    continue
                try:
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):
                    pass
        return self

    def __exit__(self, *exc) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old.clear()

    def defer(self) -> None:
        self._defer = True

    def release(self) -> int | None:
        self._defer = False
        return self.pending


def _resume_command(cfg, next_start: int, remaining: int | None, out: Path) -> str:
    """The command line that tracks on from frame ``next_start`` into a new run folder."""
    args = None
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            args = list(HydraConfig.get().overrides.task)
    except Exception:
        args = None
    if args is None:
        return f"track again with capture.start={next_start}" + (f" capture.frames={remaining}" if remaining is not None else "") + " into a new run folder"
    keep = [a for a in args if a.split("=", 1)[0].lstrip("+~") not in ("capture.start", "capture.frames")]
    keep.append(f"capture.start={next_start}")
    if remaining is not None:
        keep.append(f"capture.frames={remaining}")
    keep.append(f"hydra.run.dir={out}-from{next_start}")
    return "mocap-track " + " ".join(shlex.quote(a) for a in keep)


def run(cfg, out_dir: str | Path) -> dict:
    """Track the capture ``cfg`` names; write the outputs into ``out_dir``; return the summary dict.

    The capture is loaded and checked before ``out_dir`` is touched (a
    :class:`CaptureError` leaves it as it was). Cameras absent from a frame
    (missing, blank or unreadable) are left out of that frame's scores; the
    summary, ``run.json`` and ``states.csv`` say which and how often.
    """
    from .capture import load_capture
    from .config import validate

    validate(cfg)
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
    torch.manual_seed(cfg.seed)
    path = resolve_capture(cfg)
    capture = load_capture(path)  # every check of the folder, before anything is written
    try:
        with _SignalGuard() as guard:
            return _track(cfg, capture, path, out, device, guard, decode)
    finally:
        capture.close()


def _track(cfg, capture, path: Path, out: Path, device, guard: _SignalGuard, decode: str) -> dict:
    from tqdm import tqdm

    from .capture import Trc, write_trc
    from .metrics import evaluate, summarise
    from .observe import ObservationModel
    from .scores import FrameMaps

    start = int(cfg.capture.start)
    if start >= capture.n_frames:
        raise CaptureError(path, f"capture.start={start} but the capture has {capture.n_frames} frames")
    stop = capture.n_frames if cfg.capture.frames is None else min(capture.n_frames, start + int(cfg.capture.frames))
    out.mkdir(parents=True, exist_ok=True)
    body, lik, filt = _build(cfg, capture, device)
    o = cfg.observe
    obs_model = ObservationModel(
        scale=o.scale, threshold=o.threshold, morph_kernel=o.morph_kernel, edge_method=o.edge_method,
        edges=o.edges, distance_method=o.distance_method, max_distance=o.max_distance,
        background=_background(cfg, capture, device, out), background_method=o.background_method,
    ).to(device)  # fmt: skip
    cams = capture.cameras(device=device)
    # ---- calibration check (mocap_torch.calibcheck): do the first second's silhouettes agree in 3D? warns, never fails
    calib_check = None
    if cfg.check.calibration:
        ck = cfg.check
        calib_check = check_capture(
            capture, obs_model, cams, start=start, count=int(ck.calibration_frames), threshold=float(ck.calibration_threshold), device=device, logger=log
        ).to_dict()
    # ---- end of the calibration check
    cams_obs = None
    truth = capture.ground_truth
    overlay_dir = out / "overlays"
    every = int(cfg.output.overlay_every)

    video = _VideoWriter(out / "overlay.mp4", capture.fps) if cfg.output.video else None
    poses, joints, rows = [], [], []
    names = list(capture.camera_names)
    skipped: dict[str, dict[str, int]] = {}  # camera -> reason -> frames
    t_stage = {"frames": 0.0, "observations": 0.0, "diffusion": 0.0, "likelihood": 0.0, "init": 0.0, "overlays": 0.0}
    t_done: list[float] = []  # when each frame was finished
    at_steady: dict[str, float] = {}
    n = stop - start
    bar = tqdm(total=n, desc="tracking", unit="frame", disable=not cfg.output.progress, file=sys.stderr)
    t_begin = time.perf_counter()
    interrupted = False
    try:
        if decode == "process":
            from .capture.prefetch import process_frames

            stream = (_on(b, device) for b in process_frames(capture, start, stop, masks=True))
        else:
            stream = capture.frames(start=start, stop=stop, device=device, masks=True)
        t_wait = time.perf_counter()
        for batch in stream:
            t0 = time.perf_counter()
            t_stage["frames"] += t0 - t_wait  # waiting for the decoding threads
            obs = obs_model(batch.images, batch.masks)
            if cams_obs is None:
                cams_obs = cams.scaled(obs.scale)
                occ = None
                if cfg.likelihood.occluders and capture.scene.obstacles:
                    from .render.occluders import obstacle_depth

                    occ = obstacle_depth(cams_obs, capture.scene.obstacles, obs.size[1], obs.size[0])
            weight = None
            if batch.present is not None and not bool(batch.present.all()):
                weight = batch.present.to(device=device, dtype=obs.silhouette.dtype)  # absent cameras: flat scores
                for name, why in batch.dropped:
                    per = skipped.setdefault(name, {})
                    per[why] = per.get(why, 0) + 1
            maps = FrameMaps.from_observations(
                obs, cams_obs, camera_weight=weight, occluder_depth=occ, max_distance=cfg.observe.max_distance
            )
            t1 = time.perf_counter()
            res = filt.step(maps)
            t_stage["observations"] += t1 - t0
            for k, v in res.timings.items():
                t_stage[k] = t_stage.get(k, 0.0) + v
            pose = res.pose
            j = body.joints(pose[None])[0]
            poses.append(pose.cpu())
            joints.append(j.cpu())
            flag = "reinit" if res.reinitialised else ("unseen" if res.seen < 2 else ("weak" if res.fit < cfg.filter.lost_fit else "ok"))
            gone = "+".join(n for n, _ in batch.dropped)
            rows.append((batch.index, res.fit, res.ess, res.seen, int(res.reinitialised), int(res.turned), gone, flag))
            if video is not None:
                t2 = time.perf_counter()
                video.add(batch, cams, body, pose)
                t_stage["overlays"] += time.perf_counter() - t2
            if every and (len(poses) - 1) % every == 0:
                t2 = time.perf_counter()
                _overlay(overlay_dir, batch, cams, body, pose, truth, body.joint_names)
                t_stage["overlays"] += time.perf_counter() - t2
            bar.update(1)
            t_wait = time.perf_counter()
            t_done.append(t_wait)
            if len(t_done) == STEADY_AFTER:  # the stage times from here on are the steady state's
                at_steady = {**t_stage, **{f"likelihood.{k}": v for k, v in lik.timings.items()}}
            bar.set_postfix(fps=f"{len(poses) / max(t_wait - t_begin, 1e-9):.1f}", fit=f"{res.fit:.2f}")
    except KeyboardInterrupt as e:
        interrupted = getattr(e, "signum", None) or int(signal.SIGINT)
        bar.close()
        if not poses:
            if video is not None:
                video.abort()
            raise
        log.warning("interrupted (%s) after %d frames: writing what was tracked", signal.Signals(interrupted).name, len(poses))
    except BaseException:
        if video is not None:
            video.abort()
        raise
    finally:
        bar.close()
    if not poses:
        raise RuntimeError("no frame was tracked")
    guard.defer()  # a signal now waits until the results are written
    F = len(poses)
    J = np.stack([j.numpy() for j in joints]).astype(np.float64)
    fps_capture = capture.fps
    frame_numbers = np.arange(start, start + F) + 1
    try:  # the trajectory first: it is what an interrupted run must not lose
        write_trc(out / "trajectory.trc", Trc(list(body.joint_names), J, fps_capture, frame_numbers, (frame_numbers - 1) / fps_capture))
    finally:
        if video is not None:
            video.close()
    elapsed = time.perf_counter() - t_begin
    for k, v in lik.timings.items():
        t_stage[f"likelihood.{k}"] = v
    Q = np.stack([p.numpy() for p in poses]).astype(np.float64)
    from .capture.c3d_io import write_c3d

    write_c3d(out / "trajectory.c3d", list(body.joint_names), J, fps_capture)
    _write_states(out / "states.csv", body, Q, rows, fps_capture)
    tracked_fps = F / elapsed
    skipped_summary = {n: {"frames": sum(skipped[n].values()), **skipped[n]} for n in names if n in skipped}
    steady_fps = _steady_fps(t_done)
    summary = {
        "frames": F, "fps": tracked_fps, "fps_steady": steady_fps, "capture": str(path),
        "interrupted": bool(interrupted), "skipped_cameras": skipped_summary,
    }  # fmt: skip
    if interrupted:
        summary["signal"] = int(interrupted)
    metrics = None
    if truth is not None:
        occ = [(x.start - start, x.end - start) for x in capture.scene.occlusions if x.end > start and x.start < stop]
        sub = truth.select(truth.names)
        sub = Trc(sub.names, sub.xyz[start : start + F], sub.rate, sub.frame_numbers[start : start + F], sub.times[start : start + F])
        metrics = evaluate(J, list(body.joint_names), sub, cams.to("cpu"), occ, fps_capture)
        per_frame = metrics.pop("per_frame")
        metrics.update(fps=tracked_fps, fps_steady=steady_fps, frames=F)
        metrics["occlusions"] = [list(x) for x in occ]
        _atomic_json(out / "metrics.json", metrics)
        _write_errors(out / "errors.csv", per_frame, start)
        if cfg.output.plots:
            _plot_errors(out / "error_over_time.png", per_frame, occ, fps_capture)
        summary["metrics"] = metrics
    info = {
        "package": "mocap_torch",
        "version": __version__,
        "git_commit": git_commit(),
        "seed": int(cfg.seed),
        "device": str(device),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "capture": str(path),
        "frames": [start, start + F],
        "elapsed_s": elapsed,
        "fps": tracked_fps,
        "fps_steady": steady_fps,
        "stage_s": t_stage,
        "stage_s_steady": {k: v - at_steady[k] for k, v in t_stage.items() if k in at_steady} if at_steady else None,
        "steady_frames": max(len(t_done) - STEADY_AFTER, 0),
        "command": sys.argv,
        "config_hash": config_hash(cfg),
        "complete": not interrupted,
        "calibration_check": calib_check,
        "skipped_cameras": skipped_summary,
        "capture_warnings": list(capture.warnings),
    }
    _atomic_json(out / "run.json", info)
    late = guard.release()
    if late is not None and not interrupted:  # every frame was tracked: the results are complete
        summary["signal"] = int(late)
    text = summarise(metrics) if metrics else f"frames: {F}  speed: {tracked_fps:.1f} frames/s (no ground truth)"
    print(f"\nmocap-track: {path}\n{text}")
    if skipped_summary:
        print(_skipped_text(skipped_summary, F))
    print(f"results in {out}")
    if interrupted:
        remaining = None if cfg.capture.frames is None else stop - (start + F)
        print(
            f"interrupted: trajectory.trc holds frames {start}..{start + F - 1} ({F} of {stop - start}); to go on from frame {start + F}, run:\n"
            f"  {_resume_command(cfg, start + F, remaining, out)}"
        )
    return summary


def _skipped_text(skipped: dict, frames: int) -> str:
    """``cameras skipped: cam2 for 12 of 60 frames (8 missing, 4 blank)``."""
    parts = []
    for name, d in skipped.items():
        why = ", ".join(f"{d[r]} {r}" for r in ("missing", "blank", "unreadable") if d.get(r))
        parts.append(f"{name} for {d['frames']} of {frames} frames ({why})")
    return "cameras skipped: " + "; ".join(parts)


def _decode_mode(cfg) -> str:
    """``capture.decode``, or ``thread`` where this process cannot start the decoding process (a joblib worker)."""
    if cfg.capture.decode == "process":
        from .capture.prefetch import can_spawn

        if not can_spawn():
            log.debug("frames decoded in threads: this process cannot start the decoding process")
            return "thread"
    return cfg.capture.decode


def _on(batch, device):
    """A frame batch on ``device`` (the decoding process hands CPU tensors over)."""
    if device.type == "cpu":
        return batch
    masks = None if batch.masks is None else batch.masks.to(device)
    return batch._replace(images=batch.images.to(device), masks=masks)


STEADY_AFTER = 10  # frames: the first frame's search and torch.compile's warm-up are over


def _steady_fps(t_done: list[float], skip: int = STEADY_AFTER) -> float | None:
    """Frames per second after the first ``skip`` frames (the first frame's search and torch.compile's warm-up), or None for short runs."""
    if len(t_done) < 2 * skip:
        return None
    return (len(t_done) - skip) / max(t_done[-1] - t_done[skip - 1], 1e-9)


def _overlay(folder: Path, batch, cams, body, pose, truth, names) -> None:
    from PIL import Image

    from .capture._io import atomic_write

    from .render.draw import draw_model, mosaic

    folder.mkdir(exist_ok=True)
    t = None
    if truth is not None and batch.index < truth.n_frames:
        t = np.stack([truth.xyz[batch.index, truth.index(n)] if n in truth.names else np.full(3, np.nan) for n in names])
    views = draw_model(batch.images, cams, body, pose, truth=t)
    img = Image.fromarray(mosaic(views))
    atomic_write(folder / f"frame_{batch.index:06d}.png", lambda f: img.save(f, format="PNG"), sync=False)


class _VideoWriter:
    """The overlay mosaic of every frame into an mp4 (PyAV, H.264), written under a temporary name
    (``capture._io.atomic_path``) and renamed to ``overlay.mp4`` when closed; dropped by :meth:`abort`."""

    def __init__(self, path: Path, fps: float, scale: float = 0.5):
        from .capture._io import atomic_path

        self.path, self.fps, self.scale = path, fps, scale
        self._atomic = atomic_path(path)
        self.tmp = self._atomic.__enter__()
        self.container = None
        self.stream = None
        self._done = False

    def add(self, batch, cams, body, pose) -> None:
        import av
        import torch.nn.functional as F

        from .render.draw import draw_model, mosaic

        imgs = F.interpolate(batch.images.float(), scale_factor=self.scale, mode="area")
        frame = mosaic(draw_model(imgs, cams.scaled(self.scale), body, pose))
        if self.container is None:
            self.container = av.open(str(self.tmp), mode="w", format="mp4")
            from fractions import Fraction

            self.stream = self.container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1000))
            self.stream.width, self.stream.height = frame.shape[1] // 2 * 2, frame.shape[0] // 2 * 2
            self.stream.pix_fmt = "yuv420p"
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


def _write_states(path: Path, body, Q: np.ndarray, rows, fps: float) -> None:
    header = ["frame", "time", *body.dof_names, "fit", "ess", "cameras_seeing", "reinitialised", "turned", "cameras_skipped", "flag"]
    body_rows = [
        [idx, f"{idx / fps:.6f}", *(f"{x:.6f}" for x in q), f"{fit:.4f}", f"{ess:.2f}", seen, reinit, turned, gone, flag]
        for q, (idx, fit, ess, seen, reinit, turned, gone, flag) in zip(Q, rows)
    ]
    _atomic_csv(path, [header, *body_rows])


def _write_errors(path: Path, per_frame: dict, start: int) -> None:
    names = list(per_frame["joints_cm"])
    F = len(per_frame["joints_cm"][names[0]])
    header = ["frame", *(f"{n}_cm" for n in names), *(f"{n}_px" for n in names)]
    body_rows = [
        [start + i, *(f"{per_frame['joints_cm'][n][i]:.3f}" for n in names), *(f"{per_frame['pixels'][n][i]:.3f}" for n in names)]
        for i in range(F)
    ]
    _atomic_csv(path, [header, *body_rows])


def _plot_errors(path: Path, per_frame: dict, occlusions, fps: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    for name in ("Pelvis", "LKnee", "LAnkle"):
        if name in per_frame["joints_cm"]:
            e = np.asarray(per_frame["joints_cm"][name])
            ax.plot(np.arange(len(e)) / fps, e, label=name, lw=1.2)
    for a, b in occlusions:
        ax.axvspan(a / fps, b / fps, color="grey", alpha=0.3, lw=0)
    ax.axhline(10.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("3D error (cm)")
    ax.set_title("Tracking error over time (grey: occlusion intervals)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    from .capture._io import atomic_write

    try:
        atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    finally:
        plt.close(fig)


def _discard_hydra_only(out_dir, job_name: str) -> bool:
    """Remove the run folder when it holds only what Hydra wrote before the run failed (``.hydra/``, the job's log).

    A capture that fails its checks leaves no run folder behind; a folder with
    anything else in it (an earlier run's results, the user's files) is left as
    it is. Returns whether the folder is gone.
    """
    import shutil

    d = Path(out_dir)
    logname = f"{job_name}.log"
    try:
        entries = {p.name for p in d.iterdir()}
    except OSError:
        return not d.exists()
    if not entries <= {".hydra", logname}:
        return False
    hydra_dir = d / ".hydra"
    if hydra_dir.is_dir() and not {p.name for p in hydra_dir.iterdir()} <= {"config.yaml", "hydra.yaml", "overrides.yaml"}:
        return False
    root = logging.getLogger()
    for h in list(root.handlers):
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename).parent.resolve() == d.resolve():
            root.removeHandler(h)
            h.close()
    shutil.rmtree(hydra_dir, ignore_errors=True)
    try:
        (d / logname).unlink()
    except OSError:
        pass
    try:
        d.rmdir()
    except OSError:
        return False
    return True


def _hydra_entry():
    import hydra
    from hydra.core.hydra_config import HydraConfig

    from .config import ConfigError, register
    from .paths import config_dir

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
            _discard_hydra_only(out_dir, HydraConfig.get().job.name)
            print(f"mocap-track: {e}", file=sys.stderr)
            sys.exit(2)
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", int(signal.SIGINT))
            _discard_hydra_only(out_dir, HydraConfig.get().job.name)
            print(f"mocap-track: interrupted ({signal.Signals(signum).name}) before any frame was tracked: no results", file=sys.stderr)
            sys.exit(128 + signum)
        if "signal" in summary:  # interrupted: the frames done are written, the exit code says which signal
            sys.exit(128 + summary["signal"])
        return summary.get("metrics", {}).get("joints_cm", {}).get("Pelvis", {}).get("mean")

    _main()


def main() -> None:
    """Console entry point."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _hydra_entry()


if __name__ == "__main__":
    main()
