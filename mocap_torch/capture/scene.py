"""``scene.toml``: frame rate, subject, obstacles and occlusion intervals (see ``dataset-format.md``)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import CaptureError
from ._io import atomic_write_text, check_finite, finite_number as _num, load_toml, toml_dumps

__all__ = ["Obstacle", "Occlusion", "Scene", "read_scene", "write_scene"]


@dataclass
class Obstacle:
    """A box standing in the scene: centre (m), extent along x, y, z before the yaw (m), yaw about +z (rad)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0


@dataclass
class Occlusion:
    """Frames ``[start, end)`` during which the subject is hidden from most cameras."""

    start: int
    end: int


@dataclass
class Scene:
    """The contents of ``scene.toml``; the defaults are what a capture without one means.

    ``extra`` keeps the other top-level keys (and, under ``"subject"``, the
    ``[subject]`` keys other than ``height``) so that a read-write round trip
    loses nothing.
    """

    fps: float = 30.0
    subject_height: float | None = None
    obstacles: list[Obstacle] = field(default_factory=list)
    occlusions: list[Occlusion] = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    fps_given: bool = field(default=False, compare=False, repr=False)  # scene.toml had an ``fps`` key


def _int(path, where, x) -> int:
    if isinstance(x, float) and math.isfinite(x) and x == int(x):
        x = int(x)
    if isinstance(x, bool) or not isinstance(x, int):
        raise CaptureError(path, f"{where} must be an integer, got {x!r}"[:200])
    return x


def _vec3(path, where, x) -> tuple[float, float, float]:
    if not isinstance(x, list) or len(x) != 3:
        raise CaptureError(path, f"{where} must be an array of 3 numbers, got {x!r}"[:200])
    a, b, c = (_num(path, f"{where}[{i}]", v) for i, v in enumerate(x))
    return (a, b, c)


def _tables(path, key, x) -> list[dict]:
    if isinstance(x, dict):
        x = [x]
    if not isinstance(x, list) or not all(isinstance(t, dict) for t in x):
        raise CaptureError(path, f"'{key}' must be an array of tables ([[{key}]]), got {x!r}"[:200])
    return x


def read_scene(path: str | os.PathLike, n_frames: int | None = None) -> Scene:
    """Read ``scene.toml``; a missing file gives the defaults (30 fps, nothing else known).

    Args:
        n_frames: when given, occlusion intervals must lie within ``[0, n_frames]``.
    """
    path = Path(path)
    if not path.exists():
        return Scene()
    data = load_toml(path)
    extra = {k: v for k, v in data.items() if k not in ("fps", "subject", "obstacles", "occlusions")}
    fps = _num(path, "fps", data["fps"]) if "fps" in data else 30.0
    if fps <= 0:
        raise CaptureError(path, f"fps must be positive, got {fps}")
    height = None
    if "subject" in data:
        subject = data["subject"]
        if not isinstance(subject, dict):
            raise CaptureError(path, f"'subject' must be a table ([subject]), got {subject!r}"[:200])
        if "height" in subject:
            height = _num(path, "[subject] height", subject["height"])
            if height <= 0:
                raise CaptureError(path, f"[subject] height must be positive, got {height}")
        rest = {k: v for k, v in subject.items() if k != "height"}
        if rest:
            extra["subject"] = rest
    obstacles = []
    for i, t in enumerate(_tables(path, "obstacles", data.get("obstacles", []))):
        where = f"obstacle {i + 1}"
        for key in ("center", "size"):
            if key not in t:
                raise CaptureError(path, f"{where}: missing key '{key}'")
        center = _vec3(path, f"{where} key 'center'", t["center"])
        size = _vec3(path, f"{where} key 'size'", t["size"])
        if min(size) <= 0:
            raise CaptureError(path, f"{where} key 'size' must be positive, got {list(size)}")
        yaw = _num(path, f"{where} key 'yaw'", t.get("yaw", 0.0))
        obstacles.append(Obstacle(center, size, yaw))
    occlusions = []
    for i, t in enumerate(_tables(path, "occlusions", data.get("occlusions", []))):
        where = f"occlusion {i + 1}"
        for key in ("start", "end"):
            if key not in t:
                raise CaptureError(path, f"{where}: missing key '{key}'")
        start = _int(path, f"{where} key 'start'", t["start"])
        end = _int(path, f"{where} key 'end'", t["end"])
        if not 0 <= start < end:
            raise CaptureError(path, f"{where}: needs 0 <= start < end, got start={start}, end={end}")
        if n_frames is not None and end > n_frames:
            raise CaptureError(path, f"{where}: end={end} is past the capture's {n_frames} frames")
        occlusions.append(Occlusion(start, end))
    check_finite(path, data)  # the keys the tracker does not read, too: NaN anywhere is an error
    return Scene(fps, height, obstacles, occlusions, extra, fps_given="fps" in data)


def write_scene(path: str | os.PathLike, scene: Scene) -> None:
    """Write ``scene.toml`` atomically (the ``extra`` keys too)."""
    doc: dict[str, Any] = {"fps": float(scene.fps)}
    for k, v in scene.extra.items():
        if k not in ("fps", "subject", "obstacles", "occlusions"):
            doc[k] = v
    subject = dict(scene.extra.get("subject", {})) if isinstance(scene.extra.get("subject"), dict) else {}
    if scene.subject_height is not None:
        subject = {"height": float(scene.subject_height), **subject}
    if subject:
        doc["subject"] = subject
    if scene.obstacles:
        doc["obstacles"] = [
            {"center": [float(x) for x in o.center], "size": [float(x) for x in o.size], "yaw": float(o.yaw)}
            for o in scene.obstacles
        ]
    if scene.occlusions:
        doc["occlusions"] = [{"start": int(o.start), "end": int(o.end)} for o in scene.occlusions]
    atomic_write_text(path, toml_dumps(doc))
