"""Plots people would rather look at than read: the tracking error over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..capture._io import atomic_write

__all__ = ["plot_errors"]


def plot_errors(path: str | Path, per_frame: dict, occlusions, fps: float, joints=("Pelvis", "LKnee", "LAnkle")) -> None:
    """``error_over_time.png``: the 3D error of ``joints`` over time, the occlusion intervals shaded, written atomically.

    matplotlib is imported here, not with the package (0.4-0.6 s of every ``mocap-track`` command's start on our
    2-core machines, and a run without ground truth draws no plot), and its figure is drawn without pyplot:
    no backend is chosen for the process, and a notebook that runs a tracking keeps its own."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.6))
    ax = fig.subplots()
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
    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
