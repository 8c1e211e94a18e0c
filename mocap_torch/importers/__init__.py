"""Calibration importers: other tools' camera files to ``calibration.toml``.

Formats (``--format``): ``bouguet`` (Caltech toolbox ``.cal``, one camera per
file), ``qualisys`` (QTM ``.qca.txt`` XML export), ``opencv``
(``cv2.FileStorage`` YAML / XML / JSON) and ``anipose`` (anipose / FreeMoCap /
Pose2Sim ``calibration.toml``). Each reader keeps the numbers as the file gives
them; :func:`~mocap_torch.importers._common.convert` decides and states the
units and the direction, checks every rotation and the rig, and returns cameras
in the package's conventions (see ``dataset-format.md``).

Command line: ``mocap-import-calib`` (:mod:`mocap_torch.importers.cli`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from ..capture.calibration import CameraCalibration
from ..errors import CaptureError
from ._common import DEFAULT_SIZE, DIRECTIONS, UNITS, ImportOptions, RawCamera, convert
from .anipose import read_anipose
from .bouguet import looks_like_bouguet, read_bouguet
from .opencv import build_opencv_camera, looks_like_opencv, merge_parts, read_opencv_parts
from .qualisys import looks_like_qualisys, read_qualisys

__all__ = [
    "FORMATS",
    "UNITS",
    "DIRECTIONS",
    "DEFAULT_SIZE",
    "ImportOptions",
    "RawCamera",
    "detect_format",
    "read_raw",
    "import_calibration",
]

FORMATS = ("bouguet", "qualisys", "opencv", "anipose")


def detect_format(path: str | os.PathLike) -> str:
    """The format of ``path`` from its name and first bytes; CaptureError when unknown."""
    path = Path(path)
    try:
        raw = path.read_bytes()[:65536]
    except FileNotFoundError:
        raise CaptureError(path, "file not found") from None
    except OSError as e:
        raise CaptureError(path, f"cannot read the file ({e.strerror or e})") from None
    text = raw.decode("utf-8", errors="replace")
    name = path.name.lower()
    if name.endswith(".qca.txt") or looks_like_qualisys(text):
        return "qualisys"
    if looks_like_opencv(text) or name.endswith((".yml", ".yaml", ".json")):
        return "opencv"
    if name.endswith(".xml"):
        return "qualisys" if "<calibration" in text[:4000] else "opencv"
    if name.endswith(".toml"):
        return "anipose"
    if name.endswith(".cal") or looks_like_bouguet(text):
        return "bouguet"
    raise CaptureError(path, "cannot tell the format (give --format bouguet|qualisys|opencv|anipose)")


def read_raw(paths: Sequence[str | os.PathLike], fmt: str = "auto") -> tuple[list[RawCamera], list[str]]:
    """Read every file; returns the cameras in file order and the format of each file."""
    if fmt not in ("auto",) + FORMATS:
        raise CaptureError(None, f"unknown format {fmt!r} (one of auto, {', '.join(FORMATS)})")
    raws: list[RawCamera] = []
    formats: list[str] = []
    opencv_parts = []
    order: list[tuple[str, int]] = []  # ("raw", index) or ("opencv", index of group)
    for p in paths:
        path = Path(p)
        f = detect_format(path) if fmt == "auto" else fmt
        if not path.is_file():
            raise CaptureError(path, "file not found")
        formats.append(f)
        if f == "opencv":
            parts = read_opencv_parts(path)
            for part in parts:
                opencv_parts.append(part)
                order.append(("opencv", len(opencv_parts) - 1))
            continue
        reader = {"bouguet": read_bouguet, "qualisys": read_qualisys, "anipose": read_anipose}[f]
        for cam in reader(path):
            raws.append(cam)
            order.append(("raw", len(raws) - 1))
    # OpenCV parts of one camera across files are merged, at the first part's place
    groups = merge_parts(opencv_parts)
    first = {id(g[0]): g for g in groups}
    built: list[RawCamera] = []
    for kind, i in order:
        if kind == "raw":
            built.append(raws[i])
        else:
            g = first.get(id(opencv_parts[i]))
            if g is not None:
                built.append(build_opencv_camera(g))
    return built, formats


def import_calibration(
    paths: Sequence[str | os.PathLike],
    fmt: str = "auto",
    units: str = "auto",
    direction: str | None = None,
    names: Sequence[str] | None = None,
    size: tuple[float, float] | None = None,
    check_points: Sequence[Sequence[float]] = (),
    say=print,
) -> list[CameraCalibration]:
    """Read ``paths`` and return their cameras in the package's conventions.

    Args:
        fmt: ``auto`` or one of :data:`FORMATS`.
        units: the translation units, ``auto`` or one of ``m, cm, mm``.
        direction: ``world-to-camera``, ``camera-to-world`` or None (the format's).
        names: the output camera names, in order (default: the file's, else ``cam<k>``).
        size: ``(width, height)`` for cameras whose file has no image size.
        check_points: world points (metres) to report the projection of.
        say: where the statements go (one line each).

    Raises:
        CaptureError: naming the file and the problem.
    """
    if units not in ("auto",) + tuple(UNITS):
        raise CaptureError(None, f"unknown units {units!r} (one of auto, {', '.join(UNITS)})")
    if direction is not None and direction not in DIRECTIONS:
        raise CaptureError(None, f"unknown direction {direction!r} (one of {', '.join(DIRECTIONS)})")
    raws, _ = read_raw(paths, fmt)
    opts = ImportOptions(units=units, direction=direction, names=names, size=size, check_points=check_points)
    return convert(raws, opts, say=say)
