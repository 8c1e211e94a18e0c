"""``calibration.toml``: the Pose2Sim / anipose camera file (see ``dataset-format.md``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from ..errors import CaptureError
from ._io import atomic_write_text, check_finite, finite_number as _number, load_toml, short_repr as _short, toml_dumps

__all__ = ["CameraCalibration", "read_calibration", "write_calibration"]


@dataclass
class CameraCalibration:
    """One camera of ``calibration.toml``.

    Attributes:
        name: the camera's name (``images/<name>/``, ``videos/<name>.mp4``).
        size: ``(width, height)`` in pixels.
        matrix: 3x3 pinhole camera matrix.
        distortions: OpenCV ``k1, k2, p1, p2[, k3]``.
        rotation: Rodrigues vector, world -> camera.
        translation: world -> camera translation, metres.
        fisheye: the file's ``fisheye`` flag (kept for round trips; the tracker
            models radial-tangential distortion only).
    """

    name: str
    size: tuple[float, float]
    matrix: list[list[float]]
    distortions: list[float]
    rotation: list[float]
    translation: list[float]
    fisheye: bool = False

    @property
    def width(self) -> int:
        return int(round(self.size[0]))

    @property
    def height(self) -> int:
        return int(round(self.size[1]))


def _vector(path, where: str, x: Any, lengths: tuple[int, ...]) -> list[float]:
    if not isinstance(x, list):
        raise CaptureError(path, f"{where} must be an array of {' or '.join(map(str, lengths))} numbers, got {_short(x)}")
    if len(x) not in lengths:
        raise CaptureError(
            path, f"{where} must have {' or '.join(map(str, lengths))} values, got {len(x)}"
        )
    return [_number(path, f"{where}[{i}]", v) for i, v in enumerate(x)]


def _camera(path: Path, table: str, d: Mapping) -> CameraCalibration:
    where = f"camera [{table}]"
    for key in ("size", "matrix", "distortions", "rotation", "translation"):
        if key not in d:
            raise CaptureError(path, f"{where}: missing key '{key}'")
    name = d.get("name", table)
    if not isinstance(name, str) or not name.strip():
        raise CaptureError(path, f"{where} key 'name' must be a non-empty string, got {_short(name)}")
    if name != name.strip() or any(c in name for c in '/\\\0') or name in (".", ".."):
        raise CaptureError(path, f"{where} key 'name' {name!r} cannot be a folder name")
    size = _vector(path, f"{where} key 'size'", d["size"], (2,))
    if size[0] <= 0 or size[1] <= 0:
        raise CaptureError(path, f"{where} key 'size' must be positive, got {size}")
    m = d["matrix"]
    if not isinstance(m, list) or len(m) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in m):
        raise CaptureError(path, f"{where} key 'matrix' must be 3x3, got {_short(m)}")
    matrix = [[_number(path, f"{where} key 'matrix'[{i}][{j}]", v) for j, v in enumerate(r)] for i, r in enumerate(m)]
    if matrix[0][0] <= 0 or matrix[1][1] <= 0:
        raise CaptureError(path, f"{where} key 'matrix': focal lengths must be positive, got fx={matrix[0][0]}, fy={matrix[1][1]}")
    if abs(matrix[1][0]) > 1e-9 or max(abs(matrix[2][0]), abs(matrix[2][1]), abs(matrix[2][2] - 1.0)) > 1e-9:
        raise CaptureError(path, f"{where} key 'matrix' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {matrix}")
    dist = _vector(path, f"{where} key 'distortions'", d["distortions"], (4, 5))
    rot = _vector(path, f"{where} key 'rotation'", d["rotation"], (3,))
    trans = _vector(path, f"{where} key 'translation'", d["translation"], (3,))
    fisheye = d.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise CaptureError(path, f"{where} key 'fisheye' must be true or false, got {_short(fisheye)}")
    check_finite(path, d, f"{where} ")  # the keys the tracker does not read, too: NaN anywhere is an error
    return CameraCalibration(name, (size[0], size[1]), matrix, dist, rot, trans, fisheye)


def read_calibration(path: str | os.PathLike) -> list[CameraCalibration]:
    """Read a Pose2Sim / anipose ``calibration.toml``: one table per camera, ``[metadata]`` ignored.

    Raises:
        CaptureError: naming the file, the camera table and the key that is wrong.
    """
    path = Path(path)
    data = load_toml(path)
    cams: list[CameraCalibration] = []
    seen: dict[str, str] = {}
    for table, d in data.items():
        if table == "metadata" or not isinstance(d, dict):
            continue
        cam = _camera(path, table, d)
        if cam.name in seen:
            raise CaptureError(path, f"camera [{table}]: duplicate camera name {cam.name!r} (also in [{seen[cam.name]}])")
        seen[cam.name] = table
        cams.append(cam)
    if not cams:
        raise CaptureError(path, "no cameras (expected one table per camera with name, size, matrix, ...)")
    return cams


def write_calibration(
    path: str | os.PathLike, cams: Iterable[CameraCalibration], metadata: dict | None = None
) -> None:
    """Write ``calibration.toml`` (full float precision, atomically)."""
    cams = list(cams)
    doc: dict[str, Any] = {}
    for c in cams:
        table = c.name if c.name != "metadata" else "camera_metadata"
        while table in doc:
            table = "_" + table
        dist = [float(x) for x in c.distortions]
        doc[table] = {
            "name": str(c.name),
            "size": [float(c.size[0]), float(c.size[1])],
            "matrix": [[float(x) for x in row] for row in c.matrix],
            "distortions": dist,
            "rotation": [float(x) for x in c.rotation],
            "translation": [float(x) for x in c.translation],
            "fisheye": bool(c.fisheye),
        }
    if metadata:
        doc["metadata"] = dict(metadata)
    atomic_write_text(path, toml_dumps(doc))
