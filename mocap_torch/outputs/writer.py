"""The files of a run folder, each written atomically: what ``mocap-track`` leaves behind.

| file | what |
| --- | --- |
| ``trajectory.trc``, ``trajectory.c3d`` | the tracked joints (metres; millimetres in the C3D), smoothed with ``output.smooth`` |
| ``trajectory_raw.trc`` | with ``output.smooth``: the joints as tracked |
| ``uncertainty.csv`` | per frame and joint the particles' spread (cm) |
| ``states.csv`` | per frame the pose, fit, ESS, cameras, flags, spread, what the trajectory holds |
| ``metrics.json``, ``errors.csv``, ``error_over_time.png`` | with ground truth: errors and recovery |
| ``overlays/frame_*.png``, ``overlay.mp4`` | the model over the views |
| ``background/<cam>.png`` | the plates estimated when the capture has none |
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from PIL import Image

from ..capture import Trc, write_trc
from ..capture._io import atomic_write
from ..capture.c3d_io import write_c3d
from .overlay import VideoWriter, write_overlay
from .plots import plot_errors
from .tables import write_errors, write_json, write_states, write_uncertainty

__all__ = ["RunWriter", "write_background"]


def write_background(folder: Path, names, plates, sizes=None) -> Path:
    """``folder/background/<cam>.png`` of plates ``(V, C, h, w)`` in [0, 1]; returns that folder.

    ``sizes``: each camera's ``(w, h)`` where a rig mixes cameras (the plates padded at
    the right and bottom): each file is its camera's part.
    """
    folder = Path(folder) / "background"
    for v, (name, img) in enumerate(zip(names, plates)):
        if sizes is not None:
            img = img[:, : int(sizes[v][1]), : int(sizes[v][0])]
        arr = (img.permute(1, 2, 0).cpu().numpy() * 255).round().clip(0, 255).astype(np.uint8)
        pil = Image.fromarray(arr.squeeze(-1) if arr.shape[-1] == 1 else arr)
        atomic_write(folder / f"{name}.png", lambda f, pil=pil: pil.save(f, format="PNG"))
    return folder


class RunWriter:
    """Writes one run's outputs into ``folder``.

    Args:
        folder: the run folder (created).
        body: the tracked body model (joint and degree-of-freedom names, drawing).
        fps: the capture's frame rate.
        overlay_every: draw an overlay PNG every k-th tracked frame (0: never).
        video: write ``overlay.mp4`` (every frame).
        plots: write ``error_over_time.png`` with the metrics.
        truth: the ground truth (:class:`~mocap_torch.capture.Trc`) for the overlays' red dots, or None.
        video_scale: the video's views at this scale of the images given to :meth:`frame`.
        checkpoint_s: :meth:`checkpoint` rewrites ``trajectory.trc`` at most this often (seconds; 0: never).
    """

    def __init__(
        self, folder: Path, body, fps: float, overlay_every: int = 50, video: bool = False, plots: bool = True,
        truth: Trc | None = None, video_scale: float = 0.5, checkpoint_s: float = 0.0,
    ):  # fmt: skip
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.body, self.fps = body, float(fps)
        self.every, self.plots, self.truth = int(overlay_every), bool(plots), truth
        self.video = None
        self._video = bool(video)
        self.video_scale = float(video_scale)
        self._frames = 0
        self.checkpoint_s = float(checkpoint_s)
        self._next_checkpoint = time.perf_counter() + self.checkpoint_s
        self.checkpoints = 0

    def draws(self, k: int) -> bool:
        """Whether :meth:`frame` draws on the images of the run's ``k``-th frame (counted from 0)."""
        return self._video or bool(self.every and k % self.every == 0)

    def frame(self, images, cameras, index: int, pose) -> None:
        """The overlays of one tracked frame (capture frame ``index``, ``images (V, C, H, W)`` at the input size;
        None where :meth:`draws` says no)."""
        if self._video:
            if self.video is None:
                self.video = VideoWriter(self.folder / "overlay.mp4", self.fps, self.video_scale)
            self.video.add(images, cameras, self.body, pose)
        if self.every and self._frames % self.every == 0:
            write_overlay(self.folder / "overlays", index, images, cameras, self.body, pose, self._truth_at(index))
        self._frames += 1

    def _truth_at(self, index: int):
        t = self.truth
        if t is None or index >= t.n_frames:
            return None
        return np.stack([t.xyz[index, t.index(n)] if n in t.names else np.full(3, np.nan) for n in self.body.joint_names])

    def trajectory(self, joints: np.ndarray, start: int, name: str = "trajectory.trc") -> None:
        """``trajectory.trc`` (or ``name``) of joints ``(F, J, 3)`` (NaN: empty fields) from capture frame ``start``;
        the first thing written at the end."""
        frame_numbers = np.arange(start, start + joints.shape[0]) + 1
        write_trc(self.folder / name, Trc(list(self.body.joint_names), joints, self.fps, frame_numbers, (frame_numbers - 1) / self.fps))

    def checkpoint(self, joints, start: int, force: bool = False) -> bool:
        """``trajectory.trc`` of the frames tracked so far (``joints``: a list of ``(J, 3)``), when
        ``checkpoint_s`` has passed since the last one (or ``force``); whether it was written.

        Atomic, so that a run killed at any moment (SIGKILL, a machine that
        stops) leaves a whole TRC of the frames done. The next one waits at least
        20 times as long as this one took, so a long run's growing file never
        costs more than a twentieth of it.
        """
        now = time.perf_counter()
        if not joints or not (force or (self.checkpoint_s > 0 and now >= self._next_checkpoint)):
            return False
        self.trajectory(np.stack([np.asarray(j, dtype=np.float64) for j in joints]), start)
        took = time.perf_counter() - now
        self._next_checkpoint = time.perf_counter() + max(self.checkpoint_s, 20.0 * took)
        self.checkpoints += 1
        return True

    def close_video(self) -> None:
        if self.video is not None:
            self.video.close()

    def abort(self) -> None:
        """Drop what cannot be finished (the video)."""
        if self.video is not None:
            self.video.abort()

    def results(self, joints: np.ndarray, frames, trajectory=None) -> None:
        """``trajectory.c3d`` (of ``joints``, the trajectory.trc's), ``states.csv`` and ``uncertainty.csv`` of the tracked
        frames (:class:`~mocap_torch.tracker.TrackedFrame`); ``trajectory (F,)``: what trajectory.trc holds per frame."""
        names = list(self.body.joint_names)
        write_c3d(self.folder / "trajectory.c3d", names, joints, self.fps)
        write_states(self.folder / "states.csv", self.body.dof_names, frames, self.fps, names, trajectory)
        write_uncertainty(self.folder / "uncertainty.csv", names, frames, self.fps)

    def metrics(self, metrics: dict, per_frame: dict, start: int, occlusions) -> None:
        """``metrics.json``, ``errors.csv`` and (with ``plots``) ``error_over_time.png``."""
        write_json(self.folder / "metrics.json", metrics)
        write_errors(self.folder / "errors.csv", per_frame, start)
        if self.plots:
            plot_errors(self.folder / "error_over_time.png", per_frame, occlusions, self.fps)
