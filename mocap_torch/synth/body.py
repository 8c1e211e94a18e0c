"""The drawn subject: joints to tapered capsules (round cones) and spheres, with materials.

The shape is the scene's own (``BodyConfig``: height, girth, proportions),
independent of any tracker body model. Round cone ``k`` joins the spheres
``(a_k, ra_k)`` and ``(b_k, rb_k)``; materials index :data:`MATERIALS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import BodyConfig
from .motion import Motion

__all__ = ["MATERIALS", "Primitives", "body_primitives"]

MATERIALS = ("skin", "shirt", "trousers", "shoes", "head")
SKIN, SHIRT, TROUSERS, SHOES, HEAD = range(5)


@dataclass(frozen=True)
class Primitives:
    """One frame's subject.

    Attributes:
        a, b: round-cone end centres ``(M, 3)``; ra, rb: their radii ``(M,)``.
        cone_material: ``(M,)`` int; cone_ref: a unit vector per cone, perpendicular to
            its axis, where its texture's angle is 0 ``(M, 3)``; cone_torso: ``(M,)`` bool,
            cones textured in torso coordinates (stripes along the spine).
        centres, radii, sphere_material: spheres ``(S, 3)``, ``(S,)``, ``(S,)``;
            sphere_up, sphere_fwd ``(S, 3)``: the head's up and facing directions.
        pelvis, spine: torso texture frame: origin ``(3,)`` and unit spine direction ``(3,)``.
        left: the subject's left ``(3,)`` (unit, horizontal).
    """

    a: np.ndarray
    b: np.ndarray
    ra: np.ndarray
    rb: np.ndarray
    cone_material: np.ndarray
    cone_ref: np.ndarray
    cone_torso: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    sphere_material: np.ndarray
    sphere_up: np.ndarray
    sphere_fwd: np.ndarray
    pelvis: np.ndarray
    spine: np.ndarray
    left: np.ndarray

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Every sphere of the subject (cone ends and spheres): centres ``(N, 3)``, radii ``(N,)``."""
        return (
            np.concatenate([self.a, self.b, self.centres]),
            np.concatenate([self.ra, self.rb, self.radii]),
        )


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def _perp(ref: np.ndarray, axis: np.ndarray) -> np.ndarray:
    r = ref - axis * np.dot(ref, axis)
    if np.linalg.norm(r) < 1e-6:
        r = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0.0, 0.0])
    return _unit(r)


def body_primitives(motion: Motion, frame: int, body: BodyConfig) -> Primitives:
    """The subject's primitives at ``frame`` of ``motion``, drawn with ``body``'s girth."""
    J = {n: motion.joints[frame, i] for i, n in enumerate(motion.names)}
    H = motion.height
    s = body.girth * H / 1.75  # radius scale
    L = H / 1.75  # length scale
    up = np.array([0.0, 0.0, 1.0])
    left = J["LHip"] - J["RHip"]
    left = _unit(np.array([left[0], left[1], 0.0]))
    fwd = np.cross(left, up)
    spine = _unit(J["Neck"] - J["Pelvis"])

    cones: list[tuple] = []  # (a, b, ra, rb, material, ref, torso)

    def cone(a, b, ra, rb, mat, torso=False):
        cones.append((np.asarray(a, float), np.asarray(b, float), ra * s, rb * s, mat, torso))

    feet = {}
    for side in "LR":
        hip, knee, ankle = J[side + "Hip"], J[side + "Knee"], J[side + "Ankle"]
        cone(hip, knee, 0.078, 0.056, 2)
        cone(knee, ankle, 0.053, 0.038, 2)
        if side + "Heel" in J:
            heel, toe = J[side + "Heel"], J[side + "Toe"]
        else:  # from the BVH: toe point known (or not), heel made up
            toe = J.get(side + "Toe")
            if toe is None:
                toe = ankle + fwd * 0.13 * L - up * 0.04 * L
            d = toe - ankle
            heel = ankle - 0.3 * np.array([d[0], d[1], 0.0]) - up * 0.035 * L
        feet[side] = (heel, toe)
        cone(heel, toe, 0.036, 0.03, 3)
    pelvis, neck = J["Pelvis"], J["Neck"]
    half_hips = 0.5 * (J["LHip"] - J["RHip"])
    cone(pelvis + half_hips * 0.75 + spine * 0.03 * L, pelvis - half_hips * 0.75 + spine * 0.03 * L, 0.105, 0.105, 2, True)
    chest = neck - spine * 0.14 * L
    half_sh = 0.5 * (J["LShoulder"] - J["RShoulder"])
    cone(pelvis + spine * 0.07 * L, chest, 0.115, 0.12, 1, True)
    cone(chest + half_sh * 0.45, chest - half_sh * 0.45, 0.11, 0.11, 1, True)
    cone(J["LShoulder"] - spine * 0.02 * L, J["RShoulder"] - spine * 0.02 * L, 0.058, 0.058, 1, True)
    head_top = J["Head"]
    head_up = _unit(head_top - neck)
    r_head = 0.1 * s * body.head_scale
    head_c = head_top - head_up * r_head
    cone(neck - spine * 0.02 * L, neck + (head_c - neck) * 0.55, 0.052, 0.048, 0)
    for side in "LR":
        sh, el, wr = J[side + "Shoulder"], J[side + "Elbow"], J[side + "Wrist"]
        cone(sh, el, 0.05, 0.04, 1)
        cone(el, wr, 0.038, 0.03, 1)
    spheres = [(head_c, r_head, 4)]
    for side in "LR":
        el, wr = J[side + "Elbow"], J[side + "Wrist"]
        spheres.append((wr + _unit(wr - el) * 0.045 * L, 0.042 * s, 0))

    a = np.stack([c[0] for c in cones])
    b = np.stack([c[1] for c in cones])
    ra = np.array([c[2] for c in cones])
    rb = np.array([c[3] for c in cones])
    # keep the feet (and anything else) above the floor
    a[:, 2] = np.maximum(a[:, 2], ra + 1e-3)
    b[:, 2] = np.maximum(b[:, 2], rb + 1e-3)
    ref = np.stack([_perp(left, _unit(c[1] - c[0])) for c in cones])
    face_fwd = _unit(fwd - head_up * np.dot(fwd, head_up))
    return Primitives(
        a=a,
        b=b,
        ra=ra,
        rb=rb,
        cone_material=np.array([c[4] for c in cones]),
        cone_ref=ref,
        cone_torso=np.array([c[5] for c in cones]),
        centres=np.stack([p[0] for p in spheres]),
        radii=np.array([p[1] for p in spheres]),
        sphere_material=np.array([p[2] for p in spheres]),
        sphere_up=np.stack([head_up] * len(spheres)),
        sphere_fwd=np.stack([face_fwd] * len(spheres)),
        pelvis=pelvis,
        spine=spine,
        left=left,
    )
