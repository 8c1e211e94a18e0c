"""Score modules (each holds its temperature) and the likelihood that fuses a chosen subset.

The likelihood is the model side of the filter: given the frame's
observations and cameras, it maps poses ``(P, D)`` (and which parts to look
at) to log-weight increments ``(P,)``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import torch
from torch import nn

from ..body import BodyModel
from ..cameras import Cameras
from ..render.raster import project_parts, sample_points, soft_outline, soft_silhouette
from .functional import (
    chamfer_score,
    chamfer_score_dense,
    fuse,
    orientation_score,
    pixel_score,
    lattice_scores,
    pixel_score_dense,
    sample_scores,
)

__all__ = ["PixelScore", "ChamferScore", "OrientationScore", "Likelihood", "parse_scores", "SCORE_NAMES", "FrameMaps"]

SCORE_NAMES = ("P", "C", "O")


def parse_scores(selection: str) -> tuple[str, ...]:
    """``"PCO"`` -> ``("P", "C", "O")``; any non-empty subset in any order, each letter once."""
    sel = str(selection).strip().upper()
    if not sel or any(c not in SCORE_NAMES for c in sel) or len(set(sel)) != len(sel):
        raise ValueError(f"scores must be a non-empty subset of P, C, O such as PCO, PC, PO, P, C; got {selection!r}")
    return tuple(c for c in SCORE_NAMES if c in sel)


class _Tempered(nn.Module):
    def __init__(self, temperature: float):
        super().__init__()
        if not (temperature > 0 and temperature < float("inf")):
            raise ValueError(f"temperature must be a positive finite number, got {temperature}")
        self.temperature = float(temperature)

    def extra_repr(self) -> str:
        return f"temperature={self.temperature}"


class PixelScore(_Tempered):
    """P = I / (N + 1) per camera; see :func:`~mocap_torch.scores.functional.pixel_score`."""

    def forward(self, samples, silhouette, silhouette_area, mode: str = "nearest") -> torch.Tensor:
        return pixel_score(samples, silhouette, silhouette_area, mode)


class ChamferScore(_Tempered):
    """C = -(1/n) sum of the distance map over the model's outline; see :func:`chamfer_score`."""

    def forward(self, samples, distance, outside: float, mode: str = "nearest") -> torch.Tensor:
        return chamfer_score(samples, distance, outside, mode)


class OrientationScore(_Tempered):
    """O = -theta^2 |P_t - P_{t-m}|; see :func:`orientation_score`."""

    def forward(self, heading, displacement) -> torch.Tensor:
        return orientation_score(heading, displacement)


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
    """

    cameras: Cameras
    silhouette: torch.Tensor
    distance: torch.Tensor
    silhouette_area: torch.Tensor
    max_distance: float
    camera_weight: torch.Tensor | None = None
    occluder_depth: torch.Tensor | None = None

    @classmethod
    def from_observations(cls, obs, cameras: Cameras, camera_weight=None, occluder_depth=None, max_distance=None) -> "FrameMaps":
        sil = obs.silhouette
        dist = obs.distance
        area = getattr(obs, "silhouette_area", None)
        if area is None:
            area = sil.sum((1, 2, 3))
        md = float(dist.amax()) if max_distance is None else float(max_distance)
        return cls(cameras, sil, dist, area, md, camera_weight, occluder_depth)


class Likelihood(nn.Module):
    """The fused likelihood of poses against one frame.

    Args:
        body: the body model.
        scores: which scores, e.g. ``"PCO"``.
        T_P, T_C, T_O: the temperatures.
        path: ``"samples"`` (sample points, fast) or ``"dense"`` (soft
            rasteriser over the whole image; the reference).
        lookup: ``"nearest"`` or ``"bilinear"`` (sample path only).
        n_along, n_across, n_outline: sample lattice per part.
        sigma: soft-silhouette edge width in pixels (dense path).
        union: score the union of the parts (overlaps counted once, hidden
            outline points left out), as a renderer would; sample path with
            nearest lookups only.
        profile: accumulate seconds per stage (kinematics, projection, scores)
            in ``timings`` (synchronising CUDA when ``device_sync`` is set).
            Compiled, the lattice and its lookups are one fused kernel: its
            time is the ``scores`` stage (rendering the sample lattice included).
        compile: run the sample path through ``torch.compile``: one graph for
            every partial body and particle count (the particle dimension is
            dynamic); the first call compiles (tens of seconds, seconds once
            inductor's on-disk cache is warm). Where compiling fails (no C++
            compiler, an unsupported backend) it warns once and runs eager.
        chunk: particles scored per kernel call on the sample path; more are
            scored in blocks of this many, whose per-point buffers stay in the
            caches (in one call, 4,000 particles ran about 25 % slower per
            particle than 1,000 on our 2-core machines).
    """

    def __init__(
        self,
        body: BodyModel,
        scores: str = "PCO",
        T_P: float = 0.3,
        T_C: float = 1.0,
        T_O: float = 0.05,
        path: str = "samples",
        lookup: str = "nearest",
        n_along: int = 6,
        n_across: int = 3,
        n_outline: int = 6,
        sigma: float = 0.5,
        compile: bool = False,
        union: bool = True,
        profile: bool = False,
        chunk: int = 1024,
    ):
        super().__init__()
        self.union = bool(union)
        self.profile = bool(profile)
        self.device_sync = False
        self.timings: dict[str, float] = {}
        self.body = body
        self.selected = parse_scores(scores)
        if path not in ("samples", "dense"):
            raise ValueError(f"likelihood path must be one of ['samples', 'dense'], got {path!r}")
        if lookup not in ("nearest", "bilinear"):
            raise ValueError(f"lookup must be one of ['nearest', 'bilinear'], got {lookup!r}")
        self.path, self.lookup = path, lookup
        self.n_along, self.n_across, self.n_outline, self.sigma = n_along, n_across, n_outline, sigma
        self.P = PixelScore(T_P)
        self.C = ChamferScore(T_C)
        self.O = OrientationScore(T_O)
        self._part_weights: dict = {}
        self.chunk = int(chunk)
        if self.chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.compiled = bool(compile)
        # separate compiled stages: fused as one graph, inductor recomputes the
        # kinematics inside the per-point loops, which is slower than apart
        self._stages = {"kinematics": self._kinematics_impl, "projection": self._projection_impl, "scores": self._sample_impl}
        if compile:
            # every Likelihood shares these functions' compiled variants (body, cameras,
            # map size, selection): a sweep or benchmark in one process needs more
            # than dynamo's default 8 before it would fall back to eager
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
        self._compiled = {k: torch.compile(f, dynamic=None) for k, f in self._stages.items()} if compile else {}

    def _tick(self, stage: str, t0: float) -> float:
        """With ``profile``, add the time since ``t0`` to ``timings[stage]``; returns now."""
        if self.device_sync:
            torch.cuda.synchronize()
        t = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + t - t0
        return t

    def _run(self, stage: str, *args):
        """One stage, compiled when asked (falling back to eager if compiling fails), timed with ``profile``."""
        t = time.perf_counter() if self.profile else 0.0
        fn = self._compiled.get(stage)
        if fn is None:
            out = self._stages[stage](*args)
        else:
            dim = 0 if stage != "scores" else args[0].ndim - 1  # the particle dimension of the first input
            if args[0].shape[dim] > 1:
                # it changes between calls (init search, filter, benchmark): one dynamic graph, no recompiles
                torch._dynamo.maybe_mark_dynamic(args[0], dim)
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

    def _projection_impl(self, axes, cameras):
        """Part axes -> capsules ``(8, V, L, P)`` (end points, pixel radii, depths) and validity ``(V, L, P)``."""
        proj = project_parts(axes, self.body.radii, cameras)
        e, r, z = proj.ends, proj.radii, proj.depth
        caps = torch.stack([e[..., 0, 0], e[..., 0, 1], e[..., 1, 0], e[..., 1, 1], r[..., 0], r[..., 1], z[..., 0], z[..., 1]])
        return caps.permute(0, 2, 3, 1).contiguous(), proj.valid.permute(1, 2, 0).contiguous()

    def _project(self, q, cameras):
        """Poses -> capsules and validity (:meth:`_projection_impl`)."""
        return self._run("projection", self._run("kinematics", q), cameras)

    def _sample_impl(self, caps, valid, part_weight, silhouette, silhouette_area, distance, max_distance, occluders):
        return lattice_scores(
            caps, valid, part_weight, silhouette, silhouette_area, distance, max_distance,
            self.n_along, self.n_across, self.n_outline, "P" in self.selected, "C" in self.selected, self.union,
            occluders,
        )  # fmt: skip

    def _sample_bilinear(self, q, part_weight, cameras, silhouette, silhouette_area, distance, max_distance):
        kin = self.body(q)
        sp = sample_points(project_parts(kin.axes, kin.radii, cameras), self.n_along, self.n_across, self.n_outline)
        return sample_scores(
            sp, silhouette, silhouette_area, distance, max_distance, part_weight,
            "P" in self.selected, "C" in self.selected, "bilinear",
        )  # fmt: skip

    def _image_kernel(self, q, part_weight, maps: "FrameMaps"):
        """FK -> projection -> sample lattice -> P and C."""
        args = (maps.silhouette, maps.silhouette_area, maps.distance, maps.max_distance)
        if self.lookup == "bilinear":
            return self._sample_bilinear(q, part_weight, maps.cameras, *args)
        if q.shape[0] > self.chunk:
            # blocks of particles whose per-point buffers stay in the caches; the
            # scores are per particle, so the result is the same
            outs = [self._image_kernel(c, part_weight, maps) for c in q.split(self.chunk)]
            return tuple(None if o[0] is None else torch.cat(o) for o in zip(*outs))
        caps, valid = self._project(q, maps.cameras)
        return self._run("scores", caps, valid, part_weight, *args, maps.occluder_depth)

    def part_weight(self, parts) -> torch.Tensor:
        """``(L,)`` 1 for the selected parts (all when ``parts`` is None), cached per selection."""
        key = (None if parts is None else tuple(int(p) for p in parts), self.body.device, self.body.dtype)
        w = self._part_weights.get(key)
        if w is None:
            w = torch.zeros(self.body.L, dtype=self.body.dtype, device=self.body.device)
            w[list(range(self.body.L)) if parts is None else list(key[0])] = 1.0
            self._part_weights[key] = w
        return w

    @property
    def temperatures(self) -> dict[str, float]:
        return {"P": self.P.temperature, "C": self.C.temperature, "O": self.O.temperature}

    def scores(
        self,
        q: torch.Tensor,
        maps: FrameMaps,
        parts=None,
        displacement: torch.Tensor | None = None,
        use_orientation: bool = True,
    ) -> dict[str, torch.Tensor]:
        """Raw scores of poses ``(P, D)``: name -> ``(P, V)`` for P and C, ``(P,)`` for O.

        ``parts`` restricts P and C to a partial body (indices of parts); O
        is computed when selected and ``use_orientation`` (the torso factor).
        """
        out: dict[str, torch.Tensor] = {}
        need_image = any(s in self.selected for s in "PC")
        if need_image:
            if self.path == "samples":
                p, c = self._image_kernel(q, self.part_weight(parts), maps)
                if p is not None:
                    out["P"] = p
                if c is not None:
                    out["C"] = c
            else:
                kin = self.body(q)
                axes, radii = kin.axes, kin.radii
                if parts is not None:
                    idx = torch.as_tensor(tuple(parts), dtype=torch.long, device=axes.device)
                    axes, radii = axes[:, idx], radii[idx]
                proj = project_parts(axes, radii, maps.cameras)
                H, W = maps.silhouette.shape[-2:]
                if "P" in self.selected:
                    out["P"] = pixel_score_dense(soft_silhouette(proj, H, W, self.sigma), maps.silhouette)
                if "C" in self.selected:
                    out["C"] = chamfer_score_dense(soft_outline(proj, H, W, self.sigma), maps.distance)
            if maps.camera_weight is not None:
                cw = maps.camera_weight.to(q.dtype)
                for k in ("P", "C"):
                    if k in out:
                        out[k] = out[k] * cw  # a dropped camera scores every particle 0: flat
        if "O" in self.selected and use_orientation:
            out["O"] = self.O(q[:, self.body.heading_dof], displacement)
        return out

    def forward(
        self,
        q: torch.Tensor,
        maps: FrameMaps,
        parts=None,
        displacement: torch.Tensor | None = None,
        use_orientation: bool = True,
        log_weights: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Fused log-weight ``(P,)`` of poses ``(P, D)`` (plus ``log_weights`` when given)."""
        s = self.scores(q, maps, parts, displacement, use_orientation)
        if not s:
            return torch.zeros(q.shape[0], dtype=q.dtype, device=q.device) if log_weights is None else log_weights
        return fuse(s, self.temperatures, log_weights)
