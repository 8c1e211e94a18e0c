"""The subject's measured body shape on disk: ``body_shape.json``.

A run with ``body.shape=auto`` writes what it fitted (the factors of the
model's segments and girth, the lengths they give, the frames and the time it
took); ``body.shape=FILE`` reads it back, so a second run of the same subject
reuses the measurement. :func:`head_top` measures the subject's height from
the silhouettes, which the fit starts from.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from ..capture._io import atomic_write_text
from ..observe.hull import grid_box, inside_hull

__all__ = ["write_shape", "read_shape", "head_top"]


def write_shape(path: str | Path, body, frames, objective, seconds: float, height: dict | None = None, girth: dict | None = None) -> dict:
    """Write the body's current shape (factors, lengths) with the fit's frames, objective and time (and ``height``
    and ``girth``, :attr:`~mocap_torch.refine.ShapeFit.height` and ``girth``: what was measured before the fit);
    returns the record."""
    record = {
        "model": body.name,
        "height": body.height,
        "shape": {k: round(v, 5) for k, v in body.shape.items()},
        "lengths_m": {k: round(v, 5) for k, v in body.segment_lengths().items()},
        "frames": [int(f) for f in frames],
        "objective": [float(x) for x in objective],
        "seconds": float(seconds),
    }
    if height:
        record["stature_m"] = dict(height)
    if girth:
        record["girth_area"] = dict(girth)
    atomic_write_text(path, json.dumps(record, indent=2))
    return record


def read_shape(path: str | Path, body) -> dict[str, float]:
    """The shape factors of a ``body_shape.json`` written for the same body model; ValueError (naming the file) otherwise."""
    p = Path(path)
    try:
        record = json.loads(p.read_text())
        shape = {str(k): float(v) for k, v in record["shape"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"{p}: not a body_shape.json ({type(e).__name__}: {e})") from None
    if record.get("model") != body.name:
        raise ValueError(f"{p}: a shape of the {record.get('model')!r} model, not of {body.name!r}")
    try:
        body._shape_vector(shape)  # the same checks set_shape makes, with the file named
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None
    return shape


@torch.no_grad()
def head_top(maps, xy, radius: float = 0.6, step: float = 0.02, dz: float = 0.01, top: float = 2.6, min_points: int = 3) -> float | None:
    """The height (m above the floor) of the top of the visual hull in a column around ``xy``, or None.

    ``maps``: a frame's :class:`~mocap_torch.scores.FrameMaps`; ``xy``: the
    subject's place on the floor (the estimate's pelvis). The result is the
    highest level of the column (``radius`` around ``xy``, points ``step``
    apart across and ``dz`` up) with ``min_points`` points in the visual hull
    (:func:`~mocap_torch.observe.hull.inside_hull`), found
    on a grid three times coarser first and then finely around its top. A
    standing or walking subject's hull tops out at the head; carved by cameras
    looking down on it, it reached 0-7 cm above the stated heights of the
    accuracy suite's scenes.
    """
    coarse = _hull_top(maps, xy, radius, 3 * step, 3 * dz, 3 * dz, top, 1)
    if coarse is None:
        return None
    return _hull_top(maps, xy, radius, step, dz, max(dz, coarse - 6 * dz), coarse + 6 * dz, min_points)


def _hull_top(maps, xy, radius, step, dz, z0, z1, min_points):
    box = grid_box(maps, xy, radius, step, z0, z1, dz)  # (A, A, L, 3)
    count = inside_hull(maps, box.reshape(-1, 3)).reshape(box.shape[:3]).sum((0, 1))  # points per level
    levels = torch.nonzero(count >= min_points)
    return float(box[0, 0, levels.max(), 2]) if levels.numel() else None
