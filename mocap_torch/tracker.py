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

import contextlib
import dataclasses
import time
from collections import Counter
from dataclasses import dataclass, field

import torch

from ._checks import check_choice
from .body import BodyModel, head_top, load_body
from .cameras import Cameras
from .config import TrackSettings, settings as track_settings
from .filter import FactoredFilter
from .observe import ObservationModel
from .observe.person import PersonDetections, agrees_with_estimate, consistent_views, map_keypoints
from .refine import ShapeFit, fit_shape, girth_from_area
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
        person_views: cameras where the person model found the tracked subject (-1: no person model).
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
    person_views: int = -1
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
        person: the person model's results for the capture
            (:func:`~mocap_torch.observe.person.person_detections`), or None: its
            masks go to the observation stage and its keypoints to K, for the frames
            it covers (pass the frame ``index`` to :meth:`step`). Only the tracked
            subject counts: a camera's detection is used only while it agrees with
            the previous estimate (:func:`~mocap_torch.observe.person.agrees_with_estimate`;
            every detection at the start and after a frame fewer than two cameras saw).
        others: the ensemble's other filters (``filter.ensemble``): from :meth:`step`'s start they
            track beside ``filter``, on the same maps, and each frame's result is the one that
            fits the silhouettes best. The start pass (:meth:`calibrate_shape`, :meth:`start_pass`)
            is ``filter``'s alone; every filter starts from where it ends.
    """

    def __init__(
        self, body: BodyModel, observer: ObservationModel, likelihood: Likelihood, filter: FactoredFilter, cameras: Cameras, obstacles=(),
        person: PersonDetections | None = None, others=(),
    ):  # fmt: skip
        self.body, self.observer, self.likelihood, self.filter = body, observer, likelihood, filter
        self.filters = (filter, *others)
        self.cameras = cameras
        self.obstacles = tuple(obstacles or ())
        self.person = person
        self._scaled: tuple | None = None  # (cameras at the maps' resolution, occluder depth)
        self._owners: torch.Tensor | None = None  # each joint's own factor (uncertainty.joint_factors)
        groups = {tuple(s) for s in cameras.size.round().long().tolist()}
        self._sizes = cameras.size.round().long().tolist() if len(groups) > 1 else None  # a mixed rig: each camera's (w, h)
        self._last_joints: torch.Tensor | None = None  # the previous estimate's joints: which detection is the subject
        self._person_views = -1
        self._kept: dict[int, FrameMaps] = {}  # the start pass's maps, by frame index, for the run's own pass over those frames
        self.start_frames: dict[int, TrackedFrame] = {}  # the start pass's estimates that the run takes as they are (resume)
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
        person: PersonDetections | None = None,
    ) -> "Tracker":
        """A tracker from settings objects; ``height`` (metres) scales the body when ``s.height`` is None."""
        device = cameras.device
        body = load_body(s.body, height=s.height if s.height is not None else height, device=device)
        likelihood = Likelihood(body, s.likelihood, compile=s.compile, profile=s.profile, native=s.native)
        # the ensemble's filters: each its own random draws (seeds far apart: another run's seed is not one of them)
        filters = [FactoredFilter(body, likelihood, s.diffusion, fps, s.filter, seed=seed + 7919 * k) for k in range(s.filter.ensemble)]
        observer = ObservationModel(s.observe, background=background).to(device)
        return cls(body, observer, likelihood, filters[0], cameras, obstacles, person, filters[1:])

    @classmethod
    def from_config(cls, cfg, capture, device=None, background: torch.Tensor | None = None) -> "Tracker":
        """A tracker of ``capture`` from a composed ``mocap-track`` config (validated here)."""
        cams = capture.cameras(device=device)
        return cls.build(
            track_settings(cfg), cams, capture.fps, height=capture.scene.subject_height,
            background=background, obstacles=capture.scene.obstacles, seed=int(cfg.seed),
        )  # fmt: skip

    def _person(self, index: int | None, present: torch.Tensor | None):
        """Frame ``index``'s person model results, the cameras that disagree with the estimate left out: (landmarks, masks, found) or None."""
        if self.person is None or index is None or not self.person.covers(int(index)):
            self._person_views = -1
            return None
        device = self.cameras.device
        lm, pmask, found = self.person.frame(int(index), device)
        if present is not None:
            found = found & present.to(device=device, dtype=torch.bool)
        if self._last_joints is not None:
            uv, _ = self.cameras.project(self._last_joints.to(device=device, dtype=self.cameras.dtype))  # (J, V, 2)
            found = found & agrees_with_estimate(lm.to(uv.dtype), uv.transpose(0, 1))
        else:  # no estimate yet: the person most cameras agree on
            found = found & consistent_views(lm.to(self.cameras.dtype), self.cameras)
        self._person_views = int(found.sum())
        return lm, pmask, found

    def _person_silhouettes(self, masks) -> bool:
        """The silhouettes are the person model's alone (``person``, or ``auto`` with neither masks nor a plate)."""
        src = self.observer.settings.silhouette
        return src == "person" or (src == "auto" and masks is None and self.observer.background is None)

    def observe(self, images: torch.Tensor, masks: torch.Tensor | None = None, index: int | None = None, present: torch.Tensor | None = None):
        """The frame's :class:`~mocap_torch.observe.Observations` (with the person model's masks of frame ``index``), and its person results."""
        person = self._person(index, present)
        if person is None:
            return self.observer(images, masks, sizes=self._sizes), None
        return self.observer(images, masks, self._sizes, person[1], person[2]), person

    def maps(self, images: torch.Tensor, masks: torch.Tensor | None = None, present: torch.Tensor | None = None, index: int | None = None) -> FrameMaps:
        """The frame's :class:`~mocap_torch.scores.FrameMaps`: observations, scaled cameras, absent cameras, occluders, keypoints."""
        obs, person = self.observe(images, masks, index, present)
        if self._scaled is None:
            cams = self.cameras.scaled(obs.scale)
            occ = None
            if self.likelihood.settings.occluders and self.obstacles:
                occ = obstacle_depth(cams, self.obstacles, obs.size[1], obs.size[0])
            self._scaled = (cams, occ)
        cams, occ = self._scaled
        weight = None
        if person is not None and self._person_silhouettes(masks):
            # a camera where the model found nobody (or not the subject) has no silhouette: absent, not empty
            found = person[2].to("cpu")
            present = found if present is None else (present.to(torch.bool) & found)
        if present is not None and not bool(present.all()):
            weight = present.to(device=obs.silhouette.device, dtype=obs.silhouette.dtype)  # absent cameras: flat scores
        kp = size = None
        if person is not None and "K" in self.likelihood.selected:
            lm, _, found = person
            lm = torch.where(found[:, None, None], lm, torch.full_like(lm, float("nan")))
            kp, size = map_keypoints(lm, self.body.joint_names, obs.scale)
            kp, size = kp.to(obs.silhouette.device), size.to(obs.silhouette.device)
        return FrameMaps.from_observations(
            obs, cams, camera_weight=weight, occluder_depth=occ, max_distance=self.observer.max_distance, keypoints=kp, keypoint_size=size
        )

    def reset(self, start_pose: torch.Tensor | None = None) -> None:
        """Forget the filter's state: the next frame is searched for anew (``start_pose``: see
        :meth:`~mocap_torch.filter.FactoredFilter.forget`)."""
        for f in self.filters:
            f.forget(start_pose)
        self._last_joints = None
        self.frames = 0

    def calibrate_shape(self, batches, frames: int = 8, min_cameras: int = 2, height: str = "keep", girth: str = "keep", stride: int = 1, resume: bool = False, **fit) -> ShapeFit | None:
        """The subject's proportions from the first frames: tracks ``batches`` (frame batches of the
        capture's start), fits the body's shape to ``frames`` of them spread over it, takes it, and resets.

        Only frames that at least ``min_cameras`` cameras see count; with fewer
        than 3 such frames nothing is fitted (None). Keywords go to
        :func:`~mocap_torch.refine.fit_shape`. The body keeps its shape unless
        the fit explains those frames better.

        ``height``: whether the body's size is first taken from the silhouettes: the top of
        the visual hull around the estimate (:func:`~mocap_torch.body.head_top`, the second
        highest over the fitted frames) against the body's :meth:`~mocap_torch.body.BodyModel.stature`.
        ``"keep"``: never (a height the user gave); ``"check"``: where they differ by more
        than 10 % (a height a capture's ``scene.toml`` states: a generator may state the
        first frame's, crouched); ``"measure"``: always (no height known). The body is then
        scaled (every length and the girth) before the fit; ``ShapeFit.height`` says what was
        measured and used.

        ``girth``: ``"area"``: the body's girth is then set so that its silhouettes, at the
        frames' poses, cover as many pixels as the subject's do (:meth:`_measure_girth`), before
        the fit (which may move it further where ``girth`` is in its groups); ``"keep"``: not.
        ``ShapeFit.girth`` says what was measured. With the filter's ``start="backward"`` the
        particles are then tracked back through those batches, from the last to the first,
        and the next :meth:`step` (the first batch again) starts from the estimate at the
        first instead of a search.

        ``resume`` (with ``start="backward"``, every frame: ``stride`` 1): the run takes the pass back's
        estimates of the batches but the last as they are (:attr:`start_frames`, in the fitted body), and
        every filter goes on from the pass forward's state before the last batch, which the run tracks
        again in the fitted body: the run's :meth:`step` over those frames, in order, tracks only the last.

        ``stride``: the batches are every ``stride``-th frame of the capture (``body.shape_rate``):
        the filter steps as far as at that rate while it tracks them, there and back.
        """
        self._check_resume(resume, stride)
        seen, every, indices = [], [], []
        backward = self.filter.settings.start == "backward"
        before = None  # with resume: the state before the latest batch
        unit = self.filter.step_size  # the fit's pose moves: a frame's step at the capture's own rate
        with self._at_stride(stride):
            for b in batches:
                maps = self.maps(b.images, b.masks, b.present, getattr(b, "index", None))
                if resume and backward:
                    before = self._state()
                res = self.filter.step(maps)
                if backward:
                    every.append(maps)
                    indices.append(getattr(b, "index", None))
                if res.seen >= min_cameras and not res.reinitialised:
                    seen.append((maps, res.pose, b.index))
            if len(seen) < 3:
                self.reset()
                return None
            pick = sorted(set(torch.linspace(0, len(seen) - 1, min(frames, len(seen))).round().long().tolist()))
            poses = torch.stack([seen[i][1] for i in pick])
            poses, sized = self._measure_height(poses, [seen[i][0] for i in pick], height)
            girthed = self._measure_girth(poses, [seen[i][0] for i in pick], girth)
            result = fit_shape(self.likelihood, poses, [seen[i][0] for i in pick], unit, **fit)
            result.height, result.girth = sized, girthed
            result.frames = tuple(int(seen[i][2]) for i in pick)
            self.body.set_shape(result.shape)
            start = self._track_back(every, indices if before is not None else None) if backward else None  # from the pass's last state, in the fitted body
        self._go_on(start, indices, every, before)
        return result

    def _check_resume(self, resume: bool, stride: int) -> None:
        if resume and int(stride) != 1:
            raise ValueError(f"resume takes the start pass's estimates of every frame: stride must be 1, got {stride}")

    def _at_stride(self, stride: int):
        """The filter at the rate of every ``stride``-th frame (:meth:`~mocap_torch.filter.FactoredFilter.at_rate`), for a start pass."""
        if int(stride) < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        return self.filter.at_rate(self.filter.fps / int(stride)) if int(stride) > 1 else contextlib.nullcontext()

    def start_pass(self, batches, stride: int = 1, resume: bool = False) -> bool:
        """The filter's ``start="backward"`` for a body whose shape is known (``body.shape=FILE``): tracks
        ``batches`` (the capture's first frames) forwards and back to the first, as :meth:`calibrate_shape`
        does without the fit, so that the next :meth:`step` (the first batch again) starts from the
        estimate there instead of a search. Returns whether it did (False: ``start="search"``, or fewer
        than two batches; the next step searches). ``stride``, ``resume``: as :meth:`calibrate_shape`'s."""
        self._check_resume(resume, stride)
        if self.filter.settings.start != "backward":
            return False
        every, indices = [], []
        before = None
        with self._at_stride(stride):
            for b in batches:
                every.append(self.maps(b.images, b.masks, b.present, getattr(b, "index", None)))
                indices.append(getattr(b, "index", None))
                if resume:
                    before = self._state()
                self.filter.step(every[-1])
            start = self._track_back(every, indices if before is not None else None)
        self._go_on(start, indices, every, before)
        return start is not None

    def _state(self) -> tuple:
        """The filter's :meth:`~mocap_torch.filter.FactoredFilter.state` and the estimate's joints, for :meth:`_go_on`."""
        return self.filter.state(), self._last_joints

    def _go_on(self, start, indices: list, maps: list, before) -> None:
        """After a start pass: the next :meth:`step` starts from ``start`` (the pass back's estimate at the
        first frame; None: a search) or, where the pass back kept its estimates (:attr:`start_frames`),
        every filter goes on from ``before`` (the pass forward's state before the last frame)."""
        if start is None or before is None or not self.start_frames:
            self.start_frames = {}
            self.reset(start)
            self._keep(indices, maps)
            return
        state, self._last_joints = before
        for f in self.filters:
            f.restore(state)
        self.frames = 0
        self._keep(indices[-1:], maps[-1:])

    def _keep(self, indices: list, maps: list) -> None:
        """Keep the start pass's ``maps`` of the frames ``indices`` for :meth:`step` (the run tracks those frames
        again: their observations are not computed twice). Not with the person model, whose detections
        (which camera sees the subject) depend on the estimate before them."""
        if self.person is None:
            self._kept = {int(i): m for i, m in zip(indices, maps) if i is not None}

    def _track_back(self, every: list, indices: list | None = None) -> torch.Tensor | None:
        """From the filter's state at the last of the frames' maps ``every``, tracked back frame by frame to the
        first: the estimate there (None for fewer than two frames). With the frames' ``indices``, each
        estimate is kept in :attr:`start_frames` (all of them or, with an index missing, none)."""
        start = None
        self.filter.history.clear()
        self.filter.backward = True
        keep = indices is not None and None not in indices
        self.start_frames = {}
        for k in range(len(every) - 2, -1, -1):
            res = self.filter.step(every[k])
            start = res.pose
            if keep:
                self.start_frames[int(indices[k])] = self._frame(res, self.filter.stages, int(indices[k]), 0.0)
        return start

    def _measure_height(self, poses: torch.Tensor, maps: list, mode: str) -> tuple[torch.Tensor, dict]:
        """:meth:`calibrate_shape`'s ``height``: the body scaled to the silhouettes' height where ``mode``
        says so; returns the ``poses`` (their pelvis height scaled with the body) and the record."""
        check_choice(mode, ("keep", "check", "measure"), "height")
        stature = self.body.stature()
        record = {"given_m": round(stature, 4), "measured_m": None, "scaled": 1.0}
        if mode == "keep":
            return poses, record
        tx, ty, tz = self.body.position_dofs
        tops = sorted(t for t in (head_top(m, (float(q[tx]), float(q[ty]))) for m, q in zip(maps, poses)) if t is not None)
        if len(tops) < 3:
            return poses, record
        top = tops[-2]  # the second highest: one frame's stray blob does not decide
        record["measured_m"] = round(top, 4)
        r = top / stature
        if not 0.6 <= r <= 1.6:  # not a person's proportions of the body's: the hull is wrong, not the body
            return poses, record
        if mode == "measure" or abs(r - 1.0) > 0.1:
            self.body.set_shape({k: v * r for k, v in self.body.shape.items()})
            poses = poses.clone()
            poses[:, tz] = poses[:, tz] * r
            poses = self.body.clamp(poses)
            record["scaled"] = round(r, 4)
        return poses, record

    def _measure_girth(self, poses: torch.Tensor, maps: list, mode: str) -> dict:
        """:meth:`calibrate_shape`'s ``girth``: with ``"area"``, the body's girth factor set by
        :func:`~mocap_torch.refine.girth_from_area` on the frames ``poses``/``maps``; returns the record."""
        check_choice(mode, ("keep", "area"), "girth")
        if mode == "keep":
            return {}
        given = self.body.shape["girth"]
        girth, ratio = girth_from_area(self.likelihood, poses, maps, self.filter.settings.min_silhouette)
        if girth is not None:
            self.body.set_shape({**self.body.shape, "girth": girth})
        return {"given": round(given, 4), "measured": None if girth is None else round(girth, 4), "area_ratio": None if ratio is None else round(ratio, 4)}

    def step(self, images: torch.Tensor, masks: torch.Tensor | None = None, present: torch.Tensor | None = None, index: int | None = None, skipped=()) -> TrackedFrame:
        """Track one frame of images ``(V, C, H, W)`` (and masks ``(V, 1, H, W)``); ``present (V,)`` False for absent cameras.

        A frame the start pass estimated for the run to take (:attr:`start_frames`) is returned as it was,
        without timings (its seconds were the start pass's); its images are not looked at, and may be None."""
        done = None if index is None else self.start_frames.pop(int(index), None)
        if done is not None:
            self.frames += 1
            return dataclasses.replace(done, cameras_skipped=tuple(skipped), timings={})
        t0 = time.perf_counter()
        kept = None if index is None else self._kept.pop(int(index), None)
        maps = kept if kept is not None else self.maps(images, masks, present, index)
        t1 = time.perf_counter()
        results = [(f.step(maps), f.stages) for f in self.filters]
        res, stages = max(results, key=lambda r: r[0].fit)  # the ensemble's estimate that fits best (the first of equals)
        if len(results) > 1:  # what every filter of the ensemble cost
            summed = Counter()
            for r, _ in results:
                summed.update(r.timings)
            res = dataclasses.replace(res, timings=dict(summed))
        out = self._frame(res, stages, index, t1 - t0, skipped)
        self.frames += 1
        return out

    def _frame(self, res, stages, index: int | None, observations: float, skipped=()) -> TrackedFrame:
        """The :class:`TrackedFrame` of a filter's result ``res`` and its ``stages`` (``observations``: the maps' seconds)."""
        pose = res.pose
        joints = self.body.joints(pose[None])[0]
        flag = "reinit" if res.reinitialised else ("unseen" if res.seen < 2 else ("weak" if res.fit < self.filter.settings.lost_fit else "ok"))
        t2 = time.perf_counter()
        if self._owners is None:
            self._owners = joint_factors(self.body)
        spread = factor_spread(self.body, stages, self._owners, self.likelihood.native)  # the particles' spread per joint, cm (of the filter kept)
        timings = {"observations": observations, **res.timings, "spread": time.perf_counter() - t2}
        # the next frame's detections must agree with this estimate, unless too few cameras saw it
        self._last_joints = None if flag == "unseen" else joints.detach()
        return TrackedFrame(
            self.frames if index is None else int(index), pose.cpu(), joints.cpu(), res.fit, res.ess, res.seen,
            res.reinitialised, res.turned, flag, tuple(skipped), timings, self._person_views, spread.cpu(),
        )  # fmt: skip
