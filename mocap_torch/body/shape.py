"""The subject's measured body shape on disk: ``body_shape.json``.

A run with ``body.shape=auto`` writes what it fitted (the factors of the
model's segments and girth, the lengths they give, the frames and the time it
took); ``body.shape=FILE`` reads it back, so a second run of the same subject
reuses the measurement.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..capture._io import atomic_write_text

__all__ = ["write_shape", "read_shape"]


def write_shape(path: str | Path, body, frames, objective, seconds: float) -> dict:
    """Write the body's current shape (factors, lengths) with the fit's frames, objective and time; returns the record."""
    record = {
        "model": body.name,
        "height": body.height,
        "shape": {k: round(v, 5) for k, v in body.shape.items()},
        "lengths_m": {k: round(v, 5) for k, v in body.segment_lengths().items()},
        "frames": [int(f) for f in frames],
        "objective": [float(x) for x in objective],
        "seconds": float(seconds),
    }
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
