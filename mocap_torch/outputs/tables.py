"""The run's tables: ``states.csv`` (per frame: pose, fit, flags), ``errors.csv`` and ``uncertainty.csv`` (per frame and joint), JSON files.

Every file is written atomically (a temporary file, then a rename).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from ..capture._io import atomic_write_csv, atomic_write_text

__all__ = ["write_json", "write_states", "write_errors", "write_uncertainty", "STATES_HEADER", "STATES_EXTRA"]

STATES_HEADER = ("fit", "ess", "cameras_seeing", "reinitialised", "turned", "cameras_skipped", "flag")
# after those, in this order: the mean and the max over the joints of the particles' spread (cm, uncertainty.csv
# per joint), the joint with the max, and what trajectory.trc holds at the frame (smoothed | raw | empty)
STATES_EXTRA = ("spread_cm", "spread_max_cm", "spread_max_joint", "trajectory")


def _spread_cells(f, joint_names) -> list[str]:
    s = getattr(f, "spread_cm", None)
    if s is None or not len(joint_names):
        return ["", "", ""]
    s = s.double()
    k = int(s.argmax())
    return [f"{float(s.mean()):.3f}", f"{float(s[k]):.3f}", joint_names[k]]


def write_json(path: str | Path, data) -> None:
    """Write ``data`` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(data, indent=2))


def write_states(path: str | Path, dof_names: Sequence[str], frames, fps: float, joint_names: Sequence[str] = (), trajectory: Sequence[str] | None = None) -> None:
    """``states.csv``: per tracked frame (:class:`~mocap_torch.tracker.TrackedFrame`) its time, pose and flags,
    then :data:`STATES_EXTRA`: the spread over ``joint_names`` and ``trajectory`` (per frame; ``raw`` if None)."""
    header = ["frame", "time", *dof_names, *STATES_HEADER, *STATES_EXTRA]
    traj = ["raw"] * len(frames) if trajectory is None else list(trajectory)
    rows = [
        [f.index, f"{f.index / fps:.6f}", *(f"{x:.6f}" for x in f.pose.double().tolist()), f"{f.fit:.4f}", f"{f.ess:.2f}",
         f.seen, int(f.reinitialised), int(f.turned), "+".join(f.cameras_skipped), f.flag, *_spread_cells(f, list(joint_names)), t]
        for f, t in zip(frames, traj)
    ]  # fmt: skip
    atomic_write_csv(path, [header, *rows])


def write_uncertainty(path: str | Path, joint_names: Sequence[str], frames, fps: float) -> None:
    """``uncertainty.csv``: per tracked frame its time and each joint's spread ``<joint>_cm`` (the weighted standard
    deviation of the particles' joint positions, :func:`~mocap_torch.uncertainty.joint_spread`); empty where unknown."""
    header = ["frame", "time", *(f"{n}_cm" for n in joint_names)]
    rows = []
    for f in frames:
        s = getattr(f, "spread_cm", None)
        cells = [""] * len(joint_names) if s is None else [f"{x:.3f}" for x in s.double().tolist()]
        rows.append([f.index, f"{f.index / fps:.6f}", *cells])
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
