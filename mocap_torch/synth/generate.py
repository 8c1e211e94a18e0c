"""Synthetic captures: build a scene from a :class:`SynthConfig`, render it, write a capture folder.

Rendering is ray casting through every pixel along the ray that
:meth:`mocap_torch.cameras.Cameras.rays` gives for it (which undoes the lens
distortion), so the written ``calibration.toml`` is exactly the camera that
made the images. The empty room (colour, depth, obstacle depth, surface id)
is cast once per camera; each frame casts only the subject's primitives
(:mod:`.body`), inside its projected bounding box, and composes them with the
static depth, then adds the floor shadow, vignette, a per-frame brightness
flicker and sensor noise (luminance noise shared by the three channels, plus
optional per-channel chroma noise).

Visibility: ``visible`` counts the subject's pixels in front of every
obstacle, ``full`` its pixels drawn without obstacles; ``scene.toml``'s
occlusion intervals are the maximal runs of at least ``occlusion.min_frames``
frames where at least ``occlusion.min_cameras`` cameras have
``visible / full < occlusion.max_fraction`` (a camera that does not see the
subject at all counts as not seeing it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ..cameras import Cameras, rodrigues, rotation_to_rodrigues
from ..capture import CameraCalibration, CaptureWriter, Obstacle, Occlusion, Scene, Trc
from .body import Primitives, body_primitives
from .bvh import bvh_motion
from .config import BodyConfig, SynthConfig, config_dict, to_config
from .motion import SPEC_JOINTS, Motion, walk_motion
from .presets import Preset, get_preset
from .retarget import Proportions
from .raycast import INF, hash2, round_cone_normals, round_cones_t, spheres_t, value_noise
from .room import FLOOR, STYLES, StaticView, render_static

__all__ = [
    "GENERATOR_VERSION",
    "FrameRender",
    "SynthScene",
    "build_scene",
    "make_rig",
    "occlusion_intervals",
    "generate",
    "generate_with_summary",
    "write_scene_folder",
    "config_hash",
]


def _source_digest() -> str:
    """A digest of the modules that decide what a scene looks like: any change to them is a new generator."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in ("config", "presets", "motion", "bvh", "retarget", "body", "raycast", "room", "generate"):
        h.update((here / f"{name}.py").read_bytes())
    return h.hexdigest()[:10]


GENERATOR_VERSION = f"1+{_source_digest()}"  # bump the number on purpose; the digest follows the code
REF_SIZE = (640, 480)  # the rig's intrinsics ranges are for this image size


# ----------------------------------------------------------------------------- cameras
def _look_at(C: np.ndarray, T: np.ndarray, roll: float) -> np.ndarray:
    """World -> camera rotation (OpenCV axes) of a camera at ``C`` looking at ``T``."""
    f = T - C
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r = r / np.linalg.norm(r)
    d = np.cross(f, r)
    R = np.stack([r, d, f])
    c, s = math.cos(roll), math.sin(roll)
    Rr = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rr @ R


def make_rig(cfg: SynthConfig) -> list[CameraCalibration]:
    """Four cameras in the room's upper corners (``cam1`` at (0, 0), then counter-clockwise), drawn from ``rig.seed``."""
    rig = cfg.rig
    rng = np.random.default_rng(rig.seed)
    X, Y, _ = cfg.room.size
    ins = rig.inset
    corners = [(ins, ins), (X - ins, ins), (X - ins, Y - ins), (ins, Y - ins)]
    sx, sy = cfg.width / REF_SIZE[0], cfg.height / REF_SIZE[1]
    # another aspect (a portrait 1088x1920, a 16:9): square pixels, the short side as the
    # reference's 480 px, the principal point's offset kept about the image's centre
    other_aspect = cfg.width * REF_SIZE[1] != cfg.height * REF_SIZE[0]
    s_short = min(cfg.width, cfg.height) / min(REF_SIZE)
    out = []
    for k, (cx, cy) in enumerate(corners):
        j = rig.jitter
        C = np.array([cx, cy, rig.height]) + rng.uniform(-j, j, 3)
        T = np.asarray(rig.target, dtype=np.float64) + rng.uniform(-4 * j, 4 * j, 3) * np.array([1.0, 1.0, 0.5])
        fx = rng.uniform(*rig.fx)
        fy = fx * (1.0 + rng.uniform(-0.004, 0.004))
        ppx = (REF_SIZE[0] - 1) / 2 + rng.uniform(-rig.principal_offset, rig.principal_offset)
        ppy = (REF_SIZE[1] - 1) / 2 + rng.uniform(-rig.principal_offset, rig.principal_offset)
        k1 = rng.uniform(*rig.k1)
        k2 = rng.uniform(*rig.k2)
        roll = math.radians(rng.uniform(-1.0, 1.0))
        R = _look_at(C, T, roll)
        rvec = rotation_to_rodrigues(torch.tensor(R, dtype=torch.float64)).numpy()
        # the rotation the file will say, so that the translation matches it exactly
        Rw = rodrigues(torch.tensor(rvec, dtype=torch.float64)).numpy()
        t = -Rw @ C
        if other_aspect:
            K = [
                [round(fx * s_short, 4), 0.0, round((ppx + 0.5 - REF_SIZE[0] / 2) * s_short + cfg.width / 2 - 0.5, 4)],
                [0.0, round(fy * s_short, 4), round((ppy + 0.5 - REF_SIZE[1] / 2) * s_short + cfg.height / 2 - 0.5, 4)],
                [0.0, 0.0, 1.0],
            ]
        else:
            K = [
                [round(fx * sx, 4), 0.0, round((ppx + 0.5) * sx - 0.5, 4)],
                [0.0, round(fy * sy, 4), round((ppy + 0.5) * sy - 0.5, 4)],
                [0.0, 0.0, 1.0],
            ]
        out.append(
            CameraCalibration(
                name=f"cam{k + 1}",
                size=(float(cfg.width), float(cfg.height)),
                matrix=K,
                distortions=[round(k1, 5), round(k2, 5), 0.0, 0.0],
                rotation=[float(x) for x in rvec],
                translation=[float(x) for x in t],
                fisheye=False,
            )
        )
    return out


# ----------------------------------------------------------------------------- occlusion
def occlusion_intervals(fraction: np.ndarray, min_frames: int = 5, min_cameras: int = 2, max_fraction: float = 0.35) -> list[tuple[int, int]]:
    """Maximal runs ``[start, end)`` of at least ``min_frames`` frames where at least ``min_cameras``
    cameras have ``fraction (F, V) < max_fraction``."""
    hidden = (np.asarray(fraction) < max_fraction).sum(1) >= min_cameras
    out, start = [], None
    for i, h in enumerate(list(hidden) + [False]):
        if h and start is None:
            start = i
        elif not h and start is not None:
            if i - start >= min_frames:
                out.append((start, i))
            start = None
    return out


# ----------------------------------------------------------------------------- scene
def body_proportions(body) -> Proportions:
    """The bone length factors of ``body`` (:class:`~mocap_torch.synth.config.BodyConfig`) for a BVH subject."""
    return Proportions(
        thigh=body.leg_scale * body.thigh_scale,
        shin=body.leg_scale * body.shin_scale,
        torso=body.torso_scale,
        upper_arm=body.arm_scale * body.upper_arm_scale,
        forearm=body.arm_scale * body.forearm_scale,
        hip_width=body.hip_scale,
        shoulder_width=body.shoulder_scale,
    )


@dataclass(frozen=True)
class FrameRender:
    """One rendered frame: ``images (V, H, W, 3)`` float 0-255 (vignetted) before flicker and noise,
    ``masks (V, H, W)`` bool (visible subject), ``visible (V,)`` and ``full (V,)`` pixel counts."""

    images: torch.Tensor
    masks: torch.Tensor
    visible: np.ndarray
    full: np.ndarray


def _t(x, dtype=torch.float32) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=dtype)


class SynthScene:
    """A resolved scene: config, preset, obstacles, cameras, motion, and the renderer.

    Attributes:
        cfg: the config with the preset's values filled in (``frames`` set).
        preset: the :class:`~mocap_torch.synth.presets.Preset`.
        obstacles: the drawn boxes (``ObstacleConfig``).
        calibrations: the cameras as written to ``calibration.toml``.
        cameras: the same as :class:`~mocap_torch.cameras.Cameras` (float64).
        motion: the subject's joints, :class:`~mocap_torch.synth.motion.Motion`.
    """

    def __init__(self, cfg: SynthConfig) -> None:
        preset = get_preset(cfg.preset)
        self.preset: Preset = preset
        obstacles = list(cfg.obstacles) if cfg.obstacles is not None else [replace(o) for o in preset.obstacles]
        self.obstacles = obstacles
        for k, o in enumerate(obstacles):
            if o.style not in STYLES:
                raise ValueError(f"obstacle {k + 1}: unknown style {o.style!r}; known: {', '.join(STYLES)}")
            if len(o.center) != 3 or len(o.size) != 3 or min(o.size) <= 0:
                raise ValueError(f"obstacle {k + 1}: needs center [x, y, z] and a positive size [sx, sy, sz], got {o}")
        if cfg.width <= 0 or cfg.height <= 0:
            raise ValueError(f"width and height must be positive, got {cfg.width}x{cfg.height}")
        if cfg.fps <= 0:
            raise ValueError(f"fps must be positive, got {cfg.fps}")
        rng = np.random.default_rng([int(cfg.seed), 1])
        if cfg.motion.bvh:
            m = cfg.motion
            motion = bvh_motion(
                m.bvh,
                units=m.units,
                fps=cfg.fps,
                frames=cfg.frames,
                start=m.start,
                yaw_deg=m.yaw,
                centre=m.centre,
                position=m.position,
                room_size=cfg.room.size,
                head_length=m.head_length,
                proportions=body_proportions(cfg.body),
                height=m.height,
            )
        else:
            frames = cfg.frames if cfg.frames is not None else int(round(preset.frames * cfg.fps / 30.0))
            path = cfg.walk.path if cfg.walk.path is not None else [list(p) for p in preset.path]
            stops = cfg.walk.stops if cfg.walk.stops is not None else [list(s) for s in preset.stops]
            motion = walk_motion(cfg.walk, cfg.body, path, stops, cfg.fps, frames, rng)
        if motion.n_frames < 1:
            raise ValueError("the scene needs at least one frame")
        self.motion: Motion = motion
        self.cfg = replace(cfg, frames=motion.n_frames, obstacles=obstacles)
        self.bystander: tuple[Motion, BodyConfig] | None = _bystander(self.cfg)
        self.calibrations = make_rig(self.cfg)
        self.cameras = Cameras.from_calibration(self.calibrations, dtype=torch.float64)
        self._cams32 = self.cameras.to(dtype=torch.float32)
        self._static: list[StaticView] | None = None
        self._static_stack: torch.Tensor | None = None
        self._dirs: torch.Tensor | None = None
        self._vig: torch.Tensor | None = None

    # ------------------------------------------------------------------ static part
    @property
    def n_frames(self) -> int:
        return self.motion.n_frames

    @property
    def size(self) -> tuple[int, int]:
        return self.cfg.width, self.cfg.height

    def rays(self) -> torch.Tensor:
        """Unit ray directions of every pixel ``(V, H, W, 3)`` float32 (world frame)."""
        if self._dirs is None:
            W, H = self.size
            v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing="ij")
            uv = torch.stack([u, v], -1).reshape(-1, 1, 2).expand(-1, len(self.cameras), 2)
            _, d = self.cameras.rays(uv)
            self._dirs = d.permute(1, 0, 2).reshape(len(self.cameras), H, W, 3).to(torch.float32).contiguous()
        return self._dirs

    def static(self) -> list[StaticView]:
        """The empty room per camera, vignetting applied (computed once)."""
        if self._static is None:
            W, H = self.size
            dirs = self.rays()
            origins = self._cams32.centres
            vig = self.vignette()
            views = []
            for v in range(len(self.cameras)):
                col, depth, odepth, sid = render_static(origins[v], dirs[v].reshape(-1, 3), self.cfg.room.size, self.obstacles, self.cfg.render)
                col = col.reshape(H, W, 3) * vig[v]
                views.append(StaticView(col, depth.reshape(H, W), odepth.reshape(H, W), sid.reshape(H, W)))
            self._static = views
            self._static_stack = torch.stack([s.colour for s in views])
        return self._static

    def vignette(self) -> torch.Tensor:
        """``(V, H, W, 1)`` multiplicative vignette about each principal point."""
        if self._vig is not None:
            return self._vig
        W, H = self.size
        K = self._cams32.K
        v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
        out = []
        for k in range(len(self.cameras)):
            cx, cy = K[k, 0, 2], K[k, 1, 2]
            r2 = ((u - cx) ** 2 + (v - cy) ** 2) / (cx**2 + cy**2)
            out.append(1.0 - self.cfg.render.vignette * r2)
        self._vig = torch.stack(out)[..., None]
        return self._vig

    # ------------------------------------------------------------------ subject
    def primitives(self, i: int) -> Primitives:
        return body_primitives(self.motion, i, self.cfg.body)

    def _bbox(self, pts: torch.Tensor, radii: torch.Tensor, margin: float) -> list[tuple[int, int, int, int] | None]:
        """Per camera ``(u0, u1, v0, v1)`` inclusive pixel box around spheres ``pts (P, 3)``, ``radii (P,)``."""
        W, H = self.size
        uv, depth = self._cams32.project(pts)  # (P, V, 2), (P, V)
        fx = self._cams32.K[:, 0, 0]
        out = []
        for v in range(len(self.cameras)):
            if (depth[:, v] < 0.05).any():
                out.append((0, W - 1, 0, H - 1))
                continue
            r = fx[v] * radii / depth[:, v] + margin
            u0 = int(math.floor(float((uv[:, v, 0] - r).min())))
            u1 = int(math.ceil(float((uv[:, v, 0] + r).max())))
            v0 = int(math.floor(float((uv[:, v, 1] - r).min())))
            v1 = int(math.ceil(float((uv[:, v, 1] + r).max())))
            u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, W - 1), min(v1, H - 1)
            out.append((u0, u1, v0, v1) if u0 <= u1 and v0 <= v1 else None)
        return out

    def _cast_subject(self, v: int, box, prims: dict[str, torch.Tensor]):
        """Subject hits inside ``box`` of camera ``v``: flat pixel indices into the box, t, and colour."""
        u0, u1, v0, v1 = box
        d = self.rays()[v, v0 : v1 + 1, u0 : u1 + 1].reshape(-1, 3)
        o = self._cams32.centres[v]
        tc = round_cones_t(o, d, prims["a"], prims["b"], prims["ra"], prims["rb"])
        ts = spheres_t(o, d, prims["c"], prims["r"])
        tcm, ic = tc.min(-1)
        tsm, is_ = ts.min(-1)
        sphere = tsm < tcm
        t = torch.minimum(tcm, tsm)
        hit = t < INF
        return d, t, hit, sphere, ic, is_

    def _shade_subject(self, o, d, t, sphere, ic, is_, prims, body: BodyConfig | None = None) -> torch.Tensor:
        """Colours ``(N, 3)`` of subject hits (all rays given hit), drawn as ``body`` (default the subject's)."""
        body = self.cfg.body if body is None else body
        p = o + t[:, None] * d
        n = torch.empty_like(p)
        col = torch.empty_like(p)
        cm = ~sphere
        if cm.any():
            k = ic[cm]
            a, b, ra, rb = prims["a"][k], prims["b"][k], prims["ra"][k], prims["rb"][k]
            pc = p[cm]
            n[cm] = round_cone_normals(pc, a, b, ra, rb)
            axis = b - a
            length = axis.norm(dim=-1, keepdim=True).clamp_min(1e-9)
            axis = axis / length
            u = ((pc - a) * axis).sum(-1)
            q = pc - a - u[:, None] * axis
            ref = prims["ref"][k]
            theta = torch.atan2((q * torch.cross(axis, ref, dim=-1)).sum(-1), (q * ref).sum(-1))
            rad = ra + (rb - ra) * (u / length[:, 0]).clamp(0, 1)
            arc = theta * rad
            mat = prims["mat"][k]
            torso = prims["torso"][k]
            c = torch.empty_like(pc)
            # skin
            c[:] = _rgb(body.skin)
            # shirt: stripes along the spine on the torso, plain sleeves with a fine weave
            weave = 0.94 + 0.08 * hash2(torch.floor(u / 0.008), torch.floor(arc / 0.008), 201)
            w_spine = ((pc - prims["pelvis"]) * prims["spine"]).sum(-1)
            if body.stripe_period > 0:
                stripe = ((w_spine / body.stripe_period) - torch.floor(w_spine / body.stripe_period)) < 0.5
            else:
                stripe = torch.zeros_like(w_spine, dtype=torch.bool)
            shirt = torch.where((stripe & torso)[:, None], _rgb(body.shirt_stripes), _rgb(body.shirt)) * weave[:, None]
            # trousers: denim-like cells, folds and side seams
            cells = 0.88 + 0.2 * hash2(torch.floor(u / 0.012), torch.floor(arc / 0.012), 202)
            folds = 0.9 + 0.18 * value_noise(u / 0.05, arc / 0.09, 203, 2)
            seam = torch.sin(theta).abs() < 0.08
            trousers = _rgb(body.trousers) * (cells * folds * torch.where(seam, 0.7, 1.0))[:, None]
            c = torch.where((mat == 1)[:, None], shirt, c)
            c = torch.where((mat == 2)[:, None], trousers, c)
            c = torch.where((mat == 3)[:, None], _rgb(body.shoes).expand_as(c), c)
            col[cm] = c
        sm = sphere
        if sm.any():
            k = is_[sm]
            cen = prims["c"][k]
            ps = p[sm]
            ns = (ps - cen) / (ps - cen).norm(dim=-1, keepdim=True).clamp_min(1e-9)
            n[sm] = ns
            up = prims["up"][k]
            fwd = prims["fwd"][k]
            is_head = prims["smat"][k] == 4
            hair = ((ns * up).sum(-1) > 0.3) | ((ns * fwd).sum(-1) < -0.1)
            c = _rgb(body.skin).expand(ps.shape[0], 3).clone()
            c = torch.where((is_head & hair)[:, None], _rgb(body.hair), c)
            col[sm] = c
        L = torch.tensor(self.cfg.render.light, dtype=torch.float32)
        L = L / L.norm()
        shade = self.cfg.render.ambient + self.cfg.render.diffuse * (n @ L).clamp_min(0)
        return col * shade[:, None]

    def _prims_tensors(self, pr: Primitives) -> dict[str, torch.Tensor]:
        return {
            "a": _t(pr.a),
            "b": _t(pr.b),
            "ra": _t(pr.ra),
            "rb": _t(pr.rb),
            "ref": _t(pr.cone_ref),
            "mat": _t(pr.cone_material, torch.long),
            "torso": _t(pr.cone_torso, torch.bool),
            "c": _t(pr.centres),
            "r": _t(pr.radii),
            "smat": _t(pr.sphere_material, torch.long),
            "up": _t(pr.sphere_up),
            "fwd": _t(pr.sphere_fwd),
            "pelvis": _t(pr.pelvis),
            "spine": _t(pr.spine),
        }

    def _shadow(self, v: int, box, i: int, static: StaticView) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Floor darkening factor inside ``box`` of camera ``v`` (``(h, w)``) and the floor mask."""
        strength = self.cfg.render.shadow
        if strength <= 0:
            return None
        u0, u1, v0, v1 = box
        sid = static.surface[v0 : v1 + 1, u0 : u1 + 1]
        floor = sid == FLOOR
        if not floor.any():
            return None
        d = self.rays()[v, v0 : v1 + 1, u0 : u1 + 1][floor]
        t = static.depth[v0 : v1 + 1, u0 : u1 + 1][floor]
        o = self._cams32.centres[v]
        xy = (o + t[:, None] * d)[:, :2]
        J = {n: k for k, n in enumerate(self.motion.names)}
        P = _t(self.motion.joints[i])
        segs, weights, sigmas = [], [], []

        def seg(a, b, w, s):
            segs.append((P[J[a]], P[J[b]]))
            weights.append(w)
            sigmas.append(s)

        # contact shadows under the feet and legs, and a broad soft blob under the body
        for side in "LR":
            foot_a = side + ("Heel" if side + "Heel" in J else "Ankle")
            foot_b = side + "Toe" if side + "Toe" in J else side + "Ankle"
            seg(foot_a, foot_b, 0.6, 0.06)
            seg(side + "Knee", side + "Ankle", 0.3, 0.08)
        seg("Pelvis", "Neck", 0.55, 0.2)
        lit = torch.ones(xy.shape[0])
        for (a, b), w, s in zip(segs, weights, sigmas):
            a2, b2 = a[:2], b[:2]
            ab = b2 - a2
            h = ((xy - a2) @ ab / (ab @ ab).clamp_min(1e-9)).clamp(0, 1)
            dist2 = ((xy - a2 - h[:, None] * ab) ** 2).sum(-1)
            lift = math.exp(-max(float(min(a[2], b[2])) - 0.1, 0.0) / 2.0)  # feet in the air cast fainter
            lit = lit * (1 - w * lift * torch.exp(-0.5 * dist2 / (s * s)))
        factor = torch.ones(floor.shape)
        factor[floor] = 1 - strength * (1 - lit)
        return factor, floor

    def render(self, i: int, obstacles: bool = True) -> FrameRender:
        """Frame ``i``: the composed images, the true masks and the visibility counts.

        With ``obstacles=False`` the masks are the subject drawn with nothing in front
        (the denominator of the visible fraction); the images are then unchanged statics.
        """
        static = self.static()
        V = len(self.cameras)
        W, H = self.size
        pr = self.primitives(i)
        prims = self._prims_tensors(pr)
        pts, radii = pr.points()
        boxes = self._bbox(_t(pts), _t(radii), 3.0)
        ip = self.motion.names.index("Pelvis")
        pel = self.motion.joints[i, ip]
        ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([pel[0] + 0.65 * np.cos(ang), pel[1] + 0.65 * np.sin(ang), np.zeros(16)], 1)
        shadow_boxes = self._bbox(_t(ring), torch.zeros(16), 2.0)
        images = self._static_stack.clone()
        masks = torch.zeros(V, H, W, dtype=torch.bool)
        visible = np.zeros(V, dtype=np.int64)
        full = np.zeros(V, dtype=np.int64)
        # the bystander, drawn first: the subject's pixels behind them are hidden as behind furniture
        front_depth = [s.depth for s in static]
        hide_depth = [s.obstacle_depth for s in static]
        if obstacles and self.bystander is not None:
            front_depth, hide_depth = self._draw_bystander(i, images, static)
        for v in range(V):
            sb = shadow_boxes[v]
            if obstacles and sb is not None:
                sh = self._shadow(v, sb, i, static[v])
                if sh is not None:
                    u0, u1, v0, v1 = sb
                    images[v, v0 : v1 + 1, u0 : u1 + 1] *= sh[0][..., None]
            box = boxes[v]
            if box is None:
                continue
            u0, u1, v0, v1 = box
            d, t, hit, sphere, ic, is_ = self._cast_subject(v, box, prims)
            bw = u1 - u0 + 1
            sdepth = front_depth[v][v0 : v1 + 1, u0 : u1 + 1].reshape(-1)
            odepth = hide_depth[v][v0 : v1 + 1, u0 : u1 + 1].reshape(-1)
            full[v] = int(hit.sum())
            visible[v] = int((t < odepth).sum())
            front = (t < sdepth) if obstacles else hit
            if front.any():
                idx = front.nonzero()[:, 0]
                colour = self._shade_subject(self._cams32.centres[v], d[idx], t[idx], sphere[idx], ic[idx], is_[idx], prims)
                rows, cols = v0 + idx // bw, u0 + idx % bw
                images[v, rows, cols] = colour * self.vignette()[v, rows, cols]
                masks[v, rows, cols] = True
        return FrameRender(images, masks, visible, full)

    def _draw_bystander(self, i: int, images: torch.Tensor, static: list[StaticView]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Draws the bystander into ``images`` (in place, where nothing static is in front);
        returns per camera the depth in front of the subject (room or bystander) and the depth of
        what hides it (furniture or bystander), ``(H, W)`` each."""
        motion, body = self.bystander
        pr = body_primitives(motion, i, body)
        prims = self._prims_tensors(pr)
        pts, radii = pr.points()
        front, hide = [], []
        for v, box in enumerate(self._bbox(_t(pts), _t(radii), 3.0)):
            sd, od = static[v].depth, static[v].obstacle_depth
            if box is not None:
                u0, u1, v0, v1 = box
                d, t, hit, sphere, ic, is_ = self._cast_subject(v, box, prims)
                shape = (v1 - v0 + 1, u1 - u0 + 1)
                t = torch.where(t < sd[v0 : v1 + 1, u0 : u1 + 1].reshape(-1), t, torch.full_like(t, INF))
                idx = (t < INF).nonzero()[:, 0]
                if len(idx):
                    colour = self._shade_subject(self._cams32.centres[v], d[idx], t[idx], sphere[idx], ic[idx], is_[idx], prims, body)
                    rows, cols = v0 + idx // shape[1], u0 + idx % shape[1]
                    images[v, rows, cols] = colour * self.vignette()[v, rows, cols]
                sd, od = sd.clone(), od.clone()
                sd[v0 : v1 + 1, u0 : u1 + 1] = torch.minimum(sd[v0 : v1 + 1, u0 : u1 + 1], t.reshape(shape))
                od[v0 : v1 + 1, u0 : u1 + 1] = torch.minimum(od[v0 : v1 + 1, u0 : u1 + 1], t.reshape(shape))
            front.append(sd)
            hide.append(od)
        return front, hide


def _bystander(cfg: SynthConfig) -> tuple[Motion, BodyConfig] | None:
    """The bystander's standing motion and drawn body (:class:`~mocap_torch.synth.config.BystanderConfig`), or None."""
    b = cfg.bystander
    if b.position is None:
        return None
    if len(b.position) != 2:
        raise ValueError(f"bystander.position must be [x, y] metres, got {list(b.position)}")
    if not (b.height > 0 and b.girth > 0):
        raise ValueError(f"bystander.height and girth must be positive, got {b.height} and {b.girth}")
    x, y = (float(c) for c in b.position)
    X, Y, _ = cfg.room.size
    yaw = math.radians(b.yaw) if b.yaw is not None else math.atan2(Y / 2 - y, X / 2 - x)
    body = replace(cfg.body, height=float(b.height), girth=float(b.girth), shirt=list(b.shirt), trousers=list(b.trousers), stripe_period=0.0,
                   leg_scale=1.0, arm_scale=1.0, shoulder_scale=1.0, hip_scale=1.0, head_scale=1.0, thigh_scale=1.0, shin_scale=1.0,
                   torso_scale=1.0, upper_arm_scale=1.0, forearm_scale=1.0)  # fmt: skip
    # the walker told to stop at its first waypoint for longer than the scene: it stands there, facing the second
    ahead = [x + 0.5 * math.cos(yaw), y + 0.5 * math.sin(yaw)]
    walk = replace(cfg.walk, start_moving=False, variation=0.0)
    duration = cfg.frames / cfg.fps
    motion = walk_motion(walk, body, [[x, y], ahead], [[0, duration + 1.0]], cfg.fps, cfg.frames, np.random.default_rng(0))
    return motion, body


def _rgb(c) -> torch.Tensor:
    return torch.tensor(c, dtype=torch.float32)


def build_scene(cfg: Any = None, **overrides) -> SynthScene:
    """A :class:`SynthScene` from a config (see :func:`~mocap_torch.synth.config.to_config`)."""
    return SynthScene(to_config(cfg, **overrides))


# ----------------------------------------------------------------------------- writing
def config_hash(cfg: SynthConfig) -> str:
    """SHA-256 (hex) of everything that decides the output: the config (less ``out``/``overwrite``),
    the generator version and, for a BVH, the file's bytes."""
    d = config_dict(cfg)
    d.pop("out", None)
    d.pop("overwrite", None)
    if cfg.bystander.position is None:
        d.pop("bystander")  # scenes without one hash as before the option existed
    h = hashlib.sha256()
    h.update(json.dumps({"version": GENERATOR_VERSION, "config": d}, sort_keys=True).encode())
    if cfg.motion.bvh:
        h.update(Path(cfg.motion.bvh).read_bytes())
    return h.hexdigest()


def _fresh_dir(parent: Path, name: str) -> Path:
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the finished folder is an ordinary one
    return tmp


def _install(tmp: Path, out: Path, overwrite: bool) -> Path:
    """Move the finished ``tmp`` folder to ``out`` atomically (an existing ``out`` is replaced only with ``overwrite``)."""
    if out.exists():
        if not overwrite:
            shutil.rmtree(tmp, ignore_errors=True)
            raise FileExistsError(f"{out} exists; pass overwrite=true to replace it")
        if any(out.iterdir()) and not (out / "calibration.toml").exists():
            shutil.rmtree(tmp, ignore_errors=True)
            raise FileExistsError(f"{out} exists and is not a capture folder; not replacing it")
        trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.replace(out, trash / out.name)
        os.replace(tmp, out)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, out)
    return out


def write_scene_folder(scene: SynthScene, root: Path, progress: Callable[[int], None] | None = None) -> dict:
    """Render every frame of ``scene`` and write the capture folder at ``root`` (which must exist).

    Returns a summary: ``fraction (F, V)`` visible fractions, the occlusion intervals, timings.
    Runs torch on one thread (restored after): the per-frame tensors are small, one thread
    renders about as fast, leaves the other cores to the PNG encoder threads, and does not
    collapse on a busy machine.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _write_scene_folder(scene, root, progress)
    finally:
        torch.set_num_threads(threads)


def _write_scene_folder(scene: SynthScene, root: Path, progress: Callable[[int], None] | None) -> dict:
    cfg = scene.cfg
    V = len(scene.cameras)
    W, H = scene.size
    gen = torch.Generator().manual_seed(int(cfg.seed) * 7919 + 17)
    noise, chroma, flicker = float(cfg.render.noise), float(cfg.render.chroma_noise), float(cfg.render.flicker)
    t0 = time.perf_counter()
    static = scene.static()
    t_static = time.perf_counter() - t0

    def finish(img: torch.Tensor, gain: torch.Tensor) -> np.ndarray:
        """Flicker, sensor noise (luminance: shared by the channels; chroma: per channel), 8 bits."""
        out = img * gain.view(-1, 1, 1, 1)
        if noise > 0:
            out += noise * torch.randn((V, H, W, 1), generator=gen)
        if chroma > 0:
            out += chroma * torch.randn((V, H, W, 3), generator=gen)
        out += 0.5
        return np.clip(out.numpy(), 0, 255).astype(np.uint8)

    fraction = np.zeros((scene.n_frames, V))
    writer = CaptureWriter(root, scene.calibrations, Scene(fps=cfg.fps))
    try:
        if cfg.background:
            writer.write_background(finish(torch.stack([s.colour for s in static]), torch.ones(V)))
        for i in range(scene.n_frames):
            fr = scene.render(i)
            gain = 1.0 + flicker * (2 * torch.rand(V, generator=gen) - 1)
            imgs = finish(fr.images, gain)
            masks = (fr.masks.numpy().astype(np.uint8) * 255) if cfg.masks else None
            writer.write_frame(i, imgs, masks)
            fraction[i] = np.where(fr.full > 0, fr.visible / np.maximum(fr.full, 1), 0.0)
            if progress is not None:
                progress(i)
        spec = scene.motion.spec
        writer.write_ground_truth(
            Trc(
                names=list(SPEC_JOINTS),
                xyz=spec.astype(np.float64),
                rate=float(cfg.fps),
                frame_numbers=np.arange(1, scene.n_frames + 1),
                times=np.arange(scene.n_frames) / float(cfg.fps),
                units="m",
            )
        )
        oc = cfg.occlusion
        intervals = occlusion_intervals(fraction, oc.min_frames, oc.min_cameras, oc.max_fraction)
        writer.scene = Scene(
            fps=float(cfg.fps),
            subject_height=round(float(scene.motion.height), 4),
            obstacles=[Obstacle(tuple(o.center), tuple(o.size), float(o.yaw)) for o in scene.obstacles],
            occlusions=[Occlusion(a, b) for a, b in intervals],
            extra={
                "synth": {
                    "generator": "mocap_torch.synth",
                    "version": GENERATOR_VERSION,
                    "preset": cfg.preset,
                    "seed": int(cfg.seed),
                    "motion": Path(cfg.motion.bvh).name if cfg.motion.bvh else "walk",
                    "config_hash": config_hash(cfg)[:16],
                    "obstacle_styles": [o.style for o in scene.obstacles],
                    "occlusion_rule": {
                        "min_frames": oc.min_frames,
                        "min_cameras": oc.min_cameras,
                        "max_fraction": oc.max_fraction,
                    },
                }
            },
        )
        writer.close()
    except BaseException:
        try:
            writer.close()
        except Exception:
            pass
        raise
    return {
        "fraction": fraction,
        "occlusions": intervals,
        "static_seconds": t_static,
        "seconds": time.perf_counter() - t0,
    }


def generate(cfg_or_params: Any = None, out_dir: str | os.PathLike | None = None, progress: bool | Callable[[int], None] = False, **overrides) -> Path:
    """Generate a synthetic capture folder; returns its path.

    Args:
        cfg_or_params: a :class:`SynthConfig`, a mapping or ``DictConfig`` of its fields
            (nested or dotted keys), or None for the defaults.
        out_dir: where to write (default: the config's ``out``). The folder is
            written beside it under a temporary name and renamed into place, so
            it appears complete or not at all; an existing one is replaced only
            with ``overwrite``.
        progress: True for a tqdm bar, or a callable taking the frame index.
        overrides: config fields on top (``frames=30``, ``body={"girth": 1.2}``, ...).
    """
    return generate_with_summary(cfg_or_params, out_dir, progress, **overrides)[0]


def generate_with_summary(cfg_or_params: Any = None, out_dir=None, progress: bool | Callable[[int], None] = False, **overrides) -> tuple[Path, dict]:
    """:func:`generate`, also returning the summary of :func:`write_scene_folder` (and ``"scene"``)."""
    cfg = to_config(cfg_or_params, **overrides)
    out = out_dir if out_dir is not None else cfg.out
    if out is None:
        raise ValueError("no output folder: pass out_dir or set out=DIR")
    out = Path(out).expanduser().absolute()
    if out.exists() and not cfg.overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite=true to replace it")
    scene = SynthScene(cfg)
    tmp = _fresh_dir(out.parent, out.name)
    bar = None
    try:
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=scene.n_frames, unit="frame", desc=f"mocap-synth {cfg.preset}", dynamic_ncols=True)
            cb = lambda i: bar.update(1)  # noqa: E731
        elif callable(progress):
            cb = progress
        else:
            cb = None
        summary = write_scene_folder(scene, tmp, cb)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    _install(tmp, out, cfg.overwrite)
    summary["scene"] = scene
    return out, summary
