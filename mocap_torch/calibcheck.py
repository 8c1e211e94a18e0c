"""A calibration check before tracking: do the cameras' silhouettes agree in 3D?

A wrong or mis-ordered calibration fails nowhere: the tracker follows garbage.
This module carves a coarse visual hull of a few frames' silhouettes over the
floor area (:func:`mocap_torch.cameras.floor_bounds`, 0 to 2.2 m high) and
projects it back, so that a camera whose calibration disagrees with the others
is named before tracking starts.

Each camera ``v`` is judged against the hull carved by the *other* cameras
(leave-one-out: a bad camera cannot veto the hull it is judged by), projected
into ``v``:

- ``precision``: the fraction of the projected hull that falls on ``v``'s silhouette;
- ``recall``: the fraction of ``v``'s silhouette that the projected hull explains;
- ``score``: the median over the frames of ``max(precision, recall)``.

Each can drop for a benign reason: precision when the hull is fat (few
cameras, two of them facing each other) or when ``v`` sees the subject partly
hidden; recall when another camera sees it partly hidden (its silhouette then
carves the hull). Both drop when ``v``'s calibration is off. Voxels that a known
obstacle of ``scene.toml`` hides from a camera get no vote from it.

A bad camera also spoils the hulls that the good ones are judged by, so:

1. the rig agrees when every camera's score is at least ``threshold``;
2. else the check looks for a *consensus*: the largest majority, of at least
   three cameras, that agree among themselves; the cameras outside it are named;
3. and it tries each pair of cameras with their calibrations exchanged: a pair
   whose exchange makes the whole rig agree (better than the consensus does)
   is reported as swapped (a mis-ordered calibration);
4. when neither explains it, the rig disagrees as a whole (wrong units, world
   frame, or most cameras wrong): one general warning.

Cameras whose silhouette is tiny (the subject hidden or out of view) or huge
(background subtraction failed) are not judged on that frame. With fewer than
three judged cameras the check does not judge (the hull of one camera is its
whole viewing cone: nothing to compare); with three it can say that they
disagree but not which one is wrong.

Poor silhouettes disagree as a wrong calibration does, so before it names a
camera the check looks at the silhouettes themselves: one person seen by a
camera is one piece, give or take a few specks, so a camera whose largest
piece holds less than :data:`MIN_COHERENCE` of its silhouette (median over
the frames: fragments, or a second blob such as a bystander or the ghost of
the subject in an estimated background) or whose silhouette covers most of the
image on most frames has poor silhouettes. When the rig does not agree and a
judged camera's silhouettes are poor, the check says that they look poor and
names no camera; when it agrees, it says so and adds which look poor.

The hull is carved coarse to fine: cells of ``3 * voxel`` are kept when their
projected box (the bounding box of their eight projected corners, through the
distortion, projected once) holds silhouette pixels in at least two cameras,
counted with a summed-area table; their ``voxel``-sized children are then
tested at their centres. Everything is batched over cells, voxels and pixels;
only the handful of cameras and camera subsets are Python loops.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import logging
import math
import time
from dataclasses import dataclass
from typing import Sequence

import torch
import torch.nn.functional as F

from .cameras import Cameras, floor_bounds

__all__ = ["CalibrationCheck", "check_calibration", "check_capture", "frame_indices"]

MAX_CELLS = 150_000  # coarse cells at most (12 cm cells: a 6 x 5 m room has 38,000, a 10 x 10 m one 124,000)
MAX_FLOOR = 100.0  # metres: a floor area wider than this between the cameras means wrong units
# the share of a camera's silhouette in its largest (8-connected) piece, median over the frames, below which its
# silhouettes are poor: one person is one piece give or take specks (measured: 0.89-1.0 on the home scene and on
# sequenceB_1's masks; fragments 0.05-0.6, the ghost of the subject in an estimated plate 0.45-0.65)
MIN_COHERENCE = 0.75


@dataclass(frozen=True)
class CalibrationCheck:
    """What :func:`check_calibration` found.

    Attributes:
        judged: whether the check could judge the rig (at least three cameras
            saw the subject on one of the frames).
        ok: no camera was named and the rig does not disagree as a whole (also
            True when the check could not judge, except for a floor area so
            large that the units must be wrong).
        scores, precision, recall: per camera name, the agreement (0..1,
            median over the frames) of the hull carved by the other cameras of
            the consensus with its silhouettes; ``score = max(precision,
            recall)``; None for a camera that was not judged.
        suspects: the names of the cameras whose calibration disagrees.
        swapped: a pair of camera names whose calibrations look exchanged, or None.
        rig_score: the worst leave-one-out score of all the judged cameras
            together (below ``threshold``: the rig does not agree), or None.
        frames: the frame indices checked; ``judged_frames`` those on which at
            least three cameras saw the subject.
        message: one line for the log.
        threshold: the score below which a set of cameras does not agree.
        seconds: the time the check took.
        poor: the cameras whose silhouettes look poor (fragmented, more than one
            blob, or most of the image); when the rig does not agree and one of
            them was judged, the check names no camera (``judged`` False).
        coherence: per camera name, the share of its silhouette in its largest
            piece (median over the frames it was judged on), or None.
    """

    judged: bool
    ok: bool
    scores: dict
    precision: dict
    recall: dict
    suspects: tuple = ()
    swapped: tuple | None = None
    rig_score: float | None = None
    frames: tuple = ()
    judged_frames: tuple = ()
    message: str = ""
    threshold: float = 0.0
    seconds: float = 0.0
    poor: tuple = ()
    coherence: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-ready summary (for ``run.json``)."""
        r = lambda d: {k: (None if v is None else round(float(v), 3)) for k, v in d.items()}  # noqa: E731
        return {
            "judged": self.judged,
            "ok": self.ok,
            "suspects": list(self.suspects),
            "swapped": list(self.swapped) if self.swapped else None,
            "rig_score": None if self.rig_score is None else round(float(self.rig_score), 3),
            "scores": r(self.scores),
            "precision": r(self.precision),
            "recall": r(self.recall),
            "frames": list(self.frames),
            "judged_frames": list(self.judged_frames),
            "threshold": self.threshold,
            "seconds": round(self.seconds, 4),
            "message": self.message,
            "poor_silhouettes": list(self.poor),
            "coherence": r(self.coherence),
        }


def frame_indices(n_frames: int, fps: float, start: int = 0, count: int = 4, span_s: float = 1.0) -> list[int]:
    """Up to ``count`` frame indices, evenly stepped over the first ``span_s`` seconds from ``start``."""
    last = min(n_frames - 1, start + max(0, int(round(span_s * fps)) - 1))
    if last < start or count < 1:
        return []
    step = max(1, (last - start) // max(1, count - 1))
    return list(range(start, last + 1, step))[:count]


# ----------------------------------------------------------------------------- carving
class _Grid:
    """The fine voxels (children of the coarse cells) and, for the coarse cells, their projected boxes in every camera."""

    def __init__(self, cams: Cameras, bounds, height: float, voxel: float, sub: int) -> None:
        x0, x1, y0, y1 = bounds
        dev, dt = cams.device, cams.dtype
        # a large hall gets coarser voxels rather than more of them
        voxel = max(voxel, ((x1 - x0) * (y1 - y0) * height / MAX_CELLS) ** (1 / 3) / sub)
        cell = voxel * sub
        nx, ny, nz = (max(1, math.ceil((b - a) / cell)) for a, b in ((x0, x1), (y0, y1), (0.0, height)))
        self.shape = (nx, ny, nz)
        self.origin = torch.tensor([x0, y0, 0.0], dtype=dt, device=dev)
        self.cell, self.voxel, self.sub = cell, voxel, sub
        # the (nx+1, ny+1, nz+1) cell corners, projected once into every camera
        ax = [torch.arange(n + 1, dtype=dt, device=dev) * cell for n in (nx, ny, nz)]
        corners = torch.stack(torch.meshgrid(*ax, indexing="ij"), -1) + self.origin  # (nx+1, ny+1, nz+1, 3)
        uv, depth = cams.project(corners)  # (..., V, 2), (..., V)
        W, H = (int(s) for s in cams.size.amax(0).round().tolist())  # the silhouettes' (padded) size
        self.size = (W, H)
        lo = hi = bad = None
        for dx, dy, dz in itertools.product((0, 1), repeat=3):
            s = (slice(dx, nx + dx), slice(dy, ny + dy), slice(dz, nz + dz))
            c, b = uv[s], depth[s] <= 0.05
            lo = c if lo is None else torch.minimum(lo, c)
            hi = c if hi is None else torch.maximum(hi, c)
            bad = b if bad is None else bad | b
        # boxes (V, cells) in integer pixels, one pixel of slack for the curvature of distorted edges
        lo = lo.reshape(-1, len(cams), 2).transpose(0, 1)
        hi = hi.reshape(-1, len(cams), 2).transpose(0, 1)
        self.behind = bad.reshape(-1, len(cams)).T  # a corner behind the camera: the box means nothing
        big = float(max(W, H) * 4)
        self.u0 = torch.floor(lo[..., 0] - 1).clamp(-1, big).long()
        self.u1 = torch.ceil(hi[..., 0] + 1).clamp(-1, big).long()
        self.v0 = torch.floor(lo[..., 1] - 1).clamp(-1, big).long()
        self.v1 = torch.ceil(hi[..., 1] + 1).clamp(-1, big).long()
        # children offsets of a cell, in metres: (sub^3, 3)
        o = (torch.arange(sub, dtype=dt, device=dev) + 0.5) * voxel
        self.children = torch.stack(torch.meshgrid(o, o, o, indexing="ij"), -1).reshape(-1, 3)
        self.cams = cams

    def candidates(self, sil: torch.Tensor, judged: torch.Tensor, min_views: int = 2) -> torch.Tensor:
        """Indices of the cells whose box holds silhouette pixels in at least ``min_views`` judged cameras."""
        V, W, H = sil.shape[0], self.size[0], self.size[1]
        sat = F.pad(sil.reshape(V, H, W).float().cumsum(1).cumsum(2), (1, 0, 1, 0))  # (V, H+1, W+1)
        u0, u1 = self.u0.clamp(0, W), (self.u1 + 1).clamp(0, W)
        v0, v1 = self.v0.clamp(0, H), (self.v1 + 1).clamp(0, H)
        flat = sat.reshape(V, -1)
        g = lambda v, u: torch.gather(flat, 1, v * (W + 1) + u)  # noqa: E731
        count = g(v1, u1) - g(v0, u1) - g(v1, u0) + g(v0, u0)  # (V, cells)
        may = (count > 0.5) | self.behind
        votes = (may & judged[:, None]).sum(0)
        return torch.nonzero(votes >= min_views)[:, 0]

    def permuted(self, index: torch.Tensor, cams: Cameras) -> "_Grid":
        """The same grid for the cameras ``cams`` whose calibrations are this grid's at ``index``."""
        g = copy.copy(self)
        g.u0, g.u1, g.v0, g.v1, g.behind = (x[index] for x in (self.u0, self.u1, self.v0, self.v1, self.behind))
        g.cams = cams
        return g

    def voxels(self, cells: torch.Tensor) -> torch.Tensor:
        """The centres ``(M, 3)`` of the children of ``cells``."""
        nx, ny, nz = self.shape
        iz = cells % nz
        iy = (cells // nz) % ny
        ix = cells // (nz * ny)
        base = torch.stack([ix, iy, iz], -1).to(self.origin.dtype) * self.cell + self.origin  # (C, 3)
        return (base[:, None, :] + self.children[None]).reshape(-1, 3)


@dataclass
class _Views:
    """The fine voxels that two silhouettes at least hold, seen from every camera: ``inside (V, M)`` (in the
    image and on the silhouette), ``fov (V, M)`` (in the image, in front), flat pixel ``index (V, M)``,
    ``footprint (V, M)`` (pixels per voxel side) and ``hidden (V, M)`` (behind a known obstacle)."""

    inside: torch.Tensor
    fov: torch.Tensor
    index: torch.Tensor
    footprint: torch.Tensor
    hidden: torch.Tensor


def _boxes(obstacles, dtype, device) -> torch.Tensor | None:
    """The obstacles of ``scene.toml`` as ``(n, 7)``: centre, half size, yaw."""
    if not obstacles:
        return None
    rows = [[*map(float, o.center), *(float(x) / 2 for x in o.size), float(o.yaw)] for o in obstacles]
    return torch.tensor(rows, dtype=dtype, device=device)


def _hidden(centres: torch.Tensor, X: torch.Tensor, boxes: torch.Tensor, margin: float) -> torch.Tensor:
    """``(V, M)``: the segment from camera ``v``'s centre to voxel ``m`` passes through an obstacle box before it
    (slab test in each box's frame, batched over cameras x voxels x boxes)."""
    c, half, yaw = boxes[:, None, None, :3], boxes[:, None, None, 3:6], boxes[:, None, None, 6]
    cos, sin = torch.cos(yaw), torch.sin(yaw)

    def local(p):  # world -> box frame: rotate by -yaw about z around the centre
        d = p - c
        return torch.stack([cos * d[..., 0] + sin * d[..., 1], -sin * d[..., 0] + cos * d[..., 1], d[..., 2]], -1)

    o = local(centres[None, :, None, :])  # (n, V, 1, 3)
    d = local(X[None, None, :, :]) - o  # (n, V, M, 3): the segment, s in [0, 1]
    d = torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    t1, t2 = (-half - o) / d, (half - o) / d
    t_in = torch.minimum(t1, t2).amax(-1)
    t_out = torch.maximum(t1, t2).amin(-1)
    length = d.norm(dim=-1)
    hit = (t_out >= t_in.clamp_min(0.0)) & (t_in * length < length - margin)  # enters the box before the voxel
    return hit.any(0)


def _views(cams: Cameras, X: torch.Tensor, sil: torch.Tensor, voxel: float, boxes: torch.Tensor | None = None) -> _Views:
    V, H, W = sil.shape[0], sil.shape[-2], sil.shape[-1]
    uv, depth = cams.project(X)  # (M, V, 2), (M, V)
    uv, depth = uv.transpose(0, 1), depth.T
    u, v = torch.round(uv[..., 0]), torch.round(uv[..., 1])
    Wv, Hv = cams.size[:, 0:1].round(), cams.size[:, 1:2].round()  # each camera's own image (a mixed rig: within the padded maps)
    fov = (depth > 0.05) & (u >= 0) & (u <= Wv - 1) & (v >= 0) & (v <= Hv - 1)
    index = (v.clamp(0, H - 1) * W + u.clamp(0, W - 1)).long()
    inside = torch.gather(sil.reshape(V, -1), 1, index) & fov
    keep = inside.sum(0) >= 2  # no hull holds a voxel that fewer than two silhouettes hold
    X, inside, fov, index, depth = X[keep], inside[:, keep], fov[:, keep], index[:, keep], depth[:, keep]
    footprint = cams.K[:, 0, 0, None] * voxel / depth.clamp_min(0.05)
    if boxes is None or X.shape[0] == 0:
        hidden = torch.zeros_like(fov)
    else:
        hidden = fov & ~inside & _hidden(cams.centres, X, boxes, voxel)
    return _Views(inside, fov, index, footprint, hidden)


def _agreement(views: _Views, hull: torch.Tensor, v: int, sil: torch.Tensor, sil_tol: torch.Tensor) -> tuple[float, float]:
    """``(precision, recall)`` of the voxels ``hull (M,)`` against camera ``v``'s silhouette ``sil (V, H, W)``.

    Precision counts the hull voxels ``v`` sees (in its image, not behind a
    known obstacle) whose centre falls on its silhouette (``sil_tol``: dilated
    by one pixel); recall the silhouette pixels covered by the hull's
    projection, each voxel splatted as a square about its footprint wide.
    """
    H, W = sil.shape[-2], sil.shape[-1]
    seen = hull & views.fov[v] & ~views.hidden[v]
    idx = views.index[v][seen]
    if idx.numel() == 0:
        return 0.0, 0.0
    precision = float(sil_tol[v].reshape(-1)[idx].float().mean())
    k = int(views.footprint[v][seen].median().round().clamp(1, 15)) | 1  # odd, about one voxel's footprint
    splat = torch.zeros(H * W, dtype=torch.float32, device=sil.device)
    splat[idx] = 1.0
    splat = F.max_pool2d(splat.reshape(1, 1, H, W), (1, k), stride=1, padding=(0, k // 2))  # a k x k square, separably
    splat = F.max_pool2d(splat, (k, 1), stride=1, padding=(k // 2, 0))[0, 0] > 0.5
    s = sil[v]
    recall = float((splat & s).sum()) / max(1.0, float(s.sum()))
    return precision, recall


class _Rig:
    """The checked frames under one assignment of calibrations to cameras.

    Agreements ``(T, v)`` (the hull of the cameras ``T`` against camera ``v``)
    are computed on demand, over the frames on which all of ``T`` and ``v``
    were judged, and remembered.
    """

    def __init__(self, cams: Cameras, sils: list, judged: list, voxel: float, height: float, boxes, grid=None) -> None:

        self.cams, self.sils, self.judged, self.voxel, self.height, self.boxes = cams, sils, judged, voxel, height, boxes
        self.grid = grid if grid is not None else _Grid(cams, floor_bounds(cams), height, voxel, 3)
        self._views: dict[int, tuple] = {}
        self._memo: dict[tuple, tuple[float, float, float] | None] = {}

    def views(self, f: int):
        if f not in self._views:
            sil, j = self.sils[f], self.judged[f]
            X = self.grid.voxels(self.grid.candidates(sil, j))
            tol = F.max_pool2d(sil[:, None].float(), 3, stride=1, padding=1)[:, 0] > 0.5
            self._views[f] = (_views(self.cams, X, sil, self.grid.voxel, self.boxes), tol)
        return self._views[f]

    def frames_with(self, cams: Sequence[int]) -> list[int]:
        return [f for f, j in enumerate(self.judged) if int(j.sum()) >= 3 and all(bool(j[c]) for c in cams)]

    def hull(self, views: _Views, T: Sequence[int]) -> torch.Tensor:
        """The voxels inside (or hidden by a known obstacle from) every camera of ``T``, and inside two of them at least."""
        T = list(T)
        inside = views.inside[T]
        return (inside | views.hidden[T]).all(0) & (inside.sum(0) >= 2)

    def agreement(self, T: Sequence[int], v: int) -> tuple[float, float, float] | None:
        """``(score, precision, recall)``, medians over the frames (score: of ``max(precision, recall)``), or None without a frame."""
        key = (tuple(sorted(T)), v)
        if key not in self._memo:
            vals = []
            for f in self.frames_with([*T, v]):
                views, tol = self.views(f)
                p, r = _agreement(views, self.hull(views, key[0]), v, self.sils[f], tol)
                vals.append((max(p, r), p, r))
            self._memo[key] = tuple(torch.tensor(vals).median(0).values.tolist()) if vals else None
        return self._memo[key]

    def consistency(self, S: Sequence[int], stop_below: float | None = None) -> float | None:
        """The worst leave-one-out score within ``S`` (None when no frame judged all of ``S``);
        with ``stop_below``, the first score below it is returned at once."""
        worst = None
        for v in S:
            a = self.agreement([u for u in S if u != v], v)
            if a is None:
                return None
            worst = a[0] if worst is None else min(worst, a[0])
            if stop_below is not None and worst < stop_below:
                break
        return worst

    def empty(self, S: Sequence[int]) -> bool:
        """Whether the hull of all of ``S`` is empty on every frame that judged them."""
        return all(not bool(self.hull(self.views(f)[0], S).any()) for f in self.frames_with(S))

    def exchanged(self, a: int, b: int) -> "_Rig":
        """The same silhouettes with the calibrations of cameras ``a`` and ``b`` exchanged."""
        perm = list(range(len(self.cams)))
        perm[a], perm[b] = b, a
        c = self.cams
        i = torch.as_tensor(perm, device=c.device)
        cams = Cameras(c.K[i], c.dist[i], c.R[i], c.t[i], c.size[i], c.names)
        return _Rig(cams, self.sils, self.judged, self.voxel, self.height, self.boxes, grid=self.grid.permuted(i, cams))


def _as_frames(silhouettes) -> list[torch.Tensor]:
    """``(V, 1, H, W)``, ``(F, V, 1, H, W)`` or a sequence of ``(V, 1, H, W)`` -> a list of ``(V, H, W)`` bool."""
    if isinstance(silhouettes, torch.Tensor):
        silhouettes = [silhouettes] if silhouettes.ndim == 4 else list(silhouettes)
    out = []
    for s in silhouettes:
        if not isinstance(s, torch.Tensor) or s.ndim != 4 or s.shape[1] != 1:
            shape = tuple(s.shape) if isinstance(s, torch.Tensor) else type(s).__name__
            raise ValueError(f"silhouettes must be (V, 1, H, W) per frame, got {shape}")
        out.append((s[:, 0] > 0.5) if s.is_floating_point() else s[:, 0].bool())
    if not out:
        raise ValueError("silhouettes: no frame given")
    return out


def _names(cams: Cameras, idx) -> str:
    return ", ".join(f"'{cams.names[i]}'" for i in idx)


def _coherence(sil: torch.Tensor) -> list[float | None]:
    """Per camera of ``sil (V, H, W)`` bool, the share of its foreground in its largest 8-connected piece (None: empty)."""
    import numpy as np
    from scipy import ndimage

    out: list[float | None] = []
    for s in sil.cpu().numpy():
        lab, n = ndimage.label(s, structure=np.ones((3, 3), dtype=bool))
        if n == 0:
            out.append(None)
            continue
        sizes = np.bincount(lab.ravel())[1:]
        out.append(float(sizes.max()) / float(sizes.sum()))
    return out


def check_calibration(
    cameras: Cameras,
    silhouettes,
    *,
    frames: Sequence[int] | None = None,
    obstacles=None,
    voxel: float = 0.04,
    height: float = 2.2,
    threshold: float = 0.7,
    min_area: float = 0.004,
    max_area: float = 0.5,
) -> CalibrationCheck:
    """Check that the cameras' silhouettes agree in 3D; name the cameras whose calibration does not.

    Args:
        cameras: the ``V`` cameras at the silhouettes' resolution
            (``cameras.scaled(obs.scale)`` for an :class:`~mocap_torch.observe.Observations`).
        silhouettes: ``(V, 1, H, W)`` for one frame, ``(F, V, 1, H, W)`` or a
            sequence of ``(V, 1, H, W)`` (float {0, 1} or bool), e.g. ``obs.silhouette``.
        frames: the frame indices of ``silhouettes`` (for the report; default 0..F-1).
        obstacles: optional boxes of ``scene.toml`` (``center``, ``size``, ``yaw``): a
            camera casts no vote on the voxels they hide from it.
        voxel: the fine voxel side, metres (cells of ``3 * voxel`` are culled first).
        height: the top of the carved volume, metres (the floor area is
            :func:`mocap_torch.cameras.floor_bounds` of the cameras).
        threshold: a set of cameras agrees when every one's leave-one-out score
            (median over the frames of ``max(precision, recall)``) is at least this.
        min_area, max_area: a camera is judged on a frame when its silhouette
            covers this fraction of the image or more (less: the subject is
            hidden or out of view), and at most ``max_area`` (more: the
            background subtraction failed).

    Returns:
        a :class:`CalibrationCheck`; it never raises on disagreeing cameras.
    """
    t0 = time.perf_counter()
    sils = _as_frames(silhouettes)
    V = len(cameras)
    H, W = sils[0].shape[-2:]
    for s in sils:
        if tuple(s.shape) != (V, H, W):
            raise ValueError(f"silhouettes must be ({V}, 1, H, W) for the {V} cameras, got {(s.shape[0], 1, *s.shape[1:])}")
    size = cameras.size.round().long().tolist()
    if any(w > W or h > H for w, h in size) or (max(w for w, _ in size), max(h for _, h in size)) != (W, H):
        raise ValueError(f"cameras are {size[0][0]}x{size[0][1]} but the silhouettes {W}x{H}: give cameras.scaled(obs.scale)")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
    if not voxel > 0 or not height > 0:
        raise ValueError(f"voxel and height must be positive, got {voxel!r}, {height!r}")
    frames = tuple(range(len(sils))) if frames is None else tuple(int(f) for f in frames)
    if len(frames) != len(sils):
        raise ValueError(f"{len(frames)} frame indices for {len(sils)} frames of silhouettes")
    names = cameras.names
    dev = cameras.device
    sils = [s.to(dev) for s in sils]
    pixels = cameras.size.round().prod(-1).to(dev)  # each camera's own image, not the padding of a mixed rig
    area = [s.reshape(V, -1).float().sum(1) / pixels for s in sils]
    judged = [(a >= min_area) & (a <= max_area) for a in area]
    ok_frames = [f for f, j in enumerate(judged) if int(j.sum()) >= 3]
    none = {n: None for n in names}

    # the silhouettes themselves: fragmented, several blobs, or most of the image
    pieces = [_coherence(s) for s in sils]
    coherence: dict = {}
    poor: dict[int, str] = {}
    for v in range(V):
        vals = [pieces[f][v] for f in range(len(sils)) if bool(judged[f][v]) and pieces[f][v] is not None]
        coherence[names[v]] = float(torch.tensor(vals).median()) if vals else None
        shown = [f for f in range(len(sils)) if float(area[f][v]) >= min_area]
        huge = [f for f in shown if float(area[f][v]) > max_area]
        if shown and 2 * len(huge) > len(shown):
            poor[v] = f"covers most of the image (up to {max(float(area[f][v]) for f in huge):.0%})"
        elif vals and coherence[names[v]] < MIN_COHERENCE:
            poor[v] = f"is in pieces (its largest piece is {coherence[names[v]]:.0%} of it)"

    def poor_text(idx) -> str:
        return "; ".join(f"'{names[v]}' {poor[v]}" for v in idx)

    c_all = None

    def result(judged_, ok, scores, precision, recall, message, suspects=(), swapped=None):
        return CalibrationCheck(
            judged=judged_, ok=ok, scores=scores, precision=precision, recall=recall, suspects=tuple(suspects),
            swapped=swapped, rig_score=c_all, frames=frames, judged_frames=tuple(frames[f] for f in ok_frames),
            message=f"calibration check: {message}", threshold=threshold, seconds=time.perf_counter() - t0,
            poor=tuple(names[v] for v in sorted(poor)), coherence=coherence,
        )  # fmt: skip

    if V < 3:
        return result(False, True, none, none, none, f"not judged: the rig has {V} cameras and a hull carved from one camera means nothing (the check needs 3)")
    if not ok_frames:
        seen = max(int(j.sum()) for j in judged)
        if poor:
            msg = (f"not judged: the silhouettes look poor ({poor_text(sorted(poor))}), at most {seen} of the {V} cameras usable on frames "
                   f"{', '.join(map(str, frames))}: shoot a background plate (background/<cam>.png) or give masks")  # fmt: skip
            return result(False, True, none, none, none, msg)
        return result(False, True, none, none, none, f"not judged: at most {seen} of the {V} cameras saw the subject on frames {', '.join(map(str, frames))} (the check needs 3)")


    x0, x1, y0, y1 = floor_bounds(cameras)
    if max(x1 - x0, y1 - y0) > MAX_FLOOR:
        msg = f"not judged: the floor area between the cameras is {x1 - x0:.0f} x {y1 - y0:.0f} m: are the calibration's translations in metres?"
        return result(False, False, none, none, none, msg)
    rig = _Rig(cameras, sils, judged, voxel, height, _boxes(obstacles, cameras.dtype, dev))
    # the cameras judged together: all those ever judged if some frame has them all, else the largest set
    every = sorted({c for f in ok_frames for c in torch.nonzero(judged[f])[:, 0].tolist()})
    R = every if rig.frames_with(every) else max((torch.nonzero(judged[f])[:, 0].tolist() for f in ok_frames), key=len)
    unjudged = [names[c] for c in range(V) if c not in R]

    def report(S, outsiders=()):
        sc, pr, rc = dict(none), dict(none), dict(none)
        for v in S:
            a = rig.agreement([u for u in S if u != v], v)
            if a is not None:
                sc[names[v]], pr[names[v]], rc[names[v]] = a
        for v in outsiders:
            a = rig.agreement(list(S), v)
            if a is not None:
                sc[names[v]], pr[names[v]], rc[names[v]] = a
        return sc, pr, rc

    def span(sc, idx):
        vals = [sc[names[i]] for i in idx if sc[names[i]] is not None]
        if not vals:
            return "-"
        lo, hi = min(vals), max(vals)
        return f"{lo:.2f}" if abs(hi - lo) < 5e-3 else f"{lo:.2f}-{hi:.2f}"

    tail = f"; not judged: {', '.join(repr(n) for n in unjudged)}" if unjudged else ""
    c_all = rig.consistency(R)
    if c_all is not None and c_all >= threshold:
        sc, pr, rc = report(R)
        note = f"; the silhouettes look poor: {poor_text(sorted(poor))}" if poor else ""
        return result(True, True, sc, pr, rc, f"the {len(R)} cameras agree (scores {span(sc, R)}, threshold {threshold:.2f}){tail}{note}")
    bad = [v for v in R if v in poor]
    if bad:  # poor silhouettes disagree as a wrong calibration does: no camera is named
        sc, pr, rc = report(R)
        msg = (
            f"not judged: the silhouettes look poor ({poor_text(sorted(poor))}), so the cameras' disagreement (scores "
            f"{span(sc, R)}, threshold {threshold:.2f}) says nothing about the calibration: shoot a background plate "
            "(background/<cam>.png) or give masks, and look at the run's background/ for a ghost of the subject"
        )
        return result(False, True, sc, pr, rc, msg)

    # a consensus: the largest majority of at least three cameras that agree among themselves
    consensus, c_consensus = None, None
    for k in range(len(R) - 1, max(3, len(R) // 2 + 1) - 1, -1):
        scored = [(c, S) for S in itertools.combinations(R, k) if (c := rig.consistency(S)) is not None]
        if scored:
            c, S = max(scored)
            if c >= threshold:
                consensus, c_consensus = list(S), c
                break
    outsiders = [c for c in R if consensus is not None and c not in consensus]

    # a mis-ordered pair: does exchanging two calibrations make the whole rig agree? Taken when no
    # consensus explains the rig (two of four wrong), or when it makes the rig agree better than the
    # consensus agrees (two cameras facing each other see near mirror images: with their calibrations
    # exchanged, three of four can still agree)
    best_swap = None
    for a, b in itertools.combinations(R, 2):
        c = rig.exchanged(a, b).consistency(R, stop_below=threshold if c_consensus is None else c_consensus)
        if c is not None and c >= threshold and (c_consensus is None or c > c_consensus) and (best_swap is None or c > best_swap[0]):
            best_swap = (c, a, b)
    if best_swap is not None:
        c, a, b = best_swap
        sc, pr, rc = report(R)
        msg = (
            f"cameras {_names(cameras, (a, b))} disagree with the others: their calibrations look swapped "
            f"(scores {span(sc, (a, b))}; exchanged, all {len(R)} agree at {c:.2f}, threshold {threshold:.2f}){tail}"
        )
        return result(True, False, sc, pr, rc, msg, suspects=(names[a], names[b]), swapped=(names[a], names[b]))
    if consensus is not None:
        sc, pr, rc = report(consensus, outsiders)
        one = len(outsiders) == 1
        who = f"camera {_names(cameras, outsiders)} disagrees" if one else f"cameras {_names(cameras, outsiders)} disagree"
        it = "it" if one else "them"
        worst = "" if c_all is None else f", {c_all:.2f} at worst with {it}"
        msg = (
            f"{who} with the others (the other {len(consensus)} agree at {span(sc, consensus)} without {it}{worst}; "
            f"{'its' if one else 'their'} score {span(sc, outsiders)}, threshold {threshold:.2f}): "
            f"a wrong or mis-ordered calibration, or bad silhouettes{tail}"
        )
        return result(True, False, sc, pr, rc, msg, suspects=[names[c] for c in outsiders])
    sc, pr, rc = report(R)
    why = "no point of the floor area is inside every camera's silhouette" if rig.empty(R) else f"scores {span(sc, R)}, threshold {threshold:.2f}"
    who = f"no {max(3, len(R) // 2 + 1)} of the {len(R)} agree" if len(R) >= 4 else f"with {len(R)} cameras the check cannot tell which is wrong"
    msg = f"the cameras disagree with each other ({why}; {who}): check the calibration's units, world frame and camera order{tail}"
    return result(True, False, sc, pr, rc, msg)


def check_capture(
    capture,
    observe,
    cameras: Cameras | None = None,
    *,
    start: int = 0,
    count: int = 4,
    span_s: float = 1.0,
    threshold: float = 0.7,
    device=None,
    logger=None,
    reduce: int = 1,
) -> CalibrationCheck:
    """:func:`check_calibration` on ``count`` frames spread over the first ``span_s`` seconds from ``start``.

    The silhouettes come from ``observe`` (the tracker's
    :class:`~mocap_torch.observe.ObservationModel`, with its background or the
    capture's masks); the obstacles of ``scene.toml`` are used. A camera absent
    from a frame (``FrameBatch.present``) is not judged on it. The result's
    message goes to ``logger`` (a warning when the rig disagrees). It never
    raises: an error becomes a result that says the check was skipped.
    ``reduce``: the frames read shrunk so (``Capture.read``), for ``cameras`` of
    that resolution (``capture.cameras(reduce=k)``).
    """
    log = logger or logging.getLogger("mocap_torch.calibcheck")
    t0 = time.perf_counter()
    idx = frame_indices(capture.n_frames, capture.fps, start, count, span_s)
    try:
        cams = cameras if cameras is not None else capture.cameras(device=device, reduce=reduce)
        step = idx[1] - idx[0] if len(idx) > 1 else 1
        sils, got, scale = [], [], None
        sizes = cams.size.round().long().tolist()
        mixed = len({tuple(z) for z in sizes}) > 1
        kw = {"reduce": reduce} if reduce != 1 else {}
        for batch in capture.frames(start=idx[0], stop=idx[-1] + 1, step=step, device=device, masks=True, **kw):
            obs = observe(batch.images, batch.masks, sizes=sizes) if mixed else observe(batch.images, batch.masks)
            sil = obs.silhouette
            present = getattr(batch, "present", None)
            if present is not None and not bool(present.all()):
                sil = sil * present.to(device=sil.device, dtype=sil.dtype)[:, None, None, None]
            sils.append(sil)
            got.append(batch.index)
            scale = obs.scale
        result = check_calibration(
            cams.scaled(scale), sils, frames=got, obstacles=capture.scene.obstacles or None, threshold=threshold
        )
        result = dataclasses.replace(result, seconds=time.perf_counter() - t0)
    except Exception as e:  # the check must never stop a run
        msg = f"calibration check: skipped ({type(e).__name__}: {' '.join(str(e).split())})"
        result = CalibrationCheck(
            judged=False, ok=True, scores={}, precision={}, recall={}, frames=tuple(idx), message=msg,
            threshold=threshold, seconds=time.perf_counter() - t0,
        )  # fmt: skip
    (log.info if result.ok and not result.poor else log.warning)("%s", result.message)
    return result
