"""Errors of a tracked trajectory against ground truth: 3D (cm), 2D (pixels), recovery after occlusion.

- 3D: the Euclidean distance per joint and frame, in centimetres; mean and
  max over the frames where both are known.
- 2D: ground truth and estimate projected into each camera, the pixel
  distance averaged over the cameras in front of which the true joint lies
  inside the image (the paper's Tables I and II); mean and max over frames.
- Recovery: for each occlusion interval ``[start, end)``, the time from
  ``end`` until the Pelvis error stays under ``threshold`` (10 cm) for
  ``hold`` (5) consecutive frames; ``None`` if that never happens.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .cameras import Cameras

__all__ = ["joint_errors", "pixel_errors", "recovery_times", "summarise", "evaluate"]


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "max": None}
    return {"mean": float(x.mean()), "max": float(x.max())}


def joint_errors(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame 3D errors in cm ``(F, J)`` of ``estimate`` vs ``truth`` (both ``(F, J, 3)`` metres, NaN unknown)."""
    return np.linalg.norm(estimate - truth, axis=-1) * 100.0


def pixel_errors(estimate: np.ndarray, truth: np.ndarray, cameras: Cameras) -> np.ndarray:
    """Per-frame 2D errors in pixels ``(F, J)``, averaged over the cameras that see the true joint."""
    dt = torch.float64
    cams = cameras.to(dtype=dt)
    est = torch.as_tensor(estimate, dtype=dt)
    tru = torch.as_tensor(truth, dtype=dt)
    uv_e, _ = cams.project(torch.nan_to_num(est))
    uv_t, z_t = cams.project(torch.nan_to_num(tru))  # (F, J, V, 2), (F, J, V)
    W, H = cams.size[:, 0], cams.size[:, 1]
    inside = (z_t > 0.1) & (uv_t[..., 0] >= 0) & (uv_t[..., 0] <= W - 1) & (uv_t[..., 1] >= 0) & (uv_t[..., 1] <= H - 1)
    d = (uv_e - uv_t).norm(dim=-1)
    n = inside.sum(-1)
    err = torch.where(n > 0, (d * inside).sum(-1) / n.clamp_min(1), torch.full_like(d[..., 0], float("nan")))
    known = torch.isfinite(est).all(-1) & torch.isfinite(tru).all(-1)
    err = torch.where(known, err, torch.full_like(err, float("nan")))
    return err.numpy()


def recovery_times(pelvis_cm: np.ndarray, occlusions, fps: float, threshold: float = 10.0, hold: int = 5) -> list:
    """Seconds from each occlusion's end until the Pelvis error stays under ``threshold`` for ``hold`` frames."""
    out = []
    ok = np.nan_to_num(pelvis_cm, nan=np.inf) < threshold
    F = len(ok)
    for occ in occlusions:
        start, end = (occ.start, occ.end) if hasattr(occ, "start") else occ
        t = None
        for f in range(int(end), F - hold + 1):
            if ok[f : f + hold].all():
                t = (f - int(end)) / fps
                break
        out.append(t)
    return out


def evaluate(
    estimate: np.ndarray,
    names: list[str],
    truth,
    cameras: Cameras,
    occlusions=(),
    fps: float = 30.0,
) -> dict:
    """The ``metrics.json`` content (without ``fps``/``frames``): joints_cm, pixels, recovery_s.

    Args:
        estimate: ``(F, J, 3)`` tracked joints named ``names``.
        truth: a :class:`~mocap_torch.capture.Trc` with at least ``F`` frames.
    """
    F = estimate.shape[0]
    common = [n for n in names if n in truth.names]
    if not common:
        raise ValueError(f"ground truth has none of the tracked joints {names}; it has {truth.names}")
    e = np.stack([estimate[:, names.index(n)] for n in common], 1)
    t = np.stack([truth.xyz[:F, truth.index(n)] for n in common], 1)
    if t.shape[0] < F:
        t = np.concatenate([t, np.full((F - t.shape[0],) + t.shape[1:], np.nan)], 0)
    cm = joint_errors(e, t)
    px = pixel_errors(e, t, cameras)
    out = {
        "joints_cm": {n: _stats(cm[:, i]) for i, n in enumerate(common)},
        "pixels": {n: _stats(px[:, i]) for i, n in enumerate(common)},
        "recovery_s": recovery_times(cm[:, common.index("Pelvis")], occlusions, fps) if "Pelvis" in common else [],
    }
    out["per_frame"] = {"joints_cm": {n: cm[:, i].tolist() for i, n in enumerate(common)}, "pixels": {n: px[:, i].tolist() for i, n in enumerate(common)}}
    return out


def summarise(metrics: dict, joints=("Pelvis", "LKnee", "LAnkle")) -> str:
    """A short text table of the main errors."""

    def f(x):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"

    lines = [f"{'joint':<10} {'3D cm mean':>11} {'max':>7} {'2D px mean':>11} {'max':>7}"]
    for j in joints:
        c = metrics.get("joints_cm", {}).get(j)
        p = metrics.get("pixels", {}).get(j)
        if c is None:
            continue
        lines.append(f"{j:<10} {f(c['mean']):>11} {f(c['max']):>7} {f(p['mean']):>11} {f(p['max']):>7}")
    rec = metrics.get("recovery_s")
    if rec:
        lines.append("recovery after occlusion (s): " + ", ".join("never" if r is None else f"{r:.2f}" for r in rec))
    if "fps" in metrics:
        steady = metrics.get("fps_steady")
        lines.append(
            f"frames: {metrics.get('frames')}  speed: {metrics['fps']:.1f} frames/s"
            + (f" ({steady:.1f} after the first 10 frames)" if steady else "")
        )
    return "\n".join(lines)
