"""OpenCV ``cv2.FileStorage`` YAML / XML / JSON camera files.

Keys are matched without regard to case, ``_``, ``-`` or spaces:

=============== ==========================================================
camera matrix   ``camera_matrix``, ``cameraMatrix``, ``K``, ``M``, ``mtx``,
                ``intrinsic(s)``, ``intrinsic_matrix``, ``KK``
distortion      ``dist_coeffs``, ``distCoeffs``, ``distortion_coefficients``,
                ``distortion(s)``, ``D``, ``dist``, ``kc``
rotation        ``R``, ``rotation``, ``rotation_matrix``, ``rot``, ``Rot``,
                ``rmat``: 3x3 matrix, or 3 values = Rodrigues vector;
                ``rvec``, ``rotation_vector``, ``om``: Rodrigues vector
translation     ``T``, ``t``, ``tvec``, ``translation``,
                ``translation_vector``, ``trans``
image size      ``image_width`` + ``image_height`` (or ``width`` + ``height``),
                ``imageSize``, ``image_size``, ``size``, ``resolution`` = [w, h]
name            ``name``, ``camera_name``
=============== ==========================================================

A matrix may be an ``!!opencv-matrix`` (``opencv-matrix`` in XML), a plain
sequence, or a ROS-style ``{rows, cols, data}`` map. The cameras of a file:

1. the keys above at the top level: one camera (named by ``name`` or numbered);
2. else one top-level map per camera holding those keys (named by the map);
3. else prefixed or suffixed keys, ``K_cam1``, ``dist_cam1``, ``R_cam1``,
   ``T_cam1`` or ``cam1_K`` ... (as EasyMocap's ``intri.yml`` / ``extri.yml``;
   a ``names`` list, when present, orders them).

Cameras of the same name in several files (intrinsics in one, extrinsics in
another) are merged; a key given twice with different values is an error.
The transform is world -> camera (OpenCV's ``R``, ``T`` / ``rvec``, ``tvec``:
``X_cam = R X + T``) unless ``--direction camera-to-world``; the translation
units are decided by ``--units``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from ._common import RawCamera, camera_matrix, distortion, finite_array, rotation_from_vector

__all__ = ["read_opencv_parts", "build_opencv_camera", "OpenCVPart", "looks_like_opencv"]

_ALIASES = {
    "K": ("cameramatrix", "k", "m", "mtx", "intrinsic", "intrinsics", "intrinsicmatrix", "kk"),
    "dist": (
        "distcoeffs", "distcoeff", "distcoef", "distcoefs", "distortioncoefficients", "distortioncoeffs",
        "distortion", "distortions", "d", "dist", "kc",
    ),
    "R": ("r", "rotation", "rotationmatrix", "rot", "rmat"),
    "rvec": ("rvec", "rotationvector", "om"),
    "t": ("t", "tvec", "translation", "translationvector", "trans"),
    "size": ("imagesize", "imgsize", "size", "resolution"),
    "width": ("imagewidth", "width"),
    "height": ("imageheight", "height"),
    "name": ("name", "cameraname", "camname"),
}
_FIELD_OF = {a: f for f, aliases in _ALIASES.items() for a in aliases}
_WHAT = {
    "K": "camera matrix (camera_matrix / K / cameraMatrix / M)",
    "dist": "distortion (dist_coeffs / distortion_coefficients / D / dist)",
    "R": "rotation (R / rotation_matrix / rvec / rotation_vector)",
    "t": "translation (T / t / tvec / translation)",
}


def _norm(key: str) -> str:
    return re.sub(r"[\s_\-.]", "", key).lower()


def looks_like_opencv(text: str) -> bool:
    head = text[:2000].lstrip()
    return head.startswith("%YAML") or "<opencv_storage" in head


@dataclass
class OpenCVPart:
    """One camera's keys from one file."""

    path: Path
    name: str | None
    fields: dict[str, Any] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)  # field -> key as written


def _one_line(e: BaseException) -> str:
    e = e.__cause__ or e
    s = str(e)
    m = re.search(r"error: \(-?\d+:([^)]*)\)\s*(.*)", s, re.S)
    if m:
        s = f"{m.group(1).strip()}: {m.group(2).strip()}"
    return " ".join(s.split())[:300]


def _value(node) -> Any:
    if node.isMap():
        keys = list(node.keys())
        if {"rows", "cols", "data"} <= set(keys):
            if "dt" in keys:
                return node.mat()
            rows = int(node.getNode("rows").real())
            cols = int(node.getNode("cols").real())
            data = _value(node.getNode("data"))
            return np.asarray(data, dtype=np.float64).reshape(rows, cols) if rows * cols == len(data) else data
        if {"sizes", "dt", "data"} <= set(keys):  # opencv-nd-matrix (1-D arrays)
            return np.asarray(_value(node.getNode("data")), dtype=np.float64)
        return {k: _value(node.getNode(k)) for k in keys}
    if node.isSeq():
        return [_value(node.at(i)) for i in range(node.size())]
    if node.isInt() or node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


def _load(path: Path) -> dict:
    import cv2

    if not path.is_file():
        raise CaptureError(path, "file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as e:  # cv2.error, or SystemError wrapping it
        raise CaptureError(path, f"unreadable OpenCV FileStorage file ({_one_line(e)})") from None
    try:
        if not fs.isOpened():
            raise CaptureError(path, "unreadable OpenCV FileStorage file (cannot open it)")
        root = fs.root()
        data = _value(root) if root.isMap() else None
    except CaptureError:
        raise
    except Exception as e:
        raise CaptureError(path, f"unreadable OpenCV FileStorage file ({_one_line(e)})") from None
    finally:
        fs.release()
    if not isinstance(data, dict) or not data:
        raise CaptureError(path, "no keys at the top level of the OpenCV FileStorage file")
    return data


def _part(path: Path, name: str | None, d: dict) -> OpenCVPart:
    p = OpenCVPart(path, name)
    for k, v in d.items():
        f = _FIELD_OF.get(_norm(k))
        if f is None:
            continue
        if f == "name":
            if isinstance(v, str) and p.name is None:
                p.name = v
            continue
        _put(p, f, k, v)
    return p


def _put(p: OpenCVPart, f: str, key: str, v: Any) -> None:
    if f == "R":  # by shape: 3 values are a Rodrigues vector
        try:
            n = np.asarray(v, dtype=np.float64).size
        except (TypeError, ValueError):
            n = 0
        if n == 3:
            f = "rvec"
    if f in p.fields:
        try:
            same = np.array_equal(np.asarray(p.fields[f], dtype=np.float64), np.asarray(v, dtype=np.float64))
        except (TypeError, ValueError):
            same = False
        if not same:
            raise CaptureError(p.path, f"camera {p.name or ''}: keys '{p.keys[f]}' and '{key}' both give the {f} and differ".replace("camera :", "camera:"))
    p.fields[f] = v
    p.keys[f] = key


def _split(key: str) -> tuple[str, str] | None:
    """``K_cam1`` -> ("K", "cam1"); ``cam1_dist`` -> ("dist", "cam1"); else None."""
    seps = [i for i, ch in enumerate(key) if ch in "_-."]
    best = None
    for i in reversed(seps):  # longest prefix first
        f = _FIELD_OF.get(_norm(key[:i]))
        if f is not None and key[i + 1 :]:
            return f, key[i + 1 :]
    for i in seps:  # longest suffix first
        f = _FIELD_OF.get(_norm(key[i + 1 :]))
        if f is not None and key[:i]:
            best = (f, key[:i])
            break
    return best


def read_opencv_parts(path: str | Path) -> list[OpenCVPart]:
    """The cameras (possibly partial: intrinsics or extrinsics only) of one file."""
    path = Path(path)
    data = _load(path)
    norm = {_norm(k): k for k in data}
    if any(_FIELD_OF.get(n) in ("K", "R", "rvec", "t") for n in norm if _FIELD_OF.get(n) != "name"):
        top = {k: v for k, v in data.items() if not isinstance(v, dict) or _FIELD_OF.get(_norm(k)) is not None}
        return [_part(path, None, top)]
    maps = [(k, v) for k, v in data.items() if isinstance(v, dict) and any(_FIELD_OF.get(_norm(kk)) in ("K", "R", "rvec", "t") for kk in v)]
    if maps:
        return [_part(path, k, v) for k, v in maps]
    parts: dict[str, OpenCVPart] = {}
    for k, v in data.items():
        s = _split(k)
        if s is None or s[0] == "name":
            continue
        f, cam = s
        p = parts.setdefault(cam, OpenCVPart(path, cam))
        _put(p, f, k, v)
    if not parts:
        raise CaptureError(
            path,
            f"no camera keys found (expected {_WHAT['K']}, {_WHAT['R']}, ... at the top level, in one map per "
            f"camera, or as K_<cam>, R_<cam>, ...); keys: {', '.join(list(data)[:8])}",
        )
    names = data.get("names")
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        order = {n: i for i, n in enumerate(names)}
        return sorted(parts.values(), key=lambda p: order.get(p.name, len(order)))
    return list(parts.values())


def merge_parts(parts: list[OpenCVPart]) -> list[list[OpenCVPart]]:
    """Group the parts of the same named camera across files (unnamed parts stay alone)."""
    groups: list[list[OpenCVPart]] = []
    by_name: dict[str, list[OpenCVPart]] = {}
    for p in parts:
        if p.name is None:
            groups.append([p])
        elif p.name in by_name:
            by_name[p.name].append(p)
        else:
            by_name[p.name] = [p]
            groups.append(by_name[p.name])
    return groups


def build_opencv_camera(parts: list[OpenCVPart]) -> RawCamera:
    """One camera from its parts (one per file); checks every field."""
    fields: dict[str, Any] = {}
    src: dict[str, OpenCVPart] = {}
    for p in parts:
        for f, v in p.fields.items():
            if f in fields:
                try:
                    same = np.array_equal(np.asarray(fields[f], dtype=np.float64), np.asarray(v, dtype=np.float64))
                except (TypeError, ValueError):
                    same = False
                if not same:
                    raise CaptureError(
                        p.path, f"camera {p.name}: '{p.keys[f]}' differs from '{src[f].keys[f]}' in {src[f].path}"
                    )
                continue
            fields[f] = v
            src[f] = p
    name = parts[0].name
    where = f"camera {name}" if name else "camera"
    # the file that holds the extrinsics names the camera in messages about them
    path = (src.get("t") or src.get("R") or src.get("rvec") or parts[0]).path
    for f in ("K", "dist", "t"):
        if f not in fields:
            files = " + ".join(str(p.path.name) for p in parts)
            raise CaptureError(path, f"{where}: missing {_WHAT[f]} (in {files})")
    if "R" not in fields and "rvec" not in fields:
        raise CaptureError(path, f"{where}: missing {_WHAT['R']}")
    K = camera_matrix(src["K"].path, f"{where} '{src['K'].keys['K']}'", fields["K"])
    dist = distortion(src["dist"].path, f"{where} '{src['dist'].keys['dist']}'", fields["dist"])
    rvec = None
    if "rvec" in fields:
        rvec = finite_array(src["rvec"].path, f"{where} '{src['rvec'].keys['rvec']}'", fields["rvec"], (3,))
    if "R" in fields:
        R = finite_array(src["R"].path, f"{where} '{src['R'].keys['R']}'", fields["R"], (3, 3))
    else:
        R = rotation_from_vector(src["rvec"].path, where, rvec)
    t = finite_array(src["t"].path, f"{where} '{src['t'].keys['t']}'", fields["t"], (3,))
    size = None
    if "size" in fields:
        s = finite_array(src["size"].path, f"{where} '{src['size'].keys['size']}'", fields["size"]).reshape(-1)
        if s.size != 2:
            raise CaptureError(src["size"].path, f"{where} '{src['size'].keys['size']}': expected [width, height], got {s.tolist()}")
        size = (float(s[0]), float(s[1]))
    elif "width" in fields or "height" in fields:
        if "width" not in fields or "height" not in fields:
            p = src.get("width") or src.get("height")
            raise CaptureError(p.path, f"{where}: image_width and image_height must come together")
        w = finite_array(src["width"].path, f"{where} '{src['width'].keys['width']}'", fields["width"], (1,))[0]
        h = finite_array(src["height"].path, f"{where} '{src['height'].keys['height']}'", fields["height"], (1,))[0]
        size = (float(w), float(h))
    label = where if len(parts) == 1 else f"{where} (with {', '.join(p.path.name for p in parts if p.path != path)})"
    return RawCamera(
        path=path,
        label=label,
        name=name,
        size=size,
        K=K,
        dist=dist,
        R=R,
        t=t,
        direction="world-to-camera",
        rvec=rvec,
    )
