"""What every calibration importer shares: the raw camera, checks, units and direction.

A reader turns one file into :class:`RawCamera` objects that hold the numbers
*as the file gives them* (its translation units, its direction); :func:`convert`
then checks them, decides the units and the direction, and turns them into the
package's :class:`~mocap_torch.capture.calibration.CameraCalibration`
(Rodrigues vector world -> camera, translation in metres, world -> camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..cameras import rodrigues, rotation_to_rodrigues
from ..capture.calibration import CameraCalibration
from ..errors import CaptureError

__all__ = [
    "RawCamera",
    "UNITS",
    "DIRECTIONS",
    "DEFAULT_SIZE",
    "ImportOptions",
    "convert",
    "finite_array",
    "camera_matrix",
    "distortion",
    "rotation_matrix",
    "rotation_from_vector",
]

#: metres per unit
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
DIRECTIONS = ("world-to-camera", "camera-to-world")
#: image size assumed when neither the file nor ``--size`` gives one
DEFAULT_SIZE = (640.0, 480.0)

# auto units: a rig whose camera centres (and distances to the world origin)
# reach beyond MM_ABOVE units is in mm; one that stays within M_BELOW is in m
MM_ABOVE = 100.0
M_BELOW = 30.0
# a rig, once in metres, must fit between these (else the units contradict it)
RIG_MIN_M = 0.01
RIG_MAX_M = 200.0
ORTHO_TOL = 1e-3


@dataclass
class RawCamera:
    """One camera as a file gives it.

    Attributes:
        path: the file.
        label: where in the file (for messages), e.g. ``"camera 12039"``.
        name: the camera's name in the file, or None (numbered ``cam<k>``).
        size: ``(width, height)`` in pixels, or None when the file has none.
        K: 3x3 camera matrix (pixels).
        dist: OpenCV ``k1, k2, p1, p2[, k3]``.
        R: 3x3 rotation in ``direction``.
        t: translation in ``direction`` and the file's units: world -> camera
            ``X_cam = R X + t``, or camera -> world ``X = R X_cam + t`` (then
            ``t`` is the camera centre).
        direction: ``"world-to-camera"`` or ``"camera-to-world"``.
        direction_fixed: the format defines the direction (``--direction`` may
            only agree).
        units: the translation units when the format defines them, else None.
        rvec: the Rodrigues vector the file stores beside ``R`` (kept verbatim
            when it agrees with ``R``), or None.
        notes: what the reader decided (sub-pixel units, skew, ...), stated.
    """

    path: Path
    label: str
    name: str | None
    size: tuple[float, float] | None
    K: np.ndarray
    dist: list[float]
    R: np.ndarray
    t: np.ndarray
    direction: str = "world-to-camera"
    direction_fixed: bool = False
    units: str | None = None
    rvec: np.ndarray | None = None
    fisheye: bool = False
    notes: list[str] = field(default_factory=list)

    def where(self) -> str:
        return self.label or "camera"


@dataclass
class ImportOptions:
    units: str = "auto"
    direction: str | None = None  # None: the format's default (world-to-camera)
    names: Sequence[str] | None = None
    size: tuple[float, float] | None = None
    check_points: Sequence[Sequence[float]] = ()


# ----------------------------------------------------------------- parsing helpers
def finite_array(path, where: str, x, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``x`` as a float64 array (of ``shape`` when given), every value finite."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise CaptureError(path, f"{where}: expected numbers, got {_short(x)}") from None
    if shape is not None:
        if a.size != int(np.prod(shape)):
            raise CaptureError(path, f"{where}: expected {'x'.join(map(str, shape))} values, got {a.size}")
        a = a.reshape(shape)
    bad = ~np.isfinite(a)
    if bad.any():
        raise CaptureError(path, f"{where}: value {a.reshape(-1)[bad.reshape(-1)][0]} is not finite")
    return a


def _short(x) -> str:
    s = repr(x)
    return s if len(s) <= 60 else s[:57] + "..."


def camera_matrix(path, where: str, x) -> np.ndarray:
    K = finite_array(path, f"{where}: camera matrix", x, (3, 3))
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CaptureError(path, f"{where}: camera matrix focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    if abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9 or abs(K[2, 1]) > 1e-9 or abs(K[2, 2] - 1.0) > 1e-9:
        raise CaptureError(path, f"{where}: camera matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    return K


def distortion(path, where: str, x) -> list[float]:
    """OpenCV distortion of 4, 5, 8, 12 or 14 terms; terms past k3 must be zero."""
    d = finite_array(path, f"{where}: distortion", x).reshape(-1)
    if d.size not in (4, 5, 8, 12, 14):
        raise CaptureError(path, f"{where}: distortion must have 4, 5, 8, 12 or 14 OpenCV terms (k1 k2 p1 p2 [k3 ...]), got {d.size}")
    if d.size > 5 and np.any(d[5:] != 0):
        raise CaptureError(
            path, f"{where}: distortion terms past k3 (rational / thin prism / tilt) are not supported, got {d[5:].tolist()}"
        )
    return [float(v) for v in d[:5]]


def rotation_matrix(path, where: str, x) -> np.ndarray:
    """A 3x3 rotation: orthonormal with determinant +1 (to 1e-3), else CaptureError."""
    R = finite_array(path, f"{where}: rotation", x, (3, 3))
    dev = float(np.abs(R @ R.T - np.eye(3)).max())
    if dev > ORTHO_TOL:
        raise CaptureError(path, f"{where}: rotation is not orthonormal (|R R^T - I| = {dev:.3g}): {R.tolist()}")
    det = float(np.linalg.det(R))
    if det < 0:
        raise CaptureError(path, f"{where}: rotation has determinant {det:.6g} (a reflection, not a rotation)")
    return R


def rotation_from_vector(path, where: str, x) -> np.ndarray:
    r = finite_array(path, f"{where}: rotation vector", x, (3,))
    return rodrigues(torch.as_tensor(r, dtype=torch.float64)).numpy()


def _nearest_rotation(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    Q = u @ vt
    if np.linalg.det(Q) < 0:
        u[:, -1] *= -1
        Q = u @ vt
    return Q


def _rvec(R: np.ndarray) -> np.ndarray:
    return rotation_to_rodrigues(torch.as_tensor(R, dtype=torch.float64)).numpy()


def _rot_angle(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(A.T @ B) - 1.0) / 2.0
    return float(math.acos(max(-1.0, min(1.0, c))))


# ----------------------------------------------------------------- conversion
@dataclass
class _Cam:
    raw: RawCamera
    name: str
    R_in: np.ndarray  # as the file gives it (re-orthonormalised), in ``direction``
    t_in: np.ndarray  # as the file gives it, file units, then metres once decided
    direction: str
    size: tuple[float, float]
    size_note: str

    @property
    def R(self) -> np.ndarray:  # world -> camera
        return _world_to_camera(self.R_in, self.t_in, self.direction)[0]

    @property
    def t(self) -> np.ndarray:  # world -> camera, units of t_in
        return _world_to_camera(self.R_in, self.t_in, self.direction)[1]


def _world_to_camera(R: np.ndarray, t: np.ndarray, direction: str) -> tuple[np.ndarray, np.ndarray]:
    if direction == "world-to-camera":
        return R, t
    return R.T, -R.T @ t


def _rig_extent(cams: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Largest distance between two camera centres or from a centre to the world origin."""
    C = [-R.T @ t for R, t in cams]
    s = max(float(np.linalg.norm(c)) for c in C)
    for i in range(len(C)):
        for j in range(i + 1, len(C)):
            s = max(s, float(np.linalg.norm(C[i] - C[j])))
    return s


def _decide_units(group: list[_Cam], requested: str) -> tuple[str, str]:
    """The units of a group of cameras (one file), and how they were decided."""
    raw = group[0].raw
    path = raw.path
    s = _rig_extent([(c.R, c.t) for c in group])
    extent = f"camera centres up to {s:.4g} units apart / from the origin"
    if raw.units is not None:  # the format says
        if requested not in ("auto", raw.units):
            raise CaptureError(path, f"--units {requested} contradicts the format, whose translations are in {raw.units}")
        units, how = raw.units, "by the format"
    elif requested != "auto":
        units, how = requested, "as given"
    elif s == 0.0:
        return "m", "translations are zero, units do not matter"
    elif s > MM_ABOVE:
        units, how = "mm", f"auto: {extent}"
    elif s < M_BELOW:
        units, how = "m", f"auto: {extent}"
    else:
        raise CaptureError(path, f"cannot tell the translation units: {extent} (mm or m?); give --units mm|cm|m")
    if s > 0.0:
        s_m = s * UNITS[units]
        if not RIG_MIN_M <= s_m <= RIG_MAX_M:
            raise CaptureError(
                path,
                f"translations in {units} put the {extent.split(' up to')[0]} {s_m:.4g} m apart, "
                f"outside {RIG_MIN_M}..{RIG_MAX_M} m: the units contradict the rig (try --units "
                f"{'mm' if s_m > RIG_MAX_M else 'm'})",
            )
    return units, how


def _meeting_point(cams: list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]]):
    """Where the optical axes meet (least squares) and whether every camera sees it.

    ``cams``: (R, t, K, size) world -> camera. Returns ``(P, bad, ok)``: P None
    when the axes are nearly parallel; ``bad`` names a camera that does not see
    P inside its image (pinhole, no distortion).
    """
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for R, t, _, _ in cams:
        d = R[2]
        c = -R.T @ t
        M = np.eye(3) - np.outer(d, d)
        A += M
        b += M @ c
    if np.linalg.eigvalsh(A / len(cams))[0] < 0.02:
        return None, None
    P = np.linalg.solve(A, b)
    bad = []
    for i, (R, t, K, (w, h)) in enumerate(cams):
        x = R @ P + t
        if x[2] <= 0:
            bad.append((i, f"behind it (depth {x[2]:.3g})"))
            continue
        u, v, _ = K @ (x / x[2])
        if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
            bad.append((i, f"at pixel ({u:.0f}, {v:.0f}), outside its {w:.0f}x{h:.0f} image"))
    return P, bad


def convert(raws: list[RawCamera], opts: ImportOptions, say=print) -> list[CameraCalibration]:
    """Check ``raws`` and turn them into cameras in the package's conventions.

    States (through ``say``) per camera the units and direction it read, and the
    checks. Raises CaptureError, naming the file, on anything contradictory.
    """
    if not raws:
        raise CaptureError(None, "no cameras found")
    if opts.names is not None and len(opts.names) != len(raws):
        raise CaptureError(
            raws[0].path, f"--names gives {len(opts.names)} names for {len(raws)} cameras ({', '.join(_labels(raws))})"
        )
    cams: list[_Cam] = []
    for k, raw in enumerate(raws):
        where = raw.where()
        # direction
        if opts.direction is None:
            direction = raw.direction
        else:
            if raw.direction_fixed and opts.direction != raw.direction:
                raise CaptureError(
                    raw.path, f"{where}: --direction {opts.direction} contradicts the format, whose transforms are {raw.direction}"
                )
            direction = opts.direction
        R_in = rotation_matrix(raw.path, where, raw.R)
        t_in = finite_array(raw.path, f"{where}: translation", raw.t, (3,))
        if raw.rvec is not None:
            r = finite_array(raw.path, f"{where}: rotation vector", raw.rvec, (3,))
            ang = _rot_angle(rotation_from_vector(raw.path, where, r), R_in)
            if ang > 1e-5:
                raise CaptureError(raw.path, f"{where}: the rotation vector and the rotation matrix disagree by {ang:.3g} rad")
        R_in = _nearest_rotation(R_in)
        # name
        name = opts.names[k] if opts.names is not None else (raw.name or f"cam{k + 1}")
        if not name or name != name.strip() or any(c in name for c in '/\\\0') or name in (".", ".."):
            raise CaptureError(raw.path, f"{where}: camera name {name!r} cannot be a folder name")
        # size
        if raw.size is not None:
            if opts.size is not None and tuple(opts.size) != tuple(raw.size):
                raise CaptureError(
                    raw.path,
                    f"{where}: --size {opts.size[0]:g},{opts.size[1]:g} contradicts the file's image size "
                    f"{raw.size[0]:g}x{raw.size[1]:g}",
                )
            size, size_note = raw.size, ""
        elif opts.size is not None:
            size, size_note = tuple(opts.size), " (--size)"
        else:
            size, size_note = DEFAULT_SIZE, " (not in the file: assumed; give --size W,H)"
        w, h = size
        if w <= 0 or h <= 0:
            raise CaptureError(raw.path, f"{where}: image size must be positive, got {w:g}x{h:g}")
        cx, cy = raw.K[0, 2], raw.K[1, 2]
        if not (0 <= cx <= w and 0 <= cy <= h):
            raise CaptureError(
                raw.path, f"{where}: principal point ({cx:.6g}, {cy:.6g}) lies outside the {w:g}x{h:g} image"
                + ("" if raw.size is not None else ": give --size W,H")
            )
        if raw.fisheye:
            raise CaptureError(raw.path, f"{where}: fisheye cameras are not supported (the tracker models radial-tangential distortion)")
        cams.append(_Cam(raw, name, R_in, t_in, direction, (float(w), float(h)), size_note))

    seen: dict[str, _Cam] = {}
    for c in cams:
        if c.name in seen:
            raise CaptureError(c.raw.path, f"{c.raw.where()}: duplicate camera name {c.name!r} (also {seen[c.name].raw.where()} of {seen[c.name].raw.path}); give --names")
        seen[c.name] = c

    # units: per file (all cameras of a file share them)
    groups: dict[Path, list[_Cam]] = {}
    for c in cams:
        groups.setdefault(c.raw.path, []).append(c)
    # files that each hold one camera (Bouguet) are one rig: decide their units together
    singles = [g[0] for g in groups.values() if len(g) == 1 and g[0].raw.units is None]
    units_of: dict[Path, tuple[str, str]] = {}
    if len(singles) > 1:
        u = _decide_units(singles, opts.units)
        for c in singles:
            units_of[c.raw.path] = u
    for p, g in groups.items():
        if p not in units_of:
            units_of[p] = _decide_units(g, opts.units)

    out: list[CameraCalibration] = []
    for c in cams:
        units, how = units_of[c.raw.path]
        c.t_in = c.t_in * UNITS[units]
        if c.raw.rvec is not None and c.direction == "world-to-camera":
            rvec = np.asarray(c.raw.rvec, dtype=np.float64)  # verbatim: it agrees with R (checked)
        else:
            rvec = _rvec(c.R)
        dist = list(c.raw.dist)
        if len(dist) == 5 and dist[4] == 0.0:
            dist = dist[:4]
        if c.direction == "world-to-camera":
            arrow = "world->camera"
        else:
            arrow = "camera->world (inverted to world->camera)"
        src = c.raw.path.name + (f" {c.raw.label}" if c.raw.label else "")
        say(
            f"{c.name}: {src}: translation in {units} -> m ({how}), "
            f"{arrow}, size {c.size[0]:g}x{c.size[1]:g}{c.size_note}"
        )
        for n in c.raw.notes:
            say(f"{c.name}:   {n}")
        out.append(
            CameraCalibration(
                name=c.name,
                size=c.size,
                matrix=[[float(v) for v in row] for row in c.raw.K],
                distortions=[float(v) for v in dist],
                rotation=[float(v) for v in rvec],
                translation=[float(v) for v in c.t],
                fisheye=False,
            )
        )

    _check_rig(cams, opts, say)
    for P in opts.check_points:
        _report_point(np.asarray(P, dtype=np.float64), out, say)
    return out


def _labels(raws: list[RawCamera]) -> list[str]:
    return [f"{r.path.name} {r.where()}" for r in raws]


def _check_rig(cams: list[_Cam], opts: ImportOptions, say) -> None:
    """The optical axes must meet at a point every camera sees (else the direction is suspect).

    When they do not but the other reading of the same numbers (world->camera
    for camera->world) makes them meet inside every image, and the direction
    was not stated (``--direction`` or the format), the input is refused.
    """
    if len(cams) < 2:
        say("rig check: one camera, direction not checked")
        return
    P, bad = _meeting_point([(c.R, c.t, c.raw.K, c.size) for c in cams])
    if P is not None and not bad:
        say(f"rig check: the optical axes meet at ({P[0]:.3f}, {P[1]:.3f}, {P[2]:.3f}) m, inside every image")
        return
    explicit = opts.direction is not None or any(c.raw.direction_fixed for c in cams)
    used = cams[0].direction
    alt = _flip(used)
    # the same numbers read the other way round
    other = [(*_world_to_camera(c.R_in, c.t_in, _flip(c.direction)), c.raw.K, c.size) for c in cams]
    P2, bad2 = _meeting_point(other)
    if P is None:
        msg = "the optical axes are nearly parallel"
    else:
        i, why = bad[0]
        msg = f"the optical axes meet at ({P[0]:.3f}, {P[1]:.3f}, {P[2]:.3f}) m, which {cams[i].name} sees {why}"
    if P2 is not None and not bad2:
        if not explicit:
            raise CaptureError(
                cams[0].raw.path,
                f"read as {used}, {msg}; read as {alt}, they meet inside every image: "
                f"give --direction {alt} (or --direction {used} to keep this reading)",
            )
        say(f"rig check: warning: {msg} (read as {alt}, they would meet inside every image)")
    elif P is None:
        say(f"rig check: {msg}, direction not checked")
    else:
        say(f"rig check: warning: {msg}")


def _flip(direction: str) -> str:
    return "camera-to-world" if direction == "world-to-camera" else "world-to-camera"


def _report_point(X: np.ndarray, cams: list[CameraCalibration], say) -> None:
    for c in cams:
        R = rodrigues(torch.as_tensor(c.rotation, dtype=torch.float64)).numpy()
        x = R @ X + np.asarray(c.translation)
        K = np.asarray(c.matrix)
        d = list(c.distortions) + [0.0] * (5 - len(c.distortions))
        if x[2] <= 0:
            say(f"point ({X[0]:g}, {X[1]:g}, {X[2]:g}) m: {c.name}: behind the camera (depth {x[2]:.3f} m)")
            continue
        a, b = x[0] / x[2], x[1] / x[2]
        k1, k2, p1, p2, k3 = d
        r2 = a * a + b * b
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        ad = a * rad + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
        bd = b * rad + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
        u = K[0, 0] * ad + K[0, 1] * bd + K[0, 2]
        v = K[1, 1] * bd + K[1, 2]
        inside = -0.5 <= u <= c.size[0] - 0.5 and -0.5 <= v <= c.size[1] - 0.5
        say(
            f"point ({X[0]:g}, {X[1]:g}, {X[2]:g}) m: {c.name}: pixel ({u:.1f}, {v:.1f}), depth {x[2]:.3f} m, "
            f"{'inside' if inside else 'OUTSIDE'} the image"
        )
