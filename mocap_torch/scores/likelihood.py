"""The likelihood: poses against one frame's maps -> fused log-weight increments.

It is the model side of the filter: given the frame's observations and
cameras (:class:`FrameMaps`), it maps poses ``(P, D)`` (and which parts to
look at) to log weights ``(P,)``. Every use of P and C goes through it and
its one kernel (:mod:`.kernel`): the particle weights, the fit of an
estimate and the initialisation search.

K (2D keypoints, not the paper's) goes through it too: the poses' joints
projected against the frame's detected keypoints (``FrameMaps.keypoints``),
batched over particles x cameras x joints.

With ``native`` (the tracker's default on the CPU) the C library computes the
poses' capsules (forward kinematics and projection) and the lattice's sums
where no gradient is asked for; the tensor stages are its reference, and run
wherever it cannot (gradients, CUDA, float64).

Settings that decide the result live in the frozen :class:`LikelihoodSettings`;
``compile``, ``native`` and ``profile`` (how fast, and whether it is timed) are apart.
"""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings
from dataclasses import dataclass, field

import torch
from torch import nn

from .._checks import check_choice, check_positive
from ..body import BodyModel
from ..cameras import Cameras
from ..render.raster import project_parts
from .functional import PIXEL_FORMS, floor_score, fuse, pixel_score
from .isa import remember_vec_isa
from . import native
from .kernel import LOOKUPS, Capsules, Overlap, dense_overlap, lattice_overlap
from .modules import ChamferScore, KeypointScore, OrientationScore, PixelScore

__all__ = ["SCORE_NAMES", "parse_scores", "Temperatures", "LikelihoodSettings", "FrameMaps", "FrameStack", "Likelihood", "PATHS"]

SCORE_NAMES = ("P", "C", "O", "K")
PATHS = ("samples", "dense")


def parse_scores(selection: str) -> tuple[str, ...]:
    """``"PCO"`` -> ``("P", "C", "O")``; any non-empty subset of P, C, O, K in any order, each letter once."""
    sel = str(selection).strip().upper()
    if not sel or any(c not in SCORE_NAMES for c in sel) or len(set(sel)) != len(sel):
        raise ValueError(f"scores must be a non-empty subset of P, C, O, K such as PCO, PC, PO, P, C, PCOK; got {selection!r}")
    return tuple(c for c in SCORE_NAMES if c in sel)


@dataclass(frozen=True)
class Temperatures:
    """The softmax temperatures of the scores (the fusion divides each score by its own)."""

    P: float = 0.3
    C: float = 1.0
    O: float = 0.05
    K: float = 0.5

    def __post_init__(self) -> None:
        for k in SCORE_NAMES:
            check_positive(getattr(self, k), k)

    def as_dict(self) -> dict[str, float]:
        return {"P": self.P, "C": self.C, "O": self.O, "K": self.K}


@dataclass(frozen=True)
class LikelihoodSettings:
    """What decides the likelihood's values.

    Attributes:
        scores: which scores are fused, e.g. ``"PCO"``.
        temperatures: their softmax temperatures.
        path: ``"samples"`` (sample lattices, fast) or ``"dense"`` (soft
            rasteriser over the whole image; the reference).
        lookup: ``"nearest"`` (integer lookups) or ``"bilinear"``
            (differentiable in the pose), sample path.
        n_along, n_across, n_outline: the sample lattice per part.
        sigma: soft-silhouette edge width in pixels (dense path).
        union: score the union of the parts (overlaps counted once, hidden
            outline points left out), as a renderer would; sample path.
        occluders: leave out model points behind the known obstacles
            (``FrameMaps.occluder_depth``).
        p_form: the form of P (:func:`~mocap_torch.scores.functional.pixel_score`):
            ``"paper"`` ``I / (N + 1)``, ``"iou"``, or ``"xor"`` (the mismatched pixels).
        p_max: the paper's P capped at this per camera (None: not capped): the lattice's
            estimate of ``N`` can come near 0 and P grow without bound in one camera.
        chunk: particles per kernel call on the sample path; more are scored
            in blocks of this many, whose per-point buffers stay in the caches
            (in one call, 4,000 particles ran about 25 % slower per particle
            than 1,000 on our 2-core machines). It does not change the values.
        keypoint_sigma: K's error scale, a fraction of the detected person's
            height in the image (a joint that far from its detection scores ``log 2``).
        keypoint_mirror: K takes, per particle and camera, the better of the
            detection and its mirror (left and right exchanged): BlazePose swapped
            the sides in 3-33 % of its detections on our scenes, so K does not
            tell left from right (P and C cannot either; O and the motion do).
        floor: the floor (z = 0, the capture format's) as a pseudo-observation
            (:func:`~mocap_torch.scores.functional.floor_score`): a part whose lowest point
            is ``d`` metres below it costs ``(d / floor)^2`` log units in the weights, the
            refinement and the shape fit (None, the default: no floor term, as the paper;
            on the accuracy suite it helped only where the body is the subject's, see the README).
    """

    scores: str = "PCO"
    temperatures: Temperatures = field(default_factory=Temperatures)
    path: str = "samples"
    lookup: str = "nearest"
    n_along: int = 6
    n_across: int = 3
    n_outline: int = 6
    sigma: float = 0.5
    union: bool = True
    occluders: bool = True
    p_form: str = "paper"
    p_max: float | None = 10.0
    chunk: int = 1024
    keypoint_sigma: float = 0.05
    keypoint_mirror: bool = True
    floor: float | None = None

    def __post_init__(self) -> None:
        parse_scores(self.scores)
        if not isinstance(self.temperatures, Temperatures):
            raise ValueError(f"temperatures must be a Temperatures, got {self.temperatures!r}")
        check_choice(self.path, PATHS, "path")
        check_choice(self.lookup, LOOKUPS, "lookup")
        check_choice(self.p_form, PIXEL_FORMS, "p_form")
        for k in ("n_along", "n_across", "n_outline", "chunk"):
            check_positive(getattr(self, k), k, integer=True)
        check_positive(self.sigma, "sigma")
        check_positive(self.keypoint_sigma, "keypoint_sigma")
        for k in ("p_max", "floor"):
            if getattr(self, k) is not None:
                check_positive(getattr(self, k), k)

    @property
    def selected(self) -> tuple[str, ...]:
        return parse_scores(self.scores)


@dataclass(frozen=True)
class FrameMaps:
    """What the scores read for one frame, at the processing resolution.

    Attributes:
        cameras: the cameras scaled to the maps' resolution.
        silhouette: ``(V, 1, H, W)`` in [0, 1].
        distance: ``(V, 1, H, W)`` distance to the nearest edge, pixels.
        silhouette_area: ``(V,)``.
        max_distance: the distance given to outline points off the image.
        camera_weight: ``(V,)`` 1 for cameras that take part this frame, 0 for
            dropped ones (their scores are flat).
        occluder_depth: ``(V, 1, H, W)`` camera depth of known obstacles (inf
            where none), or None: model points behind them are left out.
        keypoints: ``(V, J, 3)`` detected 2D joints ``(u, v, weight)`` in the maps'
            pixels, in the body's ``joint_names`` order, weight 0 where there is
            none (:func:`~mocap_torch.observe.person.map_keypoints`), or None: no K.
        keypoint_size: ``(V,)`` the detected person's height in pixels (K's scale).
    """

    cameras: Cameras
    silhouette: torch.Tensor
    distance: torch.Tensor
    silhouette_area: torch.Tensor
    max_distance: float
    camera_weight: torch.Tensor | None = None
    occluder_depth: torch.Tensor | None = None
    keypoints: torch.Tensor | None = None
    keypoint_size: torch.Tensor | None = None

    def seen(self, min_area: float) -> torch.Tensor:
        """``(V,)`` bool: the cameras whose silhouette holds more than ``min_area`` pixels and that take part this frame."""
        ok = self.silhouette_area > min_area
        return ok if self.camera_weight is None else ok & (self.camera_weight > 0)

    @classmethod
    def from_observations(cls, obs, cameras: Cameras, camera_weight=None, occluder_depth=None, max_distance=None, keypoints=None, keypoint_size=None) -> "FrameMaps":
        sil = obs.silhouette
        dist = obs.distance
        area = getattr(obs, "silhouette_area", None)
        if area is None:
            area = sil.sum((1, 2, 3))
        md = float(dist.amax()) if max_distance is None else float(max_distance)
        return cls(cameras, sil, dist, area, md, camera_weight, occluder_depth, keypoints, keypoint_size)


@dataclass(frozen=True)
class FrameStack:
    """Several frames' maps as :meth:`Likelihood.frames_objective` reads them, stacked once (:meth:`of`).

    Attributes:
        maps: the frames' :class:`FrameMaps`.
        silhouettes: the silhouettes that score (each ``(V, 1, H, W)``; the frames' own unless given).
        silhouette, distance, occluder_depth: ``(F * V, 1, H, W)``, frame after frame (occluders None
            where there are none); None (all of them) where the frames do not share their cameras, as
            a tracker's do: then :meth:`Likelihood.frames_objective` scores them one by one.
        silhouette_area: ``(F * V,)`` of the frames' own silhouettes; camera_weight: ``(F, V)``.
    """

    maps: list
    silhouettes: list
    silhouette: torch.Tensor | None = None
    distance: torch.Tensor | None = None
    occluder_depth: torch.Tensor | None = None
    silhouette_area: torch.Tensor | None = None
    camera_weight: torch.Tensor | None = None

    @classmethod
    def of(cls, maps: list[FrameMaps], silhouettes: list[torch.Tensor] | None = None) -> "FrameStack":
        maps = list(maps)
        sils = [m.silhouette for m in maps] if silhouettes is None else list(silhouettes)
        first = maps[0]
        shared = all(
            m.cameras is first.cameras and m.max_distance == first.max_distance and m.silhouette.shape == first.silhouette.shape
            and (m.occluder_depth is None) == (first.occluder_depth is None) for m in maps
        )  # fmt: skip
        if not shared:
            return cls(maps, sils)
        V, ref = len(first.cameras), first.silhouette
        weight = torch.stack([torch.ones(V, dtype=ref.dtype, device=ref.device) if m.camera_weight is None else m.camera_weight.to(ref.dtype) for m in maps])
        occ = None if first.occluder_depth is None else torch.cat([m.occluder_depth for m in maps])
        return cls(maps, sils, torch.cat(sils), torch.cat([m.distance for m in maps]), occ, torch.cat([m.silhouette_area for m in maps]), weight)


_recompile_limit = 0


def allow_recompiles(limit: int = 64) -> None:
    """Raise dynamo's per-function recompile limit for this process (an application's choice, not the library's).

    Every :class:`Likelihood` in a process shares the compiled variants of its
    stages (one per body, camera count, map size and score selection): a
    sweep or a benchmark in one process needs more than dynamo's default 8
    before a stage would silently fall back to eager. Applied when the
    process first compiles (:func:`compile_function`): importing dynamo costs
    about 3 s, which a run that compiles nothing (the CPU default) does not pay.
    """
    global _recompile_limit
    _recompile_limit = max(_recompile_limit, int(limit))
    if "torch._dynamo" in sys.modules:
        _apply_recompile_limit()


def _apply_recompile_limit() -> None:
    if _recompile_limit:
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, _recompile_limit)


def compile_function(fn, **kwargs):
    """``torch.compile(fn, **kwargs)`` with :func:`allow_recompiles`' limit applied first."""
    _apply_recompile_limit()
    return torch.compile(fn, **kwargs)


class Likelihood(nn.Module):
    """The fused likelihood of poses against one frame.

    Args:
        body: the body model.
        settings: a :class:`LikelihoodSettings` (defaults when None); keyword
            ``overrides`` replace its fields, e.g. ``Likelihood(body, scores="PC")``.
        compile: run the sample path through ``torch.compile``: one graph for
            every partial body and particle count (the particle dimension is
            dynamic); the first call compiles (tens of seconds, seconds once
            inductor's on-disk cache is warm). Where compiling fails (no C++
            compiler, an unsupported backend) it warns once and runs eager.
            Bilinear lookups (for gradients) always run eager.
        profile: accumulate seconds per stage (kinematics, projection, scores)
            in ``timings`` (synchronising CUDA first). Compiled, the lattice
            and its lookups are one fused kernel: its time is the ``scores``
            stage (rendering the sample lattice included).
        native: on CPU, compute the lattice sums of ``"nearest"`` lookups
            without gradients (the particle weights, the fit, the search) by
            the C kernel of :mod:`mocap_torch.scores.native` (the same sums to
            float32 rounding, several times faster for the union of parts), and
            the poses' capsules before them (forward kinematics and projection,
            nothing to compile); where it cannot be built the tensor path runs.
    """

    def __init__(
        self, body: BodyModel, settings: LikelihoodSettings | None = None, *, compile: bool = False, profile: bool = False, native: bool = False, **overrides
    ):
        super().__init__()
        settings = settings if settings is not None else LikelihoodSettings()
        self.settings = dataclasses.replace(settings, **overrides) if overrides else settings
        self.body = body
        self.selected = self.settings.selected
        T = self.settings.temperatures
        self.P, self.C, self.O = PixelScore(T.P, self.settings.p_form, self.settings.p_max), ChamferScore(T.C), OrientationScore(T.O)
        self.K = KeypointScore(T.K, self.settings.keypoint_sigma)
        self._joint_weights: dict = {}
        self._joint_dofs: torch.Tensor | None = None
        self.profile = bool(profile)
        self.native = bool(native)
        self.timings: dict[str, float] = {}
        self._part_weights: dict = {}
        # separate compiled stages: fused as one graph, inductor recomputes the
        # kinematics inside the per-point loops, which is slower than apart
        self._stages = {"kinematics": self._kinematics_impl, "projection": self._projection_impl, "scores": self._scores_impl, "keypoints": self._keypoints_impl}
        # the compiled stages are made at their first call (None until then): a likelihood whose every call
        # the C library computes (the CPU default but for gradients) never imports inductor
        self._compiled: dict | None = None if compile else {}

    @property
    def compiled(self) -> bool:
        """The sample path runs compiled (False after a failed compile fell back to eager)."""
        return self._compiled is None or bool(self._compiled)

    def _compiled_stage(self, stage: str):
        """The compiled ``stage`` (None: eager), the stages compiled at the first call that needs one."""
        if self._compiled is None:
            if self.body.device.type == "cpu":
                remember_vec_isa()  # inductor's check of the CPU, done once per machine instead of once per process
            self._compiled = {k: compile_function(f, dynamic=None) for k, f in self._stages.items()}
        return self._compiled.get(stage)

    @property
    def temperatures(self) -> dict[str, float]:
        return {"P": self.P.temperature, "C": self.C.temperature, "O": self.O.temperature, "K": self.K.temperature}

    # ------------------------------------------------------------ stages
    def _tick(self, stage: str, t0: float) -> None:
        if self.body.device.type == "cuda":
            torch.cuda.synchronize()
        self.timings[stage] = self.timings.get(stage, 0.0) + time.perf_counter() - t0

    def _run(self, stage: str, *args):
        """One stage, compiled when asked (falling back to eager if compiling fails), timed with ``profile``."""
        t = time.perf_counter() if self.profile else 0.0
        fn = self._compiled_stage(stage)
        if fn is None:
            out = self._stages[stage](*args)
        else:
            # the particle dimension (first of the poses and axes, last of the capsules) changes
            # between calls (init search, filter, benchmark): one dynamic graph, no recompiles
            varying = [(x, x.ndim - 1) for x in (*args[0], args[1])] if stage == "scores" else [(args[0], 0)]
            for x, dim in varying:
                if x.shape[dim] > 1:
                    torch._dynamo.maybe_mark_dynamic(x, dim)
            try:
                out = fn(*args)
            except Exception as e:  # compile errors surface at the first call
                out = self._stages[stage](*args)  # raises as eager would, if the input is at fault
                warnings.warn(f"torch.compile failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); the likelihood runs eager")
                self._compiled = {}
        if self.profile:
            self._tick(stage, t)
        return out

    def _kinematics_impl(self, q):
        """Poses ``(P, D)`` -> part axes ``(P, L, 2, 3)`` in the world."""
        return self.body(q).axes

    def _projection_impl(self, axes, radii, cameras):
        """Part axes and radii -> :class:`Capsules` (each ``(V, L, P)``) and validity ``(V, L, P)``."""
        proj = project_parts(axes, radii, cameras)
        return Capsules.from_projection(proj), proj.valid.permute(1, 2, 0).contiguous()

    def _project(self, q, cameras):
        """Poses -> capsules and validity (:meth:`_projection_impl`), staged; with ``native``, where no gradient is asked
        for, both stages in one call of the C library (timed as ``kinematics``): nothing to compile, and on the CPU
        faster than the compiled stages at every particle count."""
        if self.native and native.supports_poses(self.body, q):
            t = time.perf_counter() if self.profile else 0.0
            out = native.pose_capsules_native(self.body, q, cameras)
            if self.profile:
                self._tick("kinematics", t)
            return out
        return self._run("projection", self._run("kinematics", q), self.body.radii, cameras)

    def _scores_impl(self, caps, valid, part_weight, silhouette, silhouette_area, distance, max_distance, occluders, lookup=None):
        """The lattice kernel and the scores P, C ``(P, V)`` made of it (one fused stage when compiled)."""
        s = self.settings
        pixel, chamfer = "P" in self.selected, "C" in self.selected
        o = lattice_overlap(
            caps, valid, part_weight, silhouette, distance, max_distance,
            s.n_along, s.n_across, s.n_outline, pixel, chamfer, s.union, occluders, lookup or s.lookup,
        )  # fmt: skip
        return self._pc(o, silhouette_area)

    def _pc(self, o: Overlap, silhouette_area: torch.Tensor):
        """P and C ``(P, V)`` of the kernel's sums (None for a sum not computed)."""
        p = self.P(o.inter, o.area, silhouette_area[:, None]).t() if o.inter is not None else None
        c = self.C(o.distance_sum, o.count).t() if o.count is not None else None
        return p, c

    def _occluders(self, maps: FrameMaps):
        return maps.occluder_depth if self.settings.occluders else None

    def _sample_path(self, q, part_weight, maps: FrameMaps):
        """FK -> projection -> sample lattice -> P and C ``(P, V)``, in blocks of ``chunk`` particles."""
        if q.shape[0] > self.settings.chunk:
            # the scores are per particle, so the result is the same
            outs = [self._sample_path(c, part_weight, maps) for c in q.split(self.settings.chunk)]
            return tuple(None if o[0] is None else torch.cat(o) for o in zip(*outs))
        args = (part_weight, maps.silhouette, maps.silhouette_area, maps.distance, maps.max_distance, self._occluders(maps))
        if self.settings.lookup == "bilinear":  # for gradients: eager, autograd through the lookups
            kin = self.body(q)
            caps, valid = self._projection_impl(kin.axes, kin.radii, maps.cameras)
            return self._scores_impl(caps, valid, *args)
        caps, valid = self._project(q, maps.cameras)
        if self._native_ok(caps, self.settings.lookup):  # the C kernel, timed as the compiled stage it replaces
            t = time.perf_counter() if self.profile else 0.0
            pixel, chamfer = "P" in self.selected, "C" in self.selected
            o = self._lattice(caps, valid, part_weight, maps.silhouette, maps.distance, maps.max_distance, pixel, chamfer, self.settings.union, args[-1], "nearest")
            out = self._pc(o, maps.silhouette_area)
            if self.profile:
                self._tick("scores", t)
            return out
        return self._run("scores", caps, valid, *args)

    def _native_ok(self, caps: Capsules, lookup: str) -> bool:
        """The C kernel (:mod:`mocap_torch.scores.native`) computes this call: asked for, and able to."""
        return self.native and native.supports(caps, lookup, torch.is_grad_enabled() and caps.ax.requires_grad)

    def _lattice(self, caps, valid, part_weight, silhouette, distance, max_distance, pixel, chamfer, union, occluders, lookup) -> Overlap:
        """:func:`lattice_overlap` of the settings' lattice, by the C kernel where it can."""
        s = self.settings
        if self._native_ok(caps, lookup):
            return native.lattice_overlap_native(caps, valid, part_weight, silhouette, distance, max_distance, s.n_along, s.n_across, s.n_outline, pixel, chamfer, union, occluders, lookup)
        return lattice_overlap(caps, valid, part_weight, silhouette, distance, max_distance, s.n_along, s.n_across, s.n_outline, pixel, chamfer, union, occluders, lookup)

    def part_weight(self, parts) -> torch.Tensor:
        """``(L,)`` 1 for the selected parts (all when ``parts`` is None), cached per selection."""
        key = (None if parts is None else tuple(int(p) for p in parts), self.body.device, self.body.dtype)
        w = self._part_weights.get(key)
        if w is None:
            w = torch.zeros(self.body.L, dtype=self.body.dtype, device=self.body.device)
            w[list(range(self.body.L)) if parts is None else list(key[0])] = 1.0
            self._part_weights[key] = w
        return w

    def joint_weight(self, parts=None) -> torch.Tensor:
        """``(J,)`` 1 for the joints a partial body places (all when ``parts`` is None), cached per selection.

        A joint counts when every degree of freedom that moves it belongs to a
        factor whose parts are all selected (found once by moving each degree of
        freedom: the body's internals are not needed).
        """
        key = (None if parts is None else tuple(sorted(int(p) for p in parts)), self.body.device, self.body.dtype)
        w = self._joint_weights.get(key)
        if w is None:
            J = len(self.body.joint_names)
            if parts is None:
                w = torch.ones(J, dtype=self.body.dtype, device=self.body.device)
            else:
                if self._joint_dofs is None:
                    D = self.body.D
                    with torch.no_grad():  # away from straight limbs, where a rotation might move nothing
                        q0 = self.body.zero_pose(1)
                        rot = torch.ones(D, dtype=q0.dtype, device=q0.device)
                        rot[list(self.body.position_dofs)] = 0.0
                        q0 = self.body.clamp(q0 + 0.3 * rot)
                        q = q0.repeat(D + 1, 1)
                        q[1:] += 0.05 * torch.eye(D, dtype=q.dtype, device=q.device)
                        j = self.body.joints(q)
                    self._joint_dofs = ((j[1:] - j[:1]).norm(dim=-1) > 1e-6).t().cpu()  # (J, D)
                sel = set(key[0])
                have = torch.zeros(self.body.D, dtype=torch.bool)
                for f in self.body.factors:
                    if f.parts and set(f.parts) <= sel:
                        have[list(f.dofs)] = True
                w = (~(self._joint_dofs & ~have)).all(1).to(dtype=self.body.dtype, device=self.body.device)
            self._joint_weights[key] = w
        return w

    def _mirror(self) -> list[int]:
        """Joint indices with left and right exchanged (``LKnee`` <-> ``RKnee``, ...)."""
        names = list(self.body.joint_names)
        swap = {"L": "R", "R": "L"}
        return [names.index(swap[n[0]] + n[1:]) if n[:1] in swap and (swap[n[0]] + n[1:]) in names else i for i, n in enumerate(names)]

    def keypoints(self, q: torch.Tensor, maps: FrameMaps, parts=None, *, joints: torch.Tensor | None = None) -> torch.Tensor | None:
        """K ``(P, V)`` of poses ``(P, D)`` against ``maps.keypoints`` (None when the frame has none); dropped cameras 0.

        ``joints (P, J, 3)`` (differentiable, e.g. of another shape) replaces the poses' own.
        """
        if maps.keypoints is None:
            return None
        size = maps.keypoint_size if maps.keypoint_size is not None else torch.ones(len(maps.cameras), dtype=q.dtype, device=q.device)
        kp, size, jw = maps.keypoints.to(q.dtype), size.to(q.dtype), self.joint_weight(parts)
        mirror = self._mirror_index() if self.settings.keypoint_mirror else None
        if joints is not None or torch.is_grad_enabled() and q.requires_grad:  # for gradients: eager
            k = self._keypoints_impl(q, maps.cameras, kp, size, jw, mirror, joints)
        else:  # FK, projection and K: one more compiled stage (eager without compile)
            k = self._run("keypoints", q, maps.cameras, kp, size, jw, mirror)
        if maps.camera_weight is not None:
            k = k * maps.camera_weight.to(k.dtype)
        return k

    def _keypoints_impl(self, q, cameras, kp, size, jw, mirror=None, joints=None):
        """Poses ``(P, D)`` -> K ``(P, V)`` (:meth:`keypoints`), the better of the detection and its mirror with ``mirror``."""
        X = self.body.joints(q) if joints is None else joints
        uv, depth = cameras.project(X)  # (P, J, V, 2), (P, J, V)
        uv, vis = uv.transpose(1, 2), (depth > 1e-3).transpose(1, 2)
        k = self.K(uv, vis, kp, size, jw)
        if mirror is not None:  # a detector's left and right swap: the better of both readings, per particle and camera
            k = torch.maximum(k, self.K(uv, vis, kp.index_select(1, mirror), size, jw))
        return k

    def _mirror_index(self) -> torch.Tensor:
        key = ("mirror", self.body.device)
        idx = self._joint_weights.get(key)
        if idx is None:
            idx = self._joint_weights[key] = torch.tensor(self._mirror(), dtype=torch.long, device=self.body.device)
        return idx

    # ------------------------------------------------------------ overlap (fit, search)
    def overlap(self, q: torch.Tensor, maps: FrameMaps, parts=None, *, union: bool | None = None, occluders: bool | None = None, chamfer: bool = False) -> Overlap:
        """The kernel's sums ``(P, V)`` for poses ``(P, D)`` (eager; P's always, C's with ``chamfer``).

        ``union`` and ``occluders`` default to the settings' (what the weights use).
        """
        s = self.settings
        if s.path == "dense":
            kin = self.body(q)
            proj = project_parts(kin.axes, kin.radii, maps.cameras)
            if parts is not None:
                proj = proj.select(list(parts))
            return dense_overlap(proj, maps.silhouette, maps.distance, s.sigma, True, chamfer)
        union = s.union if union is None else union
        use_occ = s.occluders if occluders is None else occluders
        kin = self.body(q)
        caps, valid = self._projection_impl(kin.axes, kin.radii, maps.cameras)
        o = self._lattice(
            caps, valid, self.part_weight(parts), maps.silhouette, maps.distance, maps.max_distance,
            True, chamfer, union, maps.occluder_depth if use_occ else None, s.lookup,
        )  # fmt: skip
        return Overlap(*(None if x is None else x.t() for x in o))

    def pixel(self, q: torch.Tensor, maps: FrameMaps, *, iou: bool = False, **kw) -> torch.Tensor:
        """P ``(P, V)`` of poses, whatever the selected scores (or, with ``iou``, I / (I + N + 1)); dropped cameras 0.

        Keywords go to :meth:`overlap`.
        """
        o = self.overlap(q, maps, **kw)
        p = pixel_score(o.inter, o.area, maps.silhouette_area, iou=iou, p_max=self.settings.p_max)
        if maps.camera_weight is not None:
            p = p * maps.camera_weight.to(p.dtype)
        return p

    # ------------------------------------------------------------ scores and weights
    def scores(
        self,
        q: torch.Tensor,
        maps: FrameMaps,
        parts=None,
        displacement: torch.Tensor | None = None,
        use_orientation: bool = True,
    ) -> dict[str, torch.Tensor]:
        """Raw scores of poses ``(P, D)``: name -> ``(P, V)`` for P, C and K, ``(P,)`` for O.

        ``parts`` restricts P and C to a partial body (indices of parts), and K
        to the joints that body places; O is computed when selected and
        ``use_orientation`` (the torso factor); K when selected and the frame
        has keypoints.
        """
        out: dict[str, torch.Tensor] = {}
        pixel, chamfer = "P" in self.selected, "C" in self.selected
        if pixel or chamfer:
            if self.settings.path == "samples":
                p, c = self._sample_path(q, self.part_weight(parts), maps)
            else:
                o = self.overlap(q, maps, parts, chamfer=chamfer)
                p = self.P(o.inter, o.area, maps.silhouette_area) if pixel else None
                c = self.C(o.distance_sum, o.count) if chamfer else None
            if p is not None:
                out["P"] = p
            if c is not None:
                out["C"] = c
            if maps.camera_weight is not None:
                cw = maps.camera_weight.to(q.dtype)
                for k in ("P", "C"):
                    if k in out:
                        out[k] = out[k] * cw  # a dropped camera scores every particle 0: flat
        if "K" in self.selected:
            k = self.keypoints(q, maps, parts)
            if k is not None:
                out["K"] = k
        if "O" in self.selected and use_orientation:
            out["O"] = self.O(q[:, self.body.heading_dof], displacement)
        return out

    def floor(self, q: torch.Tensor, parts=None, *, axes: torch.Tensor | None = None, radii: torch.Tensor | None = None) -> torch.Tensor | None:
        """F ``(P,)`` of poses ``(P, D)`` (:func:`~mocap_torch.scores.functional.floor_score`), None without ``floor``.

        ``parts`` restricts it to a partial body; ``axes`` and ``radii`` (e.g. of
        another shape) replace the poses' own.
        """
        s = self.settings
        if s.floor is None:
            return None
        if axes is None:
            axes = self._run("kinematics", q)
        return floor_score(axes, self.body.radii if radii is None else radii, self.part_weight(parts), s.floor)

    def forward(
        self,
        q: torch.Tensor,
        maps: FrameMaps,
        parts=None,
        displacement: torch.Tensor | None = None,
        use_orientation: bool = True,
    ) -> torch.Tensor:
        """Fused log-weight ``(P,)`` of poses ``(P, D)``, plus the floor's :meth:`floor` term."""
        s = self.scores(q, maps, parts, displacement, use_orientation)
        lw = fuse(s, self.temperatures) if s else torch.zeros(q.shape[0], dtype=q.dtype, device=q.device)
        f = self.floor(q, parts)  # its own kinematics: nothing of it in a run without the floor (the default)
        return lw if f is None else lw + f

    def objective(
        self,
        q: torch.Tensor,
        maps: FrameMaps,
        *,
        shape: torch.Tensor | None = None,
        displacement: torch.Tensor | None = None,
        use_orientation: bool = True,
        silhouette: torch.Tensor | None = None,
        p_form: str | None = None,
    ) -> torch.Tensor:
        """The fused negative log score ``(P,)`` of each pose on its own, differentiable in the pose and the body's shape.

        ``-(sum over cameras of P / T_P + C / T_C + K / T_K) - O / T_O - F`` of the selected
        scores and the floor: the log weight of :meth:`forward` before the softmax's
        normalisation over the particles, which a single pose does not have.
        The lookups are bilinear; ``shape (K,)`` replaces the body's
        proportions (:meth:`~mocap_torch.body.BodyModel.forward`),
        ``silhouette (V, 1, H, W)`` the frame's (a smoothed one gives the
        gradients a wider reach) and ``p_form`` the form of P
        (:func:`~mocap_torch.scores.functional.pixel_score`). Eager, for autograd; with ``native``,
        where no gradient is asked for and the body keeps its shape, the C library computes the
        capsules and the bilinear lookups' sums (the same values to float32 rounding).
        """
        s, T = self.settings, self.temperatures
        total = torch.zeros(q.shape[0], dtype=q.dtype, device=q.device)
        pixel, chamfer = "P" in self.selected, "C" in self.selected
        kin = None
        if pixel or chamfer:
            if shape is None and self.native and native.supports_poses(self.body, q):  # no gradient asked for: the C library
                caps, valid = native.pose_capsules_native(self.body, q, maps.cameras)
            else:
                kin = self.body(q, shape=shape)
                caps, valid = self._projection_impl(kin.axes, kin.radii, maps.cameras)
            o = self._lattice(
                caps, valid, self.part_weight(None), maps.silhouette if silhouette is None else silhouette, maps.distance,
                maps.max_distance, pixel, chamfer, s.union, self._occluders(maps), "bilinear",
            )  # fmt: skip
            cw = torch.ones(len(maps.cameras), dtype=q.dtype, device=q.device) if maps.camera_weight is None else maps.camera_weight.to(q.dtype)
            total = total + self._image_terms(o, maps.silhouette_area[:, None], cw[:, None], p_form)
        if "K" in self.selected and maps.keypoints is not None:
            joints = self.body(q, shape=shape).joints if shape is not None else None
            total = total + self.keypoints(q, maps, joints=joints).sum(1) / T["K"]
        if "O" in self.selected and use_orientation:
            total = total + self.O(q[:, self.body.heading_dof], displacement) / T["O"]
        if s.floor is not None:
            if kin is None:
                kin = self.body(q, shape=shape)
            total = total + self.floor(q, axes=kin.axes, radii=kin.radii)
        return -total

    def _image_terms(self, o: Overlap, silhouette_area: torch.Tensor, weight: torch.Tensor, p_form: str | None) -> torch.Tensor:
        """The selected P and C of :meth:`objective` from the overlap sums ``o`` (each ``(V, P)``), summed over
        the cameras ``(P,)`` (each camera's ``weight``), over their temperatures."""
        s, T = self.settings, self.temperatures
        total = 0.0
        if o.inter is not None and "P" in self.selected:
            p = pixel_score(o.inter, o.area, silhouette_area, form=p_form or s.p_form, p_max=s.p_max)
            total = total + (p * weight).sum(0) / T["P"]
        if o.distance_sum is not None and "C" in self.selected:
            total = total + (self.C(o.distance_sum, o.count) * weight).sum(0) / T["C"]
        return total

    def frames_objective(self, q: torch.Tensor, frames: "FrameStack", *, shape: torch.Tensor | None = None, p_form: str | None = None) -> torch.Tensor:
        """:meth:`objective` ``(F,)`` of each pose ``q[i]`` on its own frame ``frames.maps[i]``, without O (one pose has no displacement).

        The same values as ``objective(q[i:i + 1], frames.maps[i], silhouette=frames.silhouettes[i], ...)``
        frame by frame, in one pass where the frames share their cameras
        (:class:`FrameStack`): the poses go through one forward kinematics and
        projection, and each frame's cameras read its own maps as cameras of one
        lattice pass (``F x V`` of them, one pose each), so a fit over several
        frames (:func:`~mocap_torch.refine.fit_shape`) pays about one frame's
        eager overhead instead of one per frame.
        """
        maps, F = frames.maps, q.shape[0]
        if len(maps) != F:
            raise ValueError(f"frames_objective needs one frame's maps per pose, got {len(maps)} for {F}")
        if frames.silhouette is None:  # the frames do not share their cameras: one by one
            return torch.cat([
                self.objective(q[i : i + 1], m, shape=shape, use_orientation=False, silhouette=sil, p_form=p_form)
                for i, (m, sil) in enumerate(zip(maps, frames.silhouettes))
            ])  # fmt: skip
        s, T = self.settings, self.temperatures
        total = torch.zeros(F, dtype=q.dtype, device=q.device)
        pixel, chamfer = "P" in self.selected, "C" in self.selected
        kin = None
        if pixel or chamfer:
            kin = self.body(q, shape=shape)
            caps, valid = self._projection_impl(kin.axes, kin.radii, maps[0].cameras)  # each (V, L, F)
            V, L = valid.shape[:2]

            def per_frame(x):  # (V, L, F) -> (F * V, L, 1): frame f's cameras see its pose alone
                return x.permute(2, 0, 1).reshape(F * V, L, 1)

            o = lattice_overlap(
                Capsules(*(per_frame(c) for c in caps)), per_frame(valid), self.part_weight(None), frames.silhouette, frames.distance,
                maps[0].max_distance, s.n_along, s.n_across, s.n_outline, pixel, chamfer, s.union,
                frames.occluder_depth if s.occluders else None, "bilinear",
            )  # fmt: skip
            o = Overlap(*(None if x is None else x.view(F, V).t() for x in o))  # (V, F): frame f's cameras, its pose
            total = total + self._image_terms(o, frames.silhouette_area.view(F, V).t(), frames.camera_weight.t().to(q.dtype), p_form)
        if "K" in self.selected:
            joints = None if shape is None else (kin if kin is not None else self.body(q, shape=shape)).joints
            zero = torch.zeros((), dtype=q.dtype, device=q.device)
            k = [zero if m.keypoints is None else self.keypoints(q[i : i + 1], m, joints=None if joints is None else joints[i : i + 1]).sum() for i, m in enumerate(maps)]
            total = total + torch.stack(k) / T["K"]
        if s.floor is not None:
            if kin is None:
                kin = self.body(q, shape=shape)
            total = total + self.floor(q, axes=kin.axes, radii=kin.radii)
        return -total

    def extra_repr(self) -> str:
        s = self.settings
        return f"scores={s.scores!r}, path={s.path!r}, lookup={s.lookup!r}, union={s.union}, compiled={self.compiled}"
