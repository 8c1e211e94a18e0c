"""anipose / FreeMoCap / Pose2Sim ``calibration.toml``.

One table per camera (any table name, ``[metadata]`` ignored) with ``name``
(optional: the table name), ``size = [width, height]``, ``matrix`` (3x3),
``distortions`` (OpenCV k1 k2 p1 p2 [k3]), ``rotation`` (Rodrigues vector, or a
3x3 matrix), ``translation`` and optionally ``fisheye``.

As in aniposelib (``Camera.get_extrinsics_mat`` = ``[R(rotation) | translation]``,
projected with ``cv2.projectPoints(X, rvec, tvec, ...)``) the transform is
world -> camera. The translation is in the calibration board's units (the
``square_length`` of anipose's config; often mm), so ``--units auto`` decides
unless ``--units`` says. The world frame is the file's (anipose: the board or
the first camera, not necessarily Z up).
"""

from __future__ import annotations

from pathlib import Path

from ..capture._io import load_toml
from ..errors import CaptureError
from ._common import RawCamera, camera_matrix, distortion, finite_array, rotation_from_vector

__all__ = ["read_anipose"]


def read_anipose(path: str | Path) -> list[RawCamera]:
    path = Path(path)
    data = load_toml(path)
    out: list[RawCamera] = []
    for table, d in data.items():
        if table == "metadata" or not isinstance(d, dict):
            continue
        where = f"[{table}]"
        missing = [k for k in ("matrix", "distortions", "rotation", "translation") if k not in d]
        if missing:
            raise CaptureError(path, f"camera {where}: missing key '{missing[0]}'")
        name = d.get("name", table)
        if not isinstance(name, str) or not name.strip():
            raise CaptureError(path, f"camera {where}: 'name' must be a non-empty string, got {name!r}")
        size = None
        if "size" in d:
            s = finite_array(path, f"camera {where} key 'size'", d["size"], (2,))
            size = (float(s[0]), float(s[1]))
        K = camera_matrix(path, f"camera {where}", d["matrix"])
        dist = distortion(path, f"camera {where}", d["distortions"])
        rot = d["rotation"]
        flat = finite_array(path, f"camera {where} key 'rotation'", rot).reshape(-1)
        if flat.size == 3:
            R = rotation_from_vector(path, f"camera {where}", flat)
            rvec = flat
        elif flat.size == 9:
            R, rvec = flat.reshape(3, 3), None
        else:
            raise CaptureError(path, f"camera {where} key 'rotation': expected a Rodrigues vector (3) or a 3x3 matrix, got {flat.size} values")
        t = finite_array(path, f"camera {where} key 'translation'", d["translation"], (3,))
        fisheye = d.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise CaptureError(path, f"camera {where} key 'fisheye' must be true or false, got {fisheye!r}")
        out.append(
            RawCamera(
                path=path,
                label=f"camera {where}",
                name=name,
                size=size,
                K=K,
                dist=dist,
                R=R,
                t=t,
                direction="world-to-camera",
                rvec=rvec,
                fisheye=fisheye,
            )
        )
    if not out:
        raise CaptureError(path, "no camera tables (expected tables with name, size, matrix, distortions, rotation, translation)")
    return out
