"""C3D export of joint trajectories (with the ``c3d`` package), for biomechanics tools.

Points are written in millimetres, in the world frame of the capture (Z up),
as floats; a joint unknown in a frame gets the residual -1 that C3D readers
treat as missing.
"""

from __future__ import annotations

import io
import os
import warnings

import numpy as np

from ._io import atomic_write_bytes

__all__ = ["write_c3d"]


def write_c3d(path: str | os.PathLike, names, xyz: np.ndarray, rate: float) -> None:
    """Write ``xyz (F, J, 3)`` metres (NaN unknown) named ``names`` at ``rate`` frames/s to ``path``, atomically."""
    import c3d

    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[-1] != 3 or xyz.shape[1] != len(names):
        raise ValueError(f"xyz must have shape (F, {len(names)}, 3), got {xyz.shape}")
    if not (rate > 0 and np.isfinite(rate)):
        raise ValueError(f"rate must be a positive number, got {rate}")
    writer = c3d.Writer(point_rate=float(rate), point_units="mm  ")
    writer.set_point_labels([str(n) for n in names])
    empty = np.zeros((0, 0), dtype=np.float32)
    for frame in xyz:
        known = np.isfinite(frame).all(-1)
        pts = np.zeros((len(names), 5), dtype=np.float32)
        pts[:, :3] = np.where(known[:, None], frame * 1000.0, 0.0)
        pts[:, 3] = np.where(known, 0.0, -1.0)  # residual: -1 = missing
        writer.add_frames([(pts, empty)])
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # the c3d package warns "No analog data found in file." for every
        # trajectory-only file: what we write on purpose, not a problem
        warnings.filterwarnings("ignore", message="No analog data found", category=UserWarning)
        writer.write(buf)
    atomic_write_bytes(path, buf.getvalue())
