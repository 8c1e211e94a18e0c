"""Subject motion for the synthetic scenes: the :class:`Motion` container and the procedural walk.

The walk is a forward-kinematic skeleton of its own (not the tracker's body
model): segment lengths from the subject's height after Winter's
anthropometric table, scaled by the body's proportion parameters; a path of
waypoints with circular-arc turns; a speed profile with acceleration limits,
slowing down in turns and at stops; and a gait whose phase advances with the
stride frequency, with hip and knee flexion, foot roll, pelvis and shoulder
rotation, lateral sway and arm swing. The pelvis height follows from the
stance foot touching the floor, which gives the vertical bob.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..body.model import JOINT_NAMES
from .config import BodyConfig, WalkConfig

__all__ = ["SPEC_JOINTS", "Motion", "Skeleton", "Path2D", "plan_path", "walk_motion"]

SPEC_JOINTS: tuple[str, ...] = tuple(JOINT_NAMES)


@dataclass(frozen=True)
class Motion:
    """Joint trajectories in the world (metres, Z up).

    Attributes:
        names: the spec's 15 joints first (``SPEC_JOINTS`` order), then extra
            drawing joints (``LToe``, ``RToe``, ``LHeel``, ``RHeel``) where known.
        joints: ``(F, J, 3)`` float64.
        fps: frames per second.
        height: the subject's standing height, metres.
    """

    names: tuple[str, ...]
    joints: np.ndarray
    fps: float
    height: float

    def __post_init__(self) -> None:
        if tuple(self.names[: len(SPEC_JOINTS)]) != SPEC_JOINTS:
            raise ValueError(f"Motion.names must start with {SPEC_JOINTS}, got {self.names}")
        if self.joints.ndim != 3 or self.joints.shape[1:] != (len(self.names), 3):
            raise ValueError(f"Motion.joints must have shape (F, {len(self.names)}, 3), got {self.joints.shape}")

    @property
    def n_frames(self) -> int:
        return self.joints.shape[0]

    @property
    def spec(self) -> np.ndarray:
        """The spec's 15 joints ``(F, 15, 3)``."""
        return self.joints[:, : len(SPEC_JOINTS)]

    def joint(self, name: str) -> np.ndarray:
        """One joint's trajectory ``(F, 3)``."""
        return self.joints[:, self.names.index(name)]


# ----------------------------------------------------------------------------- skeleton
@dataclass(frozen=True)
class Skeleton:
    """Segment lengths (m) of the procedural walker, from height and proportions."""

    height: float
    ankle: float  # ankle joint above the sole
    shin: float
    thigh: float
    torso: float  # hip-joint centre line to the base of the neck (between the shoulders)
    head: float  # base of the neck to the top of the head
    hip_width: float  # between the hip joint centres
    shoulder_width: float  # between the shoulder joint centres
    upper_arm: float
    forearm: float
    heel: float  # heel sphere centre behind the ankle
    toe: float  # toe sphere centre in front of the ankle
    heel_radius: float
    toe_radius: float

    @classmethod
    def from_body(cls, body: BodyConfig) -> "Skeleton":
        H = float(body.height)
        s = body.girth * H / 1.75
        ankle = 0.039 * H
        shin = 0.246 * H * body.leg_scale
        thigh = 0.245 * H * body.leg_scale
        neck = 0.818 * H  # standing height of the base of the neck
        torso = neck - (ankle + shin + thigh)
        if torso < 0.15 * H:
            raise ValueError(f"body.leg_scale={body.leg_scale} leaves no torso")
        sk = cls(
            height=H,
            ankle=ankle,
            shin=shin,
            thigh=thigh,
            torso=torso,
            head=H - neck,
            hip_width=0.098 * H * body.hip_scale,
            shoulder_width=0.21 * H * body.shoulder_scale,
            upper_arm=0.186 * H * body.arm_scale,
            forearm=0.146 * H * body.arm_scale,
            heel=0.03 * H,
            toe=0.105 * H,
            heel_radius=0.036 * s,
            toe_radius=0.03 * s,
        )
        bones = {
            "thigh": body.thigh_scale,
            "shin": body.shin_scale,
            "torso": body.torso_scale,
            "upper_arm": body.upper_arm_scale,
            "forearm": body.forearm_scale,
        }
        if all(float(f) == 1.0 for f in bones.values()):
            return sk  # as before the per-bone factors existed, bit for bit
        for name, f in bones.items():
            if not f > 0:
                raise ValueError(f"body.{name}_scale must be positive, got {f}")
        sk = replace(sk, **{name: getattr(sk, name) * f for name, f in bones.items()})
        k = H / (sk.ankle + sk.shin + sk.thigh + sk.torso + sk.head)  # back to the standing height
        lengths = ("ankle", "shin", "thigh", "torso", "head", "hip_width", "shoulder_width", "upper_arm", "forearm", "heel", "toe")
        return replace(sk, **{name: getattr(sk, name) * k for name in lengths})

    @property
    def leg(self) -> float:
        return self.thigh + self.shin


# ----------------------------------------------------------------------------- path
@dataclass(frozen=True)
class Path2D:
    """A ground path sampled every ``ds`` metres: ``xy (K, 2)``, heading ``(K,)`` rad, curvature ``(K,)`` 1/m,
    and the arc length of each waypoint (the middle of its turn)."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    waypoint_s: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])


def plan_path(waypoints, turn_radius: float, ds: float = 0.01) -> Path2D:
    """Straight segments between ``waypoints (N, 2)`` joined by circular arcs of ``turn_radius``
    (smaller where the segments are too short)."""
    P = np.asarray(waypoints, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 2:
        raise ValueError(f"a walk path needs at least 2 waypoints [[x, y], ...], got {P.tolist()}")
    seg = np.diff(P, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    if (seg_len < 1e-6).any():
        raise ValueError(f"repeated waypoint in the walk path {P.tolist()}")
    dirs = seg / seg_len[:, None]
    pieces: list[np.ndarray] = []  # point samples
    curv: list[np.ndarray] = []
    wp_idx = [0]
    cursor = P[0]
    for i in range(1, len(P) - 1):
        a, b = dirs[i - 1], dirs[i]
        cross = a[0] * b[1] - a[1] * b[0]
        theta = math.atan2(abs(cross), float(np.dot(a, b)))
        if theta < 1e-4:
            start = end = P[i]
            R = 0.0
        else:
            T = turn_radius * math.tan(theta / 2)
            T = min(T, 0.45 * seg_len[i - 1], 0.45 * seg_len[i])
            R = T / math.tan(theta / 2)
            start, end = P[i] - a * T, P[i] + b * T
        line = _line(cursor, start, ds)
        pieces.append(line)
        curv.append(np.zeros(len(line)))
        if R > 0:
            sign = 1.0 if cross > 0 else -1.0
            n = np.array([-a[1], a[0]]) * sign
            O = start + n * R
            a0 = math.atan2(start[1] - O[1], start[0] - O[0])
            k = max(2, int(math.ceil(R * theta / ds)) + 1)
            ang = a0 + sign * np.linspace(0.0, theta, k)
            arc = O + R * np.stack([np.cos(ang), np.sin(ang)], 1)
            wp_idx.append(sum(len(p) for p in pieces) + k // 2)
            pieces.append(arc)
            curv.append(np.full(k, 1.0 / R))
        else:
            wp_idx.append(sum(len(p) for p in pieces))
        cursor = end
    line = _line(cursor, P[-1], ds)
    pieces.append(line)
    curv.append(np.zeros(len(line)))
    xy = np.concatenate(pieces)
    kappa = np.concatenate(curv)
    keep = np.ones(len(xy), bool)
    keep[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9
    idx_map = np.cumsum(keep) - 1
    xy, kappa = xy[keep], kappa[keep]
    wp_idx = [int(idx_map[min(i, len(idx_map) - 1)]) for i in wp_idx] + [len(xy) - 1]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    d = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return Path2D(s, xy, heading, kappa, s[wp_idx])


def _line(a: np.ndarray, b: np.ndarray, ds: float) -> np.ndarray:
    n = max(2, int(math.ceil(np.linalg.norm(b - a) / ds)) + 1)
    return a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]


def _timing(path: Path2D, walk: WalkConfig, speed: float, stops: list[tuple[float, float]], duration: float):
    """Arc length ``s(t)`` and speed ``v(t)`` on a fine time grid: trapezoidal profile with
    curvature and stop limits, dwell at the stops."""
    s = path.s
    ds = np.diff(s)
    vmax = np.minimum(speed, np.sqrt(walk.lateral_accel / np.maximum(path.curvature, 1e-9)))
    for s_stop, _ in stops:
        vmax[np.argmin(np.abs(s - s_stop))] = 0.0
    vmax[-1] = 0.0
    v = vmax.copy()
    v[0] = min(vmax[0] if walk.start_moving else 0.0, speed)
    a = walk.accel
    for k in range(len(v) - 1):
        v[k + 1] = min(v[k + 1], math.sqrt(v[k] ** 2 + 2 * a * ds[k]))
    for k in range(len(v) - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * a * ds[k]))
    dt = 2 * ds / np.maximum(v[:-1] + v[1:], 1e-6)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    # dwell: duplicate the stop sample, shifted by the dwell time
    ts, ss, vs = [t], [s], [v]
    for s_stop, dwell in sorted(stops):
        k = int(np.argmin(np.abs(s - s_stop)))
        t = ts[-1]
        t = np.concatenate([t[: k + 1], [t[k] + dwell], t[k + 1 :] + dwell])
        s2 = np.concatenate([ss[-1][: k + 1], [ss[-1][k]], ss[-1][k + 1 :]])
        v2 = np.concatenate([vs[-1][: k + 1], [0.0], vs[-1][k + 1 :]])
        ts, ss, vs = [t], [s2], [v2]
        s = s2  # indices shift by one after each insertion
    t, s, v = ts[-1], ss[-1], vs[-1]
    if t[-1] < duration:
        t = np.concatenate([t, [duration + 1.0]])
        s = np.concatenate([s, [s[-1]]])
        v = np.concatenate([v, [0.0]])
    return t, s, v


def _bump(phi: np.ndarray, centre: float, width: float) -> np.ndarray:
    d = np.angle(np.exp(1j * (phi - centre)))
    return np.exp(-0.5 * (d / width) ** 2)


def _rot_about(v: np.ndarray, axis: np.ndarray, ang: np.ndarray) -> np.ndarray:
    """Rotate vectors ``(F, 3)`` about unit axes ``(F, 3)`` by ``ang (F,)`` rad (Rodrigues)."""
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (axis * v).sum(-1, keepdims=True) * (1 - c)


def walk_motion(
    walk: WalkConfig,
    body: BodyConfig,
    path_points,
    stops,
    fps: float,
    frames: int,
    rng: np.random.Generator,
) -> Motion:
    """The procedural walk along ``path_points`` with ``stops`` ([waypoint index, seconds], ...).

    Returns a :class:`Motion` with the spec's joints plus ``LToe, RToe, LHeel,
    RHeel`` (the centres of the foot's toe and heel spheres).
    """
    sk = Skeleton.from_body(body)
    path = plan_path(path_points, walk.turn_radius)
    n_wp = len(path.waypoint_s)
    stop_list = []
    for st in stops or []:
        i, dwell = int(st[0]), float(st[1])
        if not 0 <= i < n_wp:
            raise ValueError(f"walk stop at waypoint {i}: the path has {n_wp} waypoints")
        if dwell > 0 and i < n_wp - 1:
            stop_list.append((float(path.waypoint_s[i]), dwell))
    var = walk.variation
    speed = walk.speed * (1.0 + var * rng.uniform(-1, 1))
    cadence = walk.cadence * (1.0 + var * rng.uniform(-1, 1))
    phase0 = rng.uniform(0, 2 * math.pi)
    duration = frames / fps
    tg, sg, vg = _timing(path, walk, speed, stop_list, duration)

    sub = 8  # phase integration substeps per frame
    tf = np.arange(frames * sub) / (fps * sub)
    s_f = np.interp(tf, tg, sg)
    v_f = np.interp(tf, tg, vg)
    v0 = walk.speed
    ratio = np.clip(v_f / v0, 0.0, 1.5)
    f_stride = 0.5 * cadence * np.sqrt(ratio)  # strides per second
    phi_f = phase0 + 2 * math.pi * np.concatenate([[0.0], np.cumsum(f_stride[:-1])]) / (fps * sub)
    s_t, v_t, phi = s_f[::sub], v_f[::sub], phi_f[::sub]
    amp = np.clip(v_t / v0, 0.0, 1.15) ** 0.7  # gait amplitude
    stride = np.where(f_stride[::sub] > 1e-6, v_t / np.maximum(f_stride[::sub], 1e-6), 0.0)

    xy = np.stack([np.interp(s_t, path.s, path.xy[:, 0]), np.interp(s_t, path.s, path.xy[:, 1])], 1)
    h = np.interp(s_t, path.s, path.heading)
    F = frames
    z = np.tile([0.0, 0.0, 1.0], (F, 1))
    fwd = np.stack([np.cos(h), np.sin(h), np.zeros(F)], 1)
    left = np.stack([-np.sin(h), np.cos(h), np.zeros(F)], 1)
    deg = math.pi / 180

    def horiz(angle):
        return np.stack([np.cos(h + angle), np.sin(h + angle), np.zeros(F)], 1)

    hip_amp = np.arcsin(np.clip(stride / (4 * sk.leg), 0.0, 0.6))
    sway = -0.022 * amp * np.cos(phi)  # towards the stance leg (left stance around phi = pi)
    pelvis_yaw = -5 * deg * amp * np.sin(phi)
    shoulder_yaw = 6 * deg * amp * np.sin(phi)
    base = np.concatenate([xy, np.zeros((F, 1))], 1) + left * sway[:, None]
    hip_dir_l = horiz(pelvis_yaw + math.pi / 2)

    legs = {}
    for side, sgn, ph in (("L", 1.0, phi), ("R", -1.0, phi + math.pi)):
        th = hip_amp * np.sin(ph) + 3 * deg * amp
        tk = amp * (5 * deg + 55 * deg * _bump(ph, -0.6, 0.55) + 12 * deg * _bump(ph, 2.1, 0.4))
        pitch = amp * (22 * deg * _bump(ph, -1.6, 0.45) - 12 * deg * _bump(ph, 1.45, 0.3))  # toe down > 0
        hip_rel = hip_dir_l * (sgn * sk.hip_width / 2)  # from the pelvis centre
        thigh = sk.thigh * (np.sin(th)[:, None] * fwd - np.cos(th)[:, None] * z)
        shin = sk.shin * (np.sin(th - tk)[:, None] * fwd - np.cos(th - tk)[:, None] * z)
        # lean the leg so that the foot lands at +-step/2 off the path line, not under the hip
        lateral = sgn * 0.05 - ((hip_rel + left * sway[:, None]) * left).sum(-1)
        vert = -(thigh + shin)[:, 2]
        beta = np.arcsin(np.clip(lateral / np.maximum(vert, 0.3), -0.3, 0.3))
        thigh = _rot_about(thigh, fwd, beta)
        shin = _rot_about(shin, fwd, beta)
        c, s_ = np.cos(pitch)[:, None], np.sin(pitch)[:, None]

        def foot_point(x, zz):
            return fwd * (x * c + zz * s_) + z * (zz * c - x * s_)

        heel = foot_point(-sk.heel, -(sk.ankle - sk.heel_radius))
        toe = foot_point(sk.toe, -(sk.ankle - sk.toe_radius))
        knee_rel = hip_rel + thigh
        ankle_rel = knee_rel + shin
        sole = np.minimum((ankle_rel + heel)[:, 2] - sk.heel_radius, (ankle_rel + toe)[:, 2] - sk.toe_radius)
        legs[side] = dict(hip=hip_rel, knee=knee_rel, ankle=ankle_rel, heel=ankle_rel + heel, toe=ankle_rel + toe, sole=sole)
    pelvis_z = -np.minimum(legs["L"]["sole"], legs["R"]["sole"])
    pelvis = base + z * pelvis_z[:, None]

    lean = (2.5 + 2.5 * amp) * deg
    spine = np.cos(lean)[:, None] * z + np.sin(lean)[:, None] * fwd
    neck = pelvis + spine * sk.torso
    sh_dir_l = horiz(shoulder_yaw + math.pi / 2)
    head = neck + sk.head * _unit(spine + 0.06 * fwd)
    J = {"Pelvis": pelvis, "Neck": neck, "Head": head}
    for side in "LR":
        for k, name in (("hip", "Hip"), ("knee", "Knee"), ("ankle", "Ankle"), ("toe", "Toe"), ("heel", "Heel")):
            J[side + name] = pelvis + legs[side][k]
    arm_amp = 19 * deg * amp
    for side, sgn, ph in (("L", 1.0, phi), ("R", -1.0, phi + math.pi)):
        sh = neck + sh_dir_l * (sgn * sk.shoulder_width / 2)
        ta = -arm_amp * np.sin(ph) + 2 * deg  # shoulder flexion: arm back when this side's leg is forward
        te = 14 * deg + 22 * deg * amp * np.clip(-np.sin(ph), 0.0, 1.0) + 4 * deg * amp  # elbow flexion
        abduct = np.full(F, sgn * 7 * deg)
        upper = _rot_about(sk.upper_arm * (np.sin(ta)[:, None] * fwd - np.cos(ta)[:, None] * z), fwd, abduct)
        fore = _rot_about(sk.forearm * (np.sin(ta + te)[:, None] * fwd - np.cos(ta + te)[:, None] * z), fwd, abduct * 0.6)
        J[side + "Shoulder"] = sh
        J[side + "Elbow"] = sh + upper
        J[side + "Wrist"] = sh + upper + fore
    names = list(SPEC_JOINTS) + ["LToe", "RToe", "LHeel", "RHeel"]
    joints = np.stack([J[n] for n in names], 1)
    return Motion(tuple(names), joints, float(fps), sk.height)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
