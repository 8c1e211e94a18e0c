"""The run's tables: ``states.csv`` (per frame: pose, fit, flags), ``errors.csv`` (per frame and joint), JSON files.

Every file is written atomically (a temporary file, then a rename).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..capture._io import atomic_write_csv, atomic_write_text

__all__ = ["write_json", "write_states", "write_errors", "STATES_HEADER"]

STATES_HEADER = ("fit", "ess", "cameras_seeing", "reinitialised", "turned", "cameras_skipped", "flag")


def write_json(path: str | Path, data) -> None:
    """Write ``data`` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(data, indent=2))


def write_states(path: str | Path, dof_names: Sequence[str], frames, fps: float) -> None:
    """``states.csv``: per tracked frame (:class:`~mocap_torch.tracker.TrackedFrame`) its time, pose and flags."""
    header = ["frame", "time", *dof_names, *STATES_HEADER]
    rows = [
        [f.index, f"{f.index / fps:.6f}", *(f"{x:.6f}" for x in f.pose.double().tolist()), f"{f.fit:.4f}", f"{f.ess:.2f}",
         f.seen, int(f.reinitialised), int(f.turned), "+".join(f.cameras_skipped), f.flag]
        for f in frames
    ]  # fmt: skip
    atomic_write_csv(path, [header, *rows])


def write_errors(path: str | Path, per_frame: dict, start: int) -> None:
    """``errors.csv``: per frame the 3D error (cm) and 2D error (pixels) of each joint (``metrics.evaluate``'s ``per_frame``)."""
    names = list(per_frame["joints_cm"])
    F = len(per_frame["joints_cm"][names[0]])
    header = ["frame", *(f"{n}_cm" for n in names), *(f"{n}_px" for n in names)]
    rows = [
        [start + i, *(f"{per_frame['joints_cm'][n][i]:.3f}" for n in names), *(f"{per_frame['pixels'][n][i]:.3f}" for n in names)]
        for i in range(F)
    ]
    atomic_write_csv(path, [header, *rows])
