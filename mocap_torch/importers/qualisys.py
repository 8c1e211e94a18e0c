"""Qualisys QTM calibration export (``.qca.txt``, XML).

Layout read::

    <calibration ...>
      <cameras>
        <camera active="1" serial="12039" model="..." viewrotation="0" ...>
          <fov_video left="0" top="0" right="1295" bottom="1023"/>     inclusive pixel ranges
          <fov_video_max .../>
          <transform x= y= z=  r11= r12= r13= r21= ... r33=/>
          <intrinsic focallength= sensorMinU= sensorMaxU= sensorMinV= sensorMaxV=
                     focalLengthU= focalLengthV= centerPointU= centerPointV= skew=
                     radialDistortion1= 2= 3= tangentalDistortion1= 2=/>

Conventions assumed (see the report of issue 8 for the evidence):

- ``x, y, z``: the camera centre in the world, **mm** (QTM works in mm).
- ``r11 .. r33``: the camera -> world rotation listed column by column, i.e.
  ``r_i1, r_i2, r_i3`` is the camera's axis ``i`` in the world; the camera axes
  are Qualisys' (x right, y up, z out of the back of the camera), so the OpenCV
  axes (y down, z forward) are those with y and z negated.
- ``focalLengthU/V``, ``centerPointU/V``: in sub-pixels; the sub-pixel factor
  is the sensor range over the video field of view (64 in current exports: the
  sensor range is in 1/64 pixel), detected per camera and stated.
  ``centerPoint`` is on the full sensor: ``fov_video`` ``left``/``top`` are
  subtracted.
- distortion coefficients: dimensionless (normalised image coordinates, OpenCV
  order k1 k2 k3 / p1 p2), so not scaled by the sub-pixel factor.
- image size: ``fov_video`` ``right - left + 1`` by ``bottom - top + 1``.

Cameras with ``active="0"`` are skipped (stated).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from ._common import RawCamera, camera_matrix, finite_array

__all__ = ["read_qualisys", "looks_like_qualisys"]

# Qualisys camera axes (x right, y up, z back) -> OpenCV axes (x right, y down, z forward)
_FLIP = np.diag([1.0, -1.0, -1.0])


def looks_like_qualisys(text: str) -> bool:
    head = text[:4000]
    return "<calibration" in head and ("<cameras" in text and "<transform" in text) and "opencv_storage" not in head


def _float(path: Path, where: str, el: ET.Element, key: str, default: float | None = None) -> float:
    v = el.get(key)
    if v is None:
        if default is not None:
            return default
        raise CaptureError(path, f"{where}: <{el.tag}> has no attribute '{key}'")
    try:
        f = float(v)
    except ValueError:
        raise CaptureError(path, f"{where}: <{el.tag}> {key}={v[:30]!r} is not a number") from None
    if not np.isfinite(f):
        raise CaptureError(path, f"{where}: <{el.tag}> {key}={v!r} is not finite")
    return f


def _fov(path: Path, where: str, cam: ET.Element, tag: str):
    el = cam.find(tag)
    if el is None:
        return None
    l, t, r, b = (_float(path, where, el, k) for k in ("left", "top", "right", "bottom"))
    if r < l or b < t:
        raise CaptureError(path, f"{where}: <{tag}> is empty (left={l:g} right={r:g} top={t:g} bottom={b:g})")
    return l, t, r, b


def read_qualisys(path: str | Path) -> list[RawCamera]:
    path = Path(path)
    try:
        root = ET.fromstring(path.read_bytes())
    except ET.ParseError as e:
        raise CaptureError(path, f"unreadable XML: {e}") from None
    calib = root if root.tag == "calibration" else root.find(".//calibration")
    if calib is None:
        raise CaptureError(path, "no <calibration> element (expected a Qualisys .qca.txt export)")
    cam_els = calib.findall("cameras/camera")
    if not cam_els:
        raise CaptureError(path, "no <cameras><camera> elements in <calibration>")
    out: list[RawCamera] = []
    for n, cam in enumerate(cam_els):
        serial = cam.get("serial") or str(n + 1)
        where = f"camera {serial}"
        if cam.get("active", "1").strip() == "0":
            continue
        tr = cam.find("transform")
        intr = cam.find("intrinsic")
        if tr is None or intr is None:
            raise CaptureError(path, f"{where}: missing <{'transform' if tr is None else 'intrinsic'}>")
        C = np.array([_float(path, where, tr, k) for k in ("x", "y", "z")])
        r = np.array([[_float(path, where, tr, f"r{i}{j}") for j in (1, 2, 3)] for i in (1, 2, 3)])
        # rows of r: the Qualisys camera axes in the world (camera -> world, by column)
        R_cw = (_FLIP @ r).T  # camera (OpenCV axes) -> world
        fov = _fov(path, where, cam, "fov_video")
        fov_max = _fov(path, where, cam, "fov_video_max") or fov
        notes: list[str] = []
        fu = _float(path, where, intr, "focalLengthU")
        fv = _float(path, where, intr, "focalLengthV")
        cu = _float(path, where, intr, "centerPointU")
        cv = _float(path, where, intr, "centerPointV")
        skew = _float(path, where, intr, "skew", 0.0)
        if fov is None:
            raise CaptureError(path, f"{where}: missing <fov_video> (the image size and origin)")
        left, top, right, bottom = fov
        w, h = right - left + 1, bottom - top + 1
        # sub-pixel factor: sensor range over the full field of view
        su = sv = None
        if all(intr.get(k) is not None for k in ("sensorMinU", "sensorMaxU", "sensorMinV", "sensorMaxV")) and fov_max:
            wm = fov_max[2] - fov_max[0] + 1
            hm = fov_max[3] - fov_max[1] + 1
            su = (_float(path, where, intr, "sensorMaxU") - _float(path, where, intr, "sensorMinU") + 1) / wm
            sv = (_float(path, where, intr, "sensorMaxV") - _float(path, where, intr, "sensorMinV") + 1) / hm
            for s in (su, sv):
                if s <= 0:
                    raise CaptureError(path, f"{where}: sensor range is empty (sensorMin/Max U/V)")
            how = "sensor range / video field of view"
        else:  # no sensor range: 1/64 sub-pixels if the centre lies outside the image in pixels
            su = sv = 64.0 if (cu > 1.5 * (left + w) or cv > 1.5 * (top + h)) else 1.0
            how = "no sensor range: guessed from the centre point"
        su_r, sv_r = round(su, 3), round(sv, 3)
        if abs(su - 64) < 0.64 and abs(sv - 64) < 0.64:
            su = sv = 64.0
            notes.append(f"intrinsics in 1/64 sub-pixels -> pixels ({how})")
        elif abs(su - 1) < 0.01 and abs(sv - 1) < 0.01:
            su = sv = 1.0
            notes.append(f"intrinsics in pixels ({how})")
        else:
            notes.append(f"intrinsics in 1/{su_r:g} (u) and 1/{sv_r:g} (v) sub-pixels -> pixels ({how})")
        K = camera_matrix(
            path,
            where,
            [[fu / su, skew / su, cu / su - left], [0.0, fv / sv, cv / sv - top], [0.0, 0.0, 1.0]],
        )
        k1 = _float(path, where, intr, "radialDistortion1")
        k2 = _float(path, where, intr, "radialDistortion2")
        k3 = _float(path, where, intr, "radialDistortion3", 0.0)
        p1 = _float(path, where, intr, "tangentalDistortion1", _float(path, where, intr, "tangentialDistortion1", 0.0))
        p2 = _float(path, where, intr, "tangentalDistortion2", _float(path, where, intr, "tangentialDistortion2", 0.0))
        notes.append("x y z = camera centre in mm, r11..r33 = camera->world by column (Qualisys axes: y up, z back)")
        rot = cam.get("viewrotation", "0").strip()
        if rot not in ("", "0"):
            notes.append(f"viewrotation={rot} ignored: the calibration is of the unrotated sensor image")
        out.append(
            RawCamera(
                path=path,
                label=where,
                name=serial,
                size=(float(w), float(h)),
                K=K,
                dist=[k1, k2, p1, p2, k3],
                R=finite_array(path, f"{where}: rotation", R_cw),
                t=C,
                direction="camera-to-world",
                direction_fixed=True,
                units="mm",
                notes=notes,
            )
        )
    if not out:
        raise CaptureError(path, "no active cameras")
    return out
