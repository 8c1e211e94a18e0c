"""BVH motion files: parsing, forward kinematics, and the mapping onto the spec's joints.

BVH as its authors meant it: a ``HIERARCHY`` of joints, each with an
``OFFSET`` from its parent (the rest pose) and ``CHANNELS`` in the order the
file declares them; a joint's local transform is the translation
``OFFSET + position channels`` followed by the rotations composed in the
declared order, ``R = R_1 @ R_2 @ R_3`` for ``CHANNELS 3 Zrotation Xrotation
Yrotation`` (intrinsic rotations, degrees). ``End Site`` blocks become joints
named ``<parent>_End`` with no channels.

The BVH frame is Y up; :func:`bvh_to_world` turns it into the package's Z-up
world, ``world = (x, -z, y)`` (a proper rotation, right-handed both sides).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .motion import SPEC_JOINTS, Motion
from .retarget import Proportions, retarget

__all__ = ["BvhJoint", "Bvh", "parse_bvh", "read_bvh", "bvh_to_world", "map_joints", "bvh_motion"]

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class BvhJoint:
    """One joint: ``parent`` index (-1 for a root), ``offset (3,)``, its channel names, first channel column."""

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    first_channel: int
    end_site: bool = False


@dataclass(frozen=True)
class Bvh:
    """A parsed file: joints in file (topological) order, ``motion (F, C)`` channel values, frame time in s."""

    joints: tuple[BvhJoint, ...]
    motion: np.ndarray
    frame_time: float

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(f"no joint {name!r} in the BVH; joints: {self.names}")

    def positions(self, units: float = 1.0) -> np.ndarray:
        """Global joint positions ``(F, J, 3)`` in the BVH's own frame, times ``units``."""
        return forward_kinematics(self) * units


def _rot(axis: str, deg: np.ndarray) -> np.ndarray:
    """Rotations ``(F, 3, 3)`` about one axis by ``deg`` degrees (right-handed)."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    R[..., k, k] = c
    return R


def parse_bvh(text: str, source: str = "<bvh>") -> Bvh:
    """Parse BVH text (see the module docstring); errors name the line."""
    lines = text.splitlines()
    toks: list[tuple[str, int]] = []
    motion_line = None
    for n, line in enumerate(lines, 1):
        parts = line.split()
        if parts and parts[0].upper() == "MOTION":
            motion_line = n
            break
        toks.extend((p, n) for p in re.findall(r"[{}]|[^\s{}]+", line))
    if motion_line is None:
        raise ValueError(f"{source}: no MOTION section")
    pos = 0

    def fail(msg: str, at: int | None = None):
        ln = toks[min(pos if at is None else at, len(toks) - 1)][1] if toks else 1
        return ValueError(f"{source}, line {ln}: {msg}")

    def take(expect: str | None = None) -> str:
        nonlocal pos
        if pos >= len(toks):
            raise fail(f"unexpected end of the hierarchy (expected {expect or 'more'})")
        t = toks[pos][0]
        if expect is not None and t.upper() != expect.upper():
            raise fail(f"expected {expect!r}, got {t!r}")
        pos += 1
        return t

    def number() -> float:
        t = take()
        try:
            return float(t)
        except ValueError:
            raise fail(f"expected a number, got {t!r}", pos - 1) from None

    if take().upper() != "HIERARCHY":
        raise fail("the file must start with HIERARCHY", 0)
    joints: list[BvhJoint] = []
    n_channels = 0

    def joint(parent: int, kind: str) -> None:
        nonlocal n_channels
        if kind == "END":
            take("Site")
            name = f"{joints[parent].name}_End"
        else:
            name = take()
        take("{")
        take("OFFSET")
        offset = (number(), number(), number())
        channels: tuple[str, ...] = ()
        if kind != "END" and pos < len(toks) and toks[pos][0].upper() == "CHANNELS":
            take("CHANNELS")
            k = number()
            if k != int(k) or k < 0:
                raise fail(f"bad channel count {k}")
            chans = [take() for _ in range(int(k))]
            for c in chans:
                if c.lower() not in ("xposition", "yposition", "zposition", "xrotation", "yrotation", "zrotation"):
                    raise fail(f"unknown channel {c!r}")
            channels = tuple(c.lower() for c in chans)
        me = len(joints)
        joints.append(BvhJoint(name, parent, offset, channels, n_channels, kind == "END"))
        n_channels += len(channels)
        while True:
            t = take().upper()
            if t == "}":
                return
            if t in ("JOINT", "END"):
                if kind == "END":
                    raise fail("an End Site cannot have children", pos - 1)
                joint(me, t)
            else:
                raise fail(f"expected JOINT, End Site or '}}', got {toks[pos - 1][0]!r}", pos - 1)

    while pos < len(toks):
        t = take().upper()
        if t != "ROOT":
            raise fail(f"expected ROOT, got {toks[pos - 1][0]!r}", pos - 1)
        joint(-1, "ROOT")
    if not joints:
        raise ValueError(f"{source}: no joints in the hierarchy")

    # MOTION
    rest = lines[motion_line:]
    frames = frame_time = None
    k = 0
    while k < len(rest) and (frames is None or frame_time is None):
        line = rest[k].strip()
        k += 1
        if not line:
            continue
        low = line.lower()
        if low.startswith("frames:"):
            frames = int(line.split(":", 1)[1])
        elif low.startswith("frame time:"):
            frame_time = float(line.split(":", 1)[1])
        else:
            raise ValueError(f"{source}, line {motion_line + k}: expected 'Frames:' and 'Frame Time:', got {line[:40]!r}")
    if frames is None or frame_time is None or frame_time <= 0:
        raise ValueError(f"{source}: MOTION needs 'Frames: N' and a positive 'Frame Time: dt'")
    values = np.array(" ".join(rest[k:]).split(), dtype=np.float64)
    if n_channels == 0:
        values = values[:0]
    if values.size < frames * n_channels:
        raise ValueError(
            f"{source}: MOTION has {values.size} values, {frames} frames x {n_channels} channels = {frames * n_channels} expected"
        )
    motion = values[: frames * n_channels].reshape(frames, n_channels)
    return Bvh(tuple(joints), motion, frame_time)


def read_bvh(path: str | os.PathLike) -> Bvh:
    """Read and parse a BVH file."""
    path = Path(path)
    return parse_bvh(path.read_text(encoding="utf-8", errors="replace"), str(path))


def forward_kinematics(bvh: Bvh) -> np.ndarray:
    """Global positions ``(F, J, 3)`` of every joint (and end site), BVH frame and units."""
    F = bvh.n_frames
    J = len(bvh.joints)
    pos = np.zeros((F, J, 3))
    rot = np.zeros((F, J, 3, 3))
    for i, jt in enumerate(bvh.joints):
        trans = np.broadcast_to(np.asarray(jt.offset, dtype=np.float64), (F, 3)).copy()
        R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        for c, name in enumerate(jt.channels):
            col = bvh.motion[:, jt.first_channel + c]
            axis = name[0]
            if name.endswith("position"):
                trans[:, _AXES[axis]] += col
            else:
                R = R @ _rot(axis, col)
        if jt.parent < 0:
            pos[:, i] = trans
            rot[:, i] = R
        else:
            Rp = rot[:, jt.parent]
            pos[:, i] = pos[:, jt.parent] + np.einsum("fij,fj->fi", Rp, trans)
            rot[:, i] = Rp @ R
    return pos


_BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def bvh_to_world(p: np.ndarray) -> np.ndarray:
    """BVH (Y up) points ``(..., 3)`` to the Z-up world: ``(x, -z, y)``."""
    return p @ _BVH_TO_WORLD.T


# Candidate BVH joint names for each joint we need, most specific first; names are
# compared lower-case without separators. CMU "LeftShoulder" is the shoulder joint in
# some conversions and the clavicle in others (where "LeftArm" is the shoulder), hence
# the order.
_SIDES = {"L": ("left", "l"), "R": ("right", "r")}
_CANDIDATES = {
    "Hip": ("hip", "upleg", "upperleg", "thigh", "femur"),
    "Knee": ("knee", "leg", "lowerleg", "shin", "tibia", "calf"),
    "Ankle": ("ankle", "foot"),
    "Toe": ("toe", "toebase", "toes", "ball"),
    "Shoulder": ("arm", "upperarm", "humerus", "shoulder"),
    "Elbow": ("elbow", "forearm", "lowerarm", "radius"),
    "Wrist": ("wrist", "hand"),
}


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _find(names: Sequence[str], side: str, part: str) -> int | None:
    normed = [_norm(n) for n in names]
    for stem in _CANDIDATES[part]:
        for pre in _SIDES[side]:
            for cand in (pre + stem, stem + pre):
                if cand in normed:
                    return normed.index(cand)
    return None


def map_joints(bvh: Bvh, positions: np.ndarray, head_length: float) -> tuple[list[str], np.ndarray]:
    """The spec's joints (plus ``LToe``, ``RToe`` when the file has them) from BVH joint positions.

    Args:
        positions: ``(F, J_bvh, 3)`` world positions (metres, Z up).
        head_length: distance from the BVH's head joint to the top of the head when
            its end site is closer than that (the head joint is usually the skull base).

    Returns:
        ``(names, joints (F, J, 3))``: ``Pelvis`` is the midpoint of the hips,
        ``Neck`` the midpoint of the shoulders, ``Head`` the top of the head.
    """
    names = bvh.names
    out: dict[str, np.ndarray] = {}
    missing = []
    for side in "LR":
        for part in ("Hip", "Knee", "Ankle", "Shoulder", "Elbow", "Wrist"):
            i = _find(names, side, part)
            if i is None:
                missing.append(side + part)
            else:
                out[side + part] = positions[:, i]
        i = _find(names, side, "Toe")
        if i is not None:
            # the toe tip when the toe joint has an end site below it, else the toe joint
            kids = [k for k, j in enumerate(bvh.joints) if j.parent == i]
            out[side + "Toe"] = positions[:, kids[0]] if kids else positions[:, i]
    normed = [_norm(n) for n in names]
    head = next((normed.index(c) for c in ("head", "headtop", "head1") if c in normed), None)
    if head is None:
        missing.append("Head")
    if missing:
        raise ValueError(f"BVH has no joint for {missing}; its joints: {names}")
    out["Pelvis"] = 0.5 * (out["LHip"] + out["RHip"])
    out["Neck"] = 0.5 * (out["LShoulder"] + out["RShoulder"])
    kids = [k for k, j in enumerate(bvh.joints) if j.parent == head]
    base = positions[:, head]
    if kids:
        tip = positions[:, kids[0]]
        d = tip - base
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        direction = d / np.maximum(length, 1e-9)
        out["Head"] = base + direction * np.maximum(length, head_length)
    else:
        parent = bvh.joints[head].parent
        d = base - positions[:, parent]
        out["Head"] = base + d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9) * head_length
    order = list(SPEC_JOINTS) + [n for n in ("LToe", "RToe") if n in out]
    return order, np.stack([out[n] for n in order], 1)


def _resample(x: np.ndarray, src_dt: float, fps: float, start: float, n: int) -> np.ndarray:
    t = start + np.arange(n) / fps
    f = np.clip(t / src_dt, 0.0, x.shape[0] - 1.0)
    i0 = np.floor(f).astype(int)
    i1 = np.minimum(i0 + 1, x.shape[0] - 1)
    w = (f - i0)[:, None, None]
    return x[i0] * (1.0 - w) + x[i1] * w


def bvh_motion(
    path: str | os.PathLike,
    units: float,
    fps: float,
    frames: int | None = None,
    start: float = 0.0,
    yaw_deg: float | None = None,
    centre: bool = True,
    position: Sequence[float] | None = None,
    room_size: Sequence[float] = (7.0, 6.0, 2.6),
    head_length: float = 0.16,
    foot_clearance: float = 0.03,
    proportions: Proportions | None = None,
    height: float | None = None,
) -> Motion:
    """A BVH file as a :class:`Motion` in the room.

    Scaled by ``units`` (metres per BVH unit), Z up, resampled to ``fps`` from
    ``start`` seconds, retargeted to ``proportions`` (each bone's length times
    its factor, :func:`~mocap_torch.synth.retarget.retarget`; None or all 1.0:
    the file's skeleton), turned about +z by ``yaw_deg`` (None: the ground
    track's main direction along +x, walking towards +x), centred on
    ``position`` (None: the room's centre) when ``centre``, and moved vertically
    so that the lower foot (toe tip, else ankle) is ``foot_clearance`` above the
    floor in the median frame (the stance foot on the floor). With ``height``,
    the figure is then scaled uniformly about its ground track's middle (on the
    floor, at the foot clearance) so that :attr:`Motion.height`, the 90th
    percentile of the head top's height, is ``height``.
    """
    bvh = read_bvh(path)
    duration = (bvh.n_frames - 1) * bvh.frame_time
    if not 0.0 <= start < duration:
        raise ValueError(f"motion.start={start} s is outside the BVH's {duration:.2f} s")
    available = int(math.floor((duration - start) * fps + 1e-9)) + 1
    if frames is None:
        frames = available
    elif frames > available:
        warnings.warn(
            f"{path}: {frames} frames asked for but the BVH has {available} at {fps} fps from {start} s; "
            f"the last pose is held for the rest",
            stacklevel=2,
        )
    world = bvh_to_world(forward_kinematics(bvh) * units)
    names, joints = map_joints(bvh, world, head_length)
    joints = _resample(joints, bvh.frame_time, fps, start, frames)
    if proportions is not None and not proportions.identity:
        joints = retarget(names, joints, proportions)

    ip = names.index("Pelvis")
    track = joints[:, ip, :2]
    if yaw_deg is None:
        c = track - track.mean(0)
        if np.abs(c).max() > 1e-6:
            _, _, vt = np.linalg.svd(c, full_matrices=False)
            axis = vt[0]
            if np.dot(track[-1] - track[0], axis) < 0:
                axis = -axis
            yaw = -math.atan2(axis[1], axis[0])
        else:
            yaw = 0.0
    else:
        yaw = math.radians(yaw_deg)
    cy, sy = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    joints = joints @ Rz.T
    if centre:
        track = joints[:, ip, :2]
        mid = 0.5 * (track.min(0) + track.max(0))
        target = np.asarray(position if position is not None else (room_size[0] / 2, room_size[1] / 2), dtype=np.float64)
        joints[..., :2] += target[:2] - mid
    feet = [names.index(n) for n in ("LToe", "RToe") if n in names] or [names.index("LAnkle"), names.index("RAnkle")]
    clearance = foot_clearance if "LToe" in names else 2.0 * foot_clearance + 0.02
    low = joints[:, feet, 2].min(1)  # the lower foot of each frame: mostly the stance foot
    joints[..., 2] += clearance - np.median(low)
    head = joints[:, names.index("Head"), 2]
    subject = float(np.percentile(head, 90))
    if height is not None:
        if not height > clearance:
            raise ValueError(f"motion.height must be a height in metres, got {height}")
        k = (float(height) - clearance) / (subject - clearance)
        track = joints[:, ip, :2]
        about = np.array([*(0.5 * (track.min(0) + track.max(0))), clearance])
        joints = about + (joints - about) * k
        subject = float(np.percentile(joints[:, names.index("Head"), 2], 90))
    height = subject
    lo, hi = joints[:, ip, :2].min(0), joints[:, ip, :2].max(0)
    if (lo < 0.3).any() or hi[0] > room_size[0] - 0.3 or hi[1] > room_size[1] - 0.3:
        warnings.warn(
            f"{path}: the walk's ground track {lo.round(2).tolist()} .. {hi.round(2).tolist()} leaves the "
            f"{room_size[0]} x {room_size[1]} m room; set motion.yaw/motion.position",
            stacklevel=2,
        )
    if not 1.0 < height < 2.4:
        warnings.warn(f"{path}: the subject is {height:.2f} m tall with motion.units={units}; is that the file's unit?", stacklevel=2)
    return Motion(tuple(names), joints, float(fps), height)
