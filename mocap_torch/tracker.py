"""The per-frame loop as an object: a frame's images in, the body's pose and joints out.

A :class:`Tracker` holds the body model, the observation stage, the
likelihood and the factored filter of one capture's cameras. Each
:meth:`Tracker.step` turns the frame's images into silhouettes and distance
maps (:mod:`mocap_torch.observe`), weights and moves the particles
(:mod:`mocap_torch.filter`) and returns a :class:`TrackedFrame`. It needs no
Hydra: build it from settings objects with :meth:`Tracker.build`, or from a
composed ``mocap-track`` config with :meth:`Tracker.from_config`.

Example::

    capture = load_capture("my_rig")
    tracker = Tracker.build(TrackSettings(...) or settings(cfg), capture.cameras(), capture.fps,
                            background=capture.background(), obstacles=capture.scene.obstacles)
    for batch in capture.frames():
        frame = tracker.step(batch.images, batch.masks, batch.present)
        print(frame.index, frame.joints[0])   # the pelvis
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from .body import BodyModel, load_body
from .cameras import Cameras
from .config import TrackSettings, settings as track_settings
from .filter import FactoredFilter
from .observe import ObservationModel
from .refine import ShapeFit, fit_shape
from .render.occluders import obstacle_depth
from .scores import FrameMaps, Likelihood
from .uncertainty import factor_spread, joint_factors

__all__ = ["Tracker", "TrackedFrame", "FLAGS"]

FLAGS = ("ok", "weak", "unseen", "reinit")


@dataclass
class TrackedFrame:
    """One frame's result.

    Attributes:
        index: the capture's frame index.
        pose: ``(D,)`` the estimate, on the CPU.
        joints: ``(J, 3)`` its joints (metres, world), on the CPU.
        fit: intersection over union of the estimate and the silhouettes (0..1).
        ess: effective sample size of the final weights.
        seen: cameras whose silhouette shows the subject.
        reinitialised: the subject was searched for anew this frame.
        turned: the particles were turned around (front/back confusion).
        flag: ``ok``; ``weak`` (the model explains the silhouettes poorly);
            ``unseen`` (fewer than two cameras see the subject); ``reinit``.
        cameras_skipped: the cameras absent from this frame (missing, blank, unreadable).
        timings: seconds per stage (``observations``, ``diffusion``, ``likelihood``, ``init``, ``spread``).
        spread_cm: ``(J,)`` per joint the weighted standard deviation (cm) of its position over the
            particles at the weighting of the joint's own factor (:func:`~mocap_torch.uncertainty.factor_spread`),
            on the CPU; None where it was not computed.
    """

    index: int
    pose: torch.Tensor
    joints: torch.Tensor
    fit: float
    ess: float
    seen: int
    reinitialised: bool
    turned: bool
    flag: str
    cameras_skipped: tuple[str, ...] = ()
    timings: dict = field(default_factory=dict)
    spread_cm: torch.Tensor | None = None


class Tracker:
    """Track one capture's frames.

    Args:
        body: the body model.
        observer: the observation stage (with the capture's background plate, if any).
        likelihood: the likelihood of poses against a frame's maps.
        filter: the factored particle filter.
        cameras: the capture's cameras at the input resolution (each of its own
            size where a rig mixes cameras: the images are then padded at the
            right and bottom to one batch, as ``Capture.frames`` gives them).
        obstacles: the known obstacles (``scene.toml``); model points behind them
            are left out of the scores when ``likelihood.settings.occluders``.
    """

    def __init__(self, body: BodyModel, observer: ObservationModel, likelihood: Likelihood, filter: FactoredFilter, cameras: Cameras, obstacles=()):
        self.body, self.observer, self.likelihood, self.filter = body, observer, likelihood, filter
        self.cameras = cameras
        self.obstacles = tuple(obstacles or ())
        self._scaled: tuple | None = None  # (cameras at the maps' resolution, occluder depth)
        self._owners: torch.Tensor | None = None  # each joint's own factor (uncertainty.joint_factors)
        groups = {tuple(s) for s in cameras.size.round().long().tolist()}
        self._sizes = cameras.size.round().long().tolist() if len(groups) > 1 else None  # a mixed rig: each camera's (w, h)
        self.frames = 0

    @classmethod
    def build(
        cls,
        s: TrackSettings,
        cameras: Cameras,
        fps: float,
        *,
        height: float | None = None,
        background: torch.Tensor | None = None,
        obstacles=(),
        seed: int = 0,
    ) -> "Tracker":
        """A tracker from settings objects; ``height`` (metres) scales the body when ``s.height`` is None."""
        device = cameras.device
        body = load_body(s.body, height=s.height if s.height is not None else height, device=device)
        likelihood = Likelihood(body, s.likelihood, compile=s.compile, profile=s.profile)
        filt = FactoredFilter(body, likelihood, s.diffusion, fps, s.filter, seed=seed)
        observer = ObservationModel(s.observe, background=background).to(device)
        return cls(body, observer, likelihood, filt, cameras, obstacles)

    @classmethod
    def from_config(cls, cfg, capture, device=None, background: torch.Tensor | None = None) -> "Tracker":
        """A tracker of ``capture`` from a composed ``mocap-track`` config (validated here)."""
        cams = capture.cameras(device=device)
        return cls.build(
            track_settings(cfg), cams, capture.fps, height=capture.scene.subject_height,
            background=background, obstacles=capture.scene.obstacles, seed=int(cfg.seed),
        )  # fmt: skip

    def maps(self, images: torch.Tensor, masks: torch.Tensor | None = None, present: torch.Tensor | None = None) -> FrameMaps:
        """The frame's :class:`~mocap_torch.scores.FrameMaps`: observations, scaled cameras, absent cameras, occluders."""
        obs = self.observer(images, masks) if self._sizes is None else self.observer(images, masks, sizes=self._sizes)
        if self._scaled is None:
            cams = self.cameras.scaled(obs.scale)
            occ = None
            if self.likelihood.settings.occluders and self.obstacles:
                occ = obstacle_depth(cams, self.obstacles, obs.size[1], obs.size[0])
            self._scaled = (cams, occ)
        cams, occ = self._scaled
        weight = None
        if present is not None and not bool(present.all()):
            weight = present.to(device=obs.silhouette.device, dtype=obs.silhouette.dtype)  # absent cameras: flat scores
        return FrameMaps.from_observations(obs, cams, camera_weight=weight, occluder_depth=occ, max_distance=self.observer.max_distance)

    def reset(self) -> None:
        """Forget the filter's state: the next frame is searched for anew."""
        self.filter.particles = self.filter.log_w = None
        self.filter.history.clear()
        self.filter._low_fit = 0
        self.frames = 0

    def calibrate_shape(self, batches, frames: int = 8, min_cameras: int = 2, **fit) -> ShapeFit | None:
        """The subject's proportions from the first frames: tracks ``batches`` (frame batches of the
        capture's start), fits the body's shape to ``frames`` of them spread over it, takes it, and resets.

        Only frames that at least ``min_cameras`` cameras see count; with fewer
        than 3 such frames nothing is fitted (None). Keywords go to
        :func:`~mocap_torch.refine.fit_shape`. The body keeps its shape unless
        the fit explains those frames better.
        """
        seen = []
        for b in batches:
            maps = self.maps(b.images, b.masks, b.present)
            res = self.filter.step(maps)
            if res.seen >= min_cameras and not res.reinitialised:
                seen.append((maps, res.pose, b.index))
        self.reset()
        if len(seen) < 3:
            return None
        pick = sorted(set(torch.linspace(0, len(seen) - 1, min(frames, len(seen))).round().long().tolist()))
        result = fit_shape(self.likelihood, torch.stack([seen[i][1] for i in pick]), [seen[i][0] for i in pick], self.filter.step_size, **fit)
        result.frames = tuple(int(seen[i][2]) for i in pick)
        self.body.set_shape(result.shape)
        return result

    def step(self, images: torch.Tensor, masks: torch.Tensor | None = None, present: torch.Tensor | None = None, index: int | None = None, skipped=()) -> TrackedFrame:
        """Track one frame of images ``(V, C, H, W)`` (and masks ``(V, 1, H, W)``); ``present (V,)`` False for absent cameras."""
        t0 = time.perf_counter()
        maps = self.maps(images, masks, present)
        t1 = time.perf_counter()
        res = self.filter.step(maps)
        pose = res.pose
        joints = self.body.joints(pose[None])[0]
        flag = "reinit" if res.reinitialised else ("unseen" if res.seen < 2 else ("weak" if res.fit < self.filter.settings.lost_fit else "ok"))
        t2 = time.perf_counter()
        if self._owners is None:
            self._owners = joint_factors(self.body)
        spread = factor_spread(self.body, self.filter.stages, self._owners)  # the particles' spread per joint, cm
        timings = {"observations": t1 - t0, **res.timings, "spread": time.perf_counter() - t2}
        out = TrackedFrame(
            self.frames if index is None else int(index), pose.cpu(), joints.cpu(), res.fit, res.ess, res.seen,
            res.reinitialised, res.turned, flag, tuple(skipped), timings, spread.cpu(),
        )  # fmt: skip
        self.frames += 1
        return out
