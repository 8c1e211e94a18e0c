"""Plots people would rather look at than read: the tracking error over time."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only: no display needed, none opened
import matplotlib.pyplot as plt  # noqa: E402

from ..capture._io import atomic_write  # noqa: E402

__all__ = ["plot_errors"]


def plot_errors(path: str | Path, per_frame: dict, occlusions, fps: float, joints=("Pelvis", "LKnee", "LAnkle")) -> None:
    """``error_over_time.png``: the 3D error of ``joints`` over time, the occlusion intervals shaded, written atomically."""
    fig, ax = plt.subplots(figsize=(9, 3.6))
    for name in joints:
        if name in per_frame["joints_cm"]:
            e = np.asarray(per_frame["joints_cm"][name])
            ax.plot(np.arange(len(e)) / fps, e, label=name, lw=1.2)
    for a, b in occlusions:
        ax.axvspan(a / fps, b / fps, color="grey", alpha=0.3, lw=0)
    ax.axhline(10.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("3D error (cm)")
    ax.set_title("Tracking error over time (grey: occlusion intervals)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    try:
        atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    finally:
        plt.close(fig)
