"""Body proportions for a motion: each bone keeps its direction per frame and gets a new length.

A :class:`~mocap_torch.synth.motion.Motion`'s joints form a tree rooted at the
``Pelvis`` (:data:`PARENT`): hips and shoulders hang from the pelvis and the
base of the neck by half their width, thighs from the hips, shins from the
knees, and so on. :func:`retarget` multiplies each bone's length by its
factor and rebuilds the joints from the root outwards with the bones' own
per-frame directions, so every joint angle is the file's; the pelvis's
horizontal path is scaled by the legs' length ratio, so that strides fit the
new legs (a foot in stance slides no more than it did). What it returns is
both what is drawn and the ground truth.

:func:`segment_lengths` measures a motion's bones (median over frames), the
numbers a body-shape estimate is compared against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PARENT", "Proportions", "retarget", "segment_lengths", "SEGMENTS"]

# child -> parent, in an order where a parent comes before its children
PARENT: dict[str, str] = {
    "LHip": "Pelvis",
    "RHip": "Pelvis",
    "LKnee": "LHip",
    "RKnee": "RHip",
    "LAnkle": "LKnee",
    "RAnkle": "RKnee",
    "LToe": "LAnkle",
    "RToe": "RAnkle",
    "LHeel": "LAnkle",
    "RHeel": "RAnkle",
    "Neck": "Pelvis",
    "Head": "Neck",
    "LShoulder": "Neck",
    "RShoulder": "Neck",
    "LElbow": "LShoulder",
    "RElbow": "RShoulder",
    "LWrist": "LElbow",
    "RWrist": "RElbow",
}

# the bones reported by segment_lengths: name -> (joint pairs averaged over the two sides)
SEGMENTS: dict[str, tuple[tuple[str, str], ...]] = {
    "thigh": (("LHip", "LKnee"), ("RHip", "RKnee")),
    "shin": (("LKnee", "LAnkle"), ("RKnee", "RAnkle")),
    "pelvis_to_neck": (("Pelvis", "Neck"),),
    "hip_width": (("LHip", "RHip"),),
    "shoulder_width": (("LShoulder", "RShoulder"),),
    "upper_arm": (("LShoulder", "LElbow"), ("RShoulder", "RElbow")),
    "forearm": (("LElbow", "LWrist"), ("RElbow", "RWrist")),
    "neck_to_head_top": (("Neck", "Head"),),
}


@dataclass(frozen=True)
class Proportions:
    """Length factors of the bones (1.0: as recorded)."""

    thigh: float = 1.0
    shin: float = 1.0
    torso: float = 1.0  # Pelvis (midpoint of the hips) to Neck (midpoint of the shoulders)
    upper_arm: float = 1.0
    forearm: float = 1.0
    hip_width: float = 1.0
    shoulder_width: float = 1.0

    @property
    def identity(self) -> bool:
        return all(float(v) == 1.0 for v in self.__dict__.values())

    def factor(self, child: str) -> float:
        """The length factor of the bone that ends at ``child``."""
        part = child[1:] if child[:1] in "LR" and child not in ("Neck", "Head") else child
        return {
            "Hip": self.hip_width,
            "Knee": self.thigh,
            "Ankle": self.shin,
            "Neck": self.torso,
            "Shoulder": self.shoulder_width,
            "Elbow": self.upper_arm,
            "Wrist": self.forearm,
        }.get(part, 1.0)


def _median_length(joints: np.ndarray, names: list[str], a: str, b: str) -> float:
    d = joints[:, names.index(a)] - joints[:, names.index(b)]
    n = np.linalg.norm(d, axis=-1)
    n = n[np.isfinite(n)]
    return float(np.median(n)) if n.size else float("nan")


def segment_lengths(names, joints: np.ndarray) -> dict[str, float]:
    """Median over frames of each bone in :data:`SEGMENTS` (metres; two sides averaged), for the joints present."""
    names = list(names)
    out = {}
    for seg, pairs in SEGMENTS.items():
        vals = [_median_length(joints, names, a, b) for a, b in pairs if a in names and b in names]
        if vals:
            out[seg] = float(np.mean(vals))
    return out


def retarget(names, joints: np.ndarray, p: Proportions, root_path: bool = True) -> np.ndarray:
    """Joints ``(F, J, 3)`` named ``names`` with each bone's length times its factor in ``p``.

    Every joint of :data:`PARENT` that is present is rebuilt as its (new) parent plus the
    recorded parent-to-child vector times the bone's factor; the root (``Pelvis``) keeps its
    height, and, with ``root_path``, its horizontal displacement from the first frame is
    scaled by the ratio of the new leg length (thigh + shin) to the recorded one. Joints
    not in :data:`PARENT` keep their offset from the pelvis. Returns a new array.
    """
    names = list(names)
    if "Pelvis" not in names:
        raise ValueError(f"retarget needs a Pelvis joint; joints: {names}")
    old = np.asarray(joints, dtype=np.float64)
    new = old.copy()
    ip = names.index("Pelvis")
    if root_path and (p.thigh != 1.0 or p.shin != 1.0):
        lens = segment_lengths(names, old)
        thigh, shin = lens.get("thigh"), lens.get("shin")
        if thigh and shin:
            ratio = (p.thigh * thigh + p.shin * shin) / (thigh + shin)
            new[:, ip, :2] = old[0, ip, :2] + ratio * (old[:, ip, :2] - old[0, ip, :2])
    done = {"Pelvis"}
    for child, parent in PARENT.items():
        if child in names and parent in names:
            ic, ipar = names.index(child), names.index(parent)
            new[:, ic] = new[:, ipar] + (old[:, ic] - old[:, ipar]) * p.factor(child)
            done.add(child)
    for k, n in enumerate(names):  # anything else rides on the pelvis
        if n not in done:
            new[:, k] = new[:, ip] + (old[:, k] - old[:, ip])
    return new
