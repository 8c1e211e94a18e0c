"""Articulated body models: URDF kinematics, tapered-capsule parts, limits, the factor tree.

A model is a URDF file (``mocap_torch/body/urdf/<name>.urdf``, see
:mod:`mocap_torch.body.urdf_gen`) loaded with pytorch-kinematics. The chain is
flattened once into index tensors; forward kinematics is then one batched
pass over all particles with no per-particle Python: poses ``(P, D)`` ->
link frames ``(P, F, 3, 3)``, ``(P, F, 3)`` -> joints ``(P, J, 3)`` and part
axes ``(P, L, 2, 3)``. pytorch-kinematics' own ``forward_kinematics`` is the
reference it is tested against.

Frames and units follow :mod:`mocap_torch.cameras` (world Z up, metres).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import torch

from .urdf_gen import REFERENCE_HEIGHT, URDF_DIR

__all__ = ["BodyModel", "Factor", "Kinematics", "load_body", "BODY_MODELS", "JOINT_NAMES", "SEGMENT_JOINTS"]

# The spec's joint table (dataset-format.md), in its order.
JOINT_NAMES = (
    "Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck", "Head",
    "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist",
)  # fmt: skip

BODY_MODELS = ("paper8", "full")

# the segments measured between the spec's joints (the left side where there are two)
SEGMENT_JOINTS = {
    "thigh": ("LHip", "LKnee"),
    "shin": ("LKnee", "LAnkle"),
    "trunk": ("Pelvis", "Neck"),
    "hip_width": ("LHip", "RHip"),
    "head": ("Neck", "Head"),
    "shoulder_width": ("LShoulder", "RShoulder"),
    "upper_arm": ("LShoulder", "LElbow"),
    "forearm": ("LElbow", "LWrist"),
}


def _floats(s: str) -> tuple[float, ...]:
    return tuple(float(x) for x in s.split())


@dataclass(frozen=True)
class Factor:
    """One factor of the kinematic tree: the degrees of freedom that move a group of parts.

    Attributes:
        name: the factor's name (its link).
        dofs: indices into the pose vector ``(D,)``.
        parts: indices of the parts this factor places.
        parent: index of the parent factor, -1 for the root (torso).
        cumulative_parts: the parts of this factor and of every factor before it
            in tree order: what a partial-body score sees.
    """

    name: str
    dofs: tuple[int, ...]
    parts: tuple[int, ...]
    parent: int
    cumulative_parts: tuple[int, ...]


@dataclass(frozen=True)
class Kinematics:
    """Result of :meth:`BodyModel.forward`.

    Attributes:
        joints: spec joints ``(P, J, 3)`` in :attr:`BodyModel.joint_names` order.
        axes: part axis end points ``(P, L, 2, 3)`` (start, end).
        radii: part radii ``(L, 2)`` at start and end (metres).
        rotations: link rotations ``(P, F, 3, 3)``; ``translations`` ``(P, F, 3)``.
    """

    joints: torch.Tensor
    axes: torch.Tensor
    radii: torch.Tensor
    rotations: torch.Tensor
    translations: torch.Tensor

    def part_transforms(self, model: "BodyModel") -> torch.Tensor:
        """Part frames ``(P, L, 4, 4)`` (the transform of each part's link)."""
        R = self.rotations[:, model.part_link]
        t = self.translations[:, model.part_link]
        T = torch.zeros(*R.shape[:-2], 4, 4, dtype=R.dtype, device=R.device)
        T[..., :3, :3] = R
        T[..., :3, 3] = t
        T[..., 3, 3] = 1.0
        return T


def _mm(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Batched small matrix products: ``@`` in eager mode, broadcast products under torch.compile (they fuse; bmm does not)."""
    if torch.compiler.is_compiling():
        return (A[..., :, :, None] * B[..., None, :, :]).sum(-2)
    return A @ B


def _take(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[:, index]``. Where no gradient flows, eager, as ``index_select`` (the same values; on the CPU
    indexing along the second dimension took 4-7 times as long, most of a forward kinematics pass over
    a filter's particles); where one does, or under torch.compile, as indexing, so that the backward
    passes and the traced graphs are the ones they were."""
    if torch.compiler.is_compiling() or (torch.is_grad_enabled() and x.requires_grad):
        return x[:, index]
    return x.index_select(1, index)


class BodyModel:
    """A body model: kinematic chain, parts, markers, limits, speeds and factor tree.

    Args:
        name: ``"paper8"`` or ``"full"``, or a path to a URDF file of the same form.
        height: the subject's height in metres; lengths and radii are scaled by
            ``height / 1.75``. ``None`` keeps the reference size.
        shape: the subject's proportions on top of that: a length factor per
            segment the URDF declares (``<mocap_segment>``: ``trunk``, ``thigh``,
            ``shin``, ...) and ``girth`` for every radius; 1 where not given
            (:attr:`shape_names` lists them). See :meth:`set_shape`.
        dtype, device: of every tensor the model returns.
    """

    def __init__(self, name: str | Path = "paper8", height: float | None = None, dtype=torch.float32, device=None, shape: Mapping[str, float] | None = None):
        import pytorch_kinematics as pk

        path = Path(name) if str(name).endswith(".urdf") else URDF_DIR / f"{name}.urdf"
        if not path.is_file():
            raise ValueError(f"unknown body model {name!r}: choose one of {list(BODY_MODELS)} or a .urdf path")
        text = path.read_text()
        self.name = path.stem
        self.path = path
        if height is not None and not (math.isfinite(height) and 0.5 < height < 2.6):
            raise ValueError(f"subject height must be between 0.5 and 2.6 m, got {height}")
        self.height = float(height) if height is not None else REFERENCE_HEIGHT
        self.scale = self.height / REFERENCE_HEIGHT
        self.dtype = dtype
        self.device = torch.device(device) if device is not None else torch.device("cpu")

        root = ET.fromstring(text)
        capsules = [e.attrib for e in root.findall("mocap_capsule")]
        markers = [e.attrib for e in root.findall("mocap_marker")]
        segments = [e.attrib for e in root.findall("mocap_segment")]
        std = re.sub(r"\s*<mocap_\w+[^>]*/>", "", text)
        self.chain = pk.build_chain_from_urdf(std.encode())

        # ---- flatten the tree: frames in depth-first order, parents first
        self.dof_names: tuple[str, ...] = tuple(self.chain.get_joint_parameter_names())
        frames: list = []

        def walk(frame, parent):
            frames.append((frame, parent))
            me = len(frames) - 1
            for c in frame.children:
                walk(c, me)

        walk(self.chain._root, -1)
        self.frame_names = tuple(f.name.strip() for f, _ in frames)
        self._parent = [p for _, p in frames]
        offs, self._kind, self._dof, axes = [], [], [], []
        for f, _ in frames:
            T = torch.eye(4, dtype=torch.float64)
            if f.link.offset is not None:
                T = T @ f.link.offset.get_matrix()[0].double()
            if f.joint.offset is not None:
                T = T @ f.joint.offset.get_matrix()[0].double()
            offs.append(T)
            self._kind.append(f.joint.joint_type)
            self._dof.append(self.dof_names.index(f.joint.name) if f.joint.joint_type != "fixed" else -1)
            axes.append(f.joint.axis.double())
        offs = torch.stack(offs)
        self._off_R = offs[:, :3, :3]
        self._off_t_ref = offs[:, :3, 3]
        self._axes = torch.stack(axes)
        fidx = {n: i for i, n in enumerate(self.frame_names)}

        # ---- limits and speeds (per second) from the URDF
        lo, hi = self.chain.get_joint_limits()
        _, vel = self.chain.get_joint_velocity_limits()
        self._lower = torch.tensor(lo, dtype=torch.float64)
        self._upper = torch.tensor(hi, dtype=torch.float64)
        self._speed = torch.tensor(vel, dtype=torch.float64)
        prismatic = torch.tensor([self._kind[self._dof_frame(d)] == "prismatic" for d in range(self.D)])
        self.is_prismatic = prismatic

        # ---- parts and markers
        self.part_names = tuple(c["name"] for c in capsules)
        self.part_link = torch.tensor([fidx[c["link"]] for c in capsules], dtype=torch.long)
        self._part_pts_ref = torch.tensor([[_floats(c["start"]), _floats(c["end"])] for c in capsules], dtype=torch.float64)
        self._radii_ref = torch.tensor([[float(c["radius_start"]), float(c["radius_end"])] for c in capsules], dtype=torch.float64)
        order = {n: i for i, n in enumerate(JOINT_NAMES)}
        markers = sorted(markers, key=lambda m: order.get(m["name"], len(order)))
        self.joint_names = tuple(m["name"] for m in markers)
        self.marker_link = torch.tensor([fidx[m["link"]] for m in markers], dtype=torch.long)
        self._marker_ref = torch.tensor([_floats(m["xyz"]) for m in markers], dtype=torch.float64)

        # ---- segments: which factor of the shape multiplies each length, per axis of each link frame
        self.shape_names: tuple[str, ...] = (*dict.fromkeys(e["name"] for e in segments), "girth")
        link_axis = {}
        for e in segments:
            axis = "xyz".index(e["axis"])
            for link in e["links"].split():
                link_axis[(fidx[link], axis)] = self.shape_names.index(e["name"])
        one = len(self.shape_names)  # the constant 1 appended to the factors
        of = lambda link: [link_axis.get((link, a), one) for a in range(3)]  # noqa: E731
        self._off_seg = torch.tensor([of(p) if p >= 0 else [one] * 3 for p in self._parent], dtype=torch.long)
        self._pts_seg = torch.tensor([of(int(link)) for link in self.part_link], dtype=torch.long)
        self._marker_seg = torch.tensor([of(int(link)) for link in self.marker_link], dtype=torch.long)
        self._shape = torch.ones(len(self.shape_names), dtype=torch.float64)
        if shape:
            self._shape = self._shape_vector(shape)

        self.heading_dof = self.dof_names.index("heading")
        self.position_dofs = tuple(self.dof_names.index(n) for n in ("tx", "ty", "tz"))
        self.factors = self._factor_tree(fidx)
        self._cast()

    # ------------------------------------------------------------ structure
    def _dof_frame(self, d: int) -> int:
        return self._dof.index(d)

    def _factor_tree(self, fidx) -> tuple[Factor, ...]:
        part_links = sorted(set(self.part_link.tolist()))
        # nearest ancestor link that carries parts, and the dofs on the way there
        groups = {}
        for link in part_links:
            dofs, f = [], link
            while True:
                if self._dof[f] >= 0:
                    dofs.append(self._dof[f])
                f = self._parent[f]
                if f < 0 or f in part_links:
                    break
            groups[link] = (f if f >= 0 else -1, tuple(sorted(dofs)))
        # a link fixed to its part-carrying ancestor (no dofs between) belongs to that ancestor's factor
        owner = {}
        for link in part_links:  # parents come first: frames are in depth-first order
            parent, dofs = groups[link]
            owner[link] = owner[parent] if (not dofs and parent >= 0) else link
        heads = [link for link in part_links if owner[link] == link]
        # tree order: breadth first from the root factor
        ordered, queue = [], [link for link in heads if groups[link][0] == -1]
        while queue:
            link = queue.pop(0)
            ordered.append(link)
            queue += [g for g in heads if groups[g][0] >= 0 and owner[groups[g][0]] == link]
        index = {link: i for i, link in enumerate(ordered)}
        factors, seen = [], []
        for link in ordered:
            parent, dofs = groups[link]
            parts = tuple(i for i, pl in enumerate(self.part_link.tolist()) if owner[pl] == link)
            seen += parts
            factors.append(
                Factor(self.frame_names[link], dofs, parts, index[owner[parent]] if parent >= 0 else -1, tuple(sorted(seen)))
            )
        all_dofs = sorted(d for f in factors for d in f.dofs)
        if all_dofs != list(range(self.D)):
            raise ValueError(f"{self.path}: every degree of freedom must move a part; got factors {factors}")
        return tuple(factors)

    def _cast(self) -> None:
        dd = dict(dtype=self.dtype, device=self.device)
        self.off_R = self._off_R.to(**dd)
        self.axes_dof = self._axes.to(**dd)
        self.lower = self._lower.to(**dd)
        self.upper = self._upper.to(**dd)
        self.speed = self._speed.to(**dd)
        self.part_link = self.part_link.to(self.device)
        self.marker_link = self.marker_link.to(self.device)
        for k in ("_off_seg", "_pts_seg", "_marker_seg"):
            setattr(self, k, getattr(self, k).to(self.device))
        self.off_t, self.part_pts, self.radii, self.marker_pts = self.geometry(self._shape.to(**dd))
        self._flatten()
        self._standing = self._standing_height()

    def stature(self) -> float:
        """The body's height standing straight (m): from its soles to the top of its head, as a person is measured."""
        kin = self.forward(torch.zeros(1, self.D, dtype=self.dtype, device=self.device))
        z, r = kin.axes[0, :, :, 2], kin.radii
        return float((z + r).max() - (z - r).min())

    def _standing_height(self) -> float:
        kin = self.forward(torch.zeros(1, self.D, dtype=self.dtype, device=self.device))
        return -float((kin.axes[0, :, :, 2] - kin.radii).min())

    def geometry(self, shape: torch.Tensor):
        """The lengths of a shape ``(K,)`` (factors in :attr:`shape_names` order), differentiably.

        Returns ``(off_t (F, 3), part_pts (L, 2, 3), radii (L, 2), marker_pts (M, 3))``:
        the reference table scaled by the height, each length along a
        segment's axis times its factor, each radius times ``girth``.
        """
        dd = dict(dtype=shape.dtype, device=shape.device)
        table = torch.cat([shape, shape.new_ones(1)]) * self.scale  # the last: lengths no segment claims
        off_t = self._off_t_ref.to(**dd) * table[self._off_seg]
        pts = self._part_pts_ref.to(**dd) * table[self._pts_seg][:, None, :]
        radii = self._radii_ref.to(**dd) * (self.scale * shape[self.shape_names.index("girth")])
        markers = self._marker_ref.to(**dd) * table[self._marker_seg]
        return off_t, pts, radii, markers

    def _shape_vector(self, shape: Mapping[str, float]) -> torch.Tensor:
        unknown = sorted(set(shape) - set(self.shape_names))
        if unknown:
            raise ValueError(f"unknown body segments {unknown}: the {self.name} model has {list(self.shape_names)}")
        vals = [float(shape.get(n, 1.0)) for n in self.shape_names]
        if not all(math.isfinite(v) and 0.5 <= v <= 2.0 for v in vals):
            raise ValueError(f"body shape factors must be between 0.5 and 2, got {dict(zip(self.shape_names, vals))}")
        return torch.tensor(vals, dtype=torch.float64)

    @property
    def shape(self) -> dict[str, float]:
        """The subject's proportions: a factor per name of :attr:`shape_names` (1: the reference table scaled by the height)."""
        return {n: float(v) for n, v in zip(self.shape_names, self._shape.tolist())}

    def set_shape(self, shape: Mapping[str, float]) -> "BodyModel":
        """Take the subject's proportions ``{segment: factor}`` (unnamed segments 1); returns self.

        In place, into the same tensors, so that whatever holds them (a
        compiled likelihood) sees the new lengths.
        """
        self._shape = self._shape_vector(shape)
        new = self.geometry(self._shape.to(dtype=self.dtype, device=self.device))
        for old, value in zip((self.off_t, self.part_pts, self.radii, self.marker_pts), new):
            old.copy_(value)
        self._standing = self._standing_height()
        return self

    def segment_lengths(self, shape: torch.Tensor | None = None) -> dict[str, float]:
        """The model's segment lengths (m) between the spec's joints, standing straight: thigh, shin, trunk, ...

        The pairs of :data:`SEGMENT_JOINTS` whose joints the model reports.
        """
        j = self.forward(torch.zeros(1, self.D, dtype=self.dtype, device=self.device), shape=shape).joints[0]
        out = {}
        for name, (a, b) in SEGMENT_JOINTS.items():
            if a in self.joint_names and b in self.joint_names:
                out[name] = float((j[self.joint_names.index(a)] - j[self.joint_names.index(b)]).norm())
        return out

    def _flatten(self) -> None:
        """Index tensors for the level-by-level forward kinematics."""
        dev, dt = self.device, self.dtype
        Fn = len(self._parent)
        rev = [f for f in range(Fn) if self._kind[f] in ("revolute", "continuous")]
        pris = [f for f in range(Fn) if self._kind[f] == "prismatic"]
        L = lambda x: torch.tensor(x, dtype=torch.long, device=dev)  # noqa: E731
        self._rev_frame, self._rev_dof = L(rev), L([self._dof[f] for f in rev])
        self._pris_frame, self._pris_dof = L(pris), L([self._dof[f] for f in pris])
        ax = self._axes[rev].to(dtype=dt, device=dev)
        x, y, z = ax.unbind(-1)
        zero = torch.zeros_like(x)
        K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(-1, 3, 3)
        self._rev_I = torch.eye(3, dtype=dt, device=dev).expand(len(rev), 3, 3)
        self._rev_K, self._rev_KK = K, K @ K
        self._pris_dir = (self.off_R[self._pris_frame] @ self._axes[pris].to(dtype=dt, device=dev)[..., None])[..., 0]
        # where each frame's local rotation / translation sits in the concatenations
        loc = list(range(Fn))
        for i, f in enumerate(rev):
            loc[f] = Fn + i
        tloc = list(range(Fn))
        for i, f in enumerate(pris):
            tloc[f] = Fn + i
        self._loc_index, self._tloc_index = L(loc), L(tloc)
        depth = [0] * Fn
        for f in range(Fn):
            depth[f] = 0 if self._parent[f] < 0 else depth[self._parent[f]] + 1
        levels = [[f for f in range(Fn) if depth[f] == d] for d in range(max(depth) + 1)]
        pos, within = {}, {}
        for lvl in levels:
            for i, f in enumerate(lvl):
                pos[f] = len(pos)
                within[f] = i
        self._levels = [L(lvl) for lvl in levels]
        self._level_parent = [L([within[self._parent[f]] if self._parent[f] >= 0 else 0 for f in lvl]) for lvl in levels]
        self._frame_order = L([pos[f] for f in range(Fn)])

    def to(self, device=None, dtype=None) -> "BodyModel":
        """Move (in place) to ``device`` / ``dtype``; returns self."""
        if device is not None:
            self.device = torch.device(device)
        if dtype is not None:
            self.dtype = dtype
        self._cast()
        return self

    @property
    def D(self) -> int:
        """Number of degrees of freedom."""
        return len(self.dof_names)

    @property
    def L(self) -> int:
        """Number of parts."""
        return len(self.part_names)

    @property
    def J(self) -> int:
        """Number of joints reported (the spec's joints the model has)."""
        return len(self.joint_names)

    def __repr__(self) -> str:
        return f"BodyModel({self.name!r}, height={self.height:.3f}, D={self.D}, parts={self.L}, joints={self.J})"

    # ------------------------------------------------------------ poses
    def zero_pose(self, n: int = 1) -> torch.Tensor:
        """``(n, D)``: standing upright at the origin, pelvis at its standing height, facing +x."""
        q = torch.zeros(n, self.D, dtype=self.dtype, device=self.device)
        q[:, self.position_dofs[2]] = self.standing_height
        return q

    @property
    def standing_height(self) -> float:
        """Pelvis height above the floor when standing straight (m): the height that puts the
        lowest point of the parts (a capsule's end minus its radius) on the floor in the zero pose."""
        return self._standing

    def stances(self) -> torch.Tensor:
        """A few leg configurations ``(S, D)`` to add to the zero pose when searching for the subject.

        Standing, then the left or the right leg forward (hips flexed by +-0.35
        rad, the rear knee bent 0.3 rad), for the models whose degrees of
        freedom follow :mod:`~mocap_torch.body.urdf_gen`'s names
        (``lhip_flex``, ``rhip_flex``, ``lknee``, ``rknee``); standing only otherwise.
        """
        names = self.dof_names
        out = [torch.zeros(self.D)]
        for sign in (1.0, -1.0):
            d = torch.zeros(self.D)
            if "lhip_flex" in names and "rhip_flex" in names:
                d[names.index("lhip_flex")] = 0.35 * sign
                d[names.index("rhip_flex")] = -0.35 * sign
            if "lknee" in names and "rknee" in names:
                d[names.index("lknee" if sign < 0 else "rknee")] = 0.3
            out.append(d)
        out = torch.unique_consecutive(torch.stack(out), dim=0)
        return out.to(dtype=self.dtype, device=self.device)

    def clamp(self, q: torch.Tensor) -> torch.Tensor:
        """Poses ``(..., D)`` clamped into the joint limits."""
        return torch.maximum(torch.minimum(q, self.upper), self.lower)

    def _sides_exchanged(self, q: torch.Tensor, joints: tuple[str, ...] = (), negated: tuple[str, ...] = ()) -> torch.Tensor:
        """``q`` with each ``l...`` degree of freedom and its ``r...`` twin exchanged (those naming one of
        ``joints``; all with none), the ones ending in one of ``negated`` changing sign; not clamped."""
        out = q.clone()
        names = self.dof_names
        for i, n in enumerate(names):
            if n.startswith("l") and "r" + n[1:] in names and (not joints or any(j in n for j in joints)):
                j = names.index("r" + n[1:])
                sign = -1.0 if n.endswith(negated) else 1.0
                out[..., i], out[..., j] = sign * q[..., j], sign * q[..., i]
        return out

    def turned_around(self, q: torch.Tensor) -> torch.Tensor:
        """Poses ``(..., D)`` turned by 180 degrees about the vertical through the pelvis.

        Left and right limbs swap and hip flexion changes sign, so the legs
        stay roughly where they were in the world; used when the orientation
        pseudo-observation says the subject faces the wrong way.
        """
        out = self._sides_exchanged(q, negated=("hip_flex",))
        out[..., self.heading_dof] = q[..., self.heading_dof] + math.pi
        return self.clamp(out)

    def legs_exchanged(self, q: torch.Tensor) -> torch.Tensor:
        """Poses ``(..., D)`` with the left and right legs' angles exchanged, the rest as it was.

        The ambiguity of a walk's crossing legs: seen from the side, left leg
        forward and right leg forward cast nearly the same silhouettes. Exchanged,
        the legs' stance is mirrored across the body's midplane. The generated
        bodies' flexion, abduction, knee and ankle axes are mirrored between the
        sides, so those values are exchanged as they are; the twist's axis is the
        same vertical on both sides, so a mirrored twist changes sign.
        """
        return self.clamp(self._sides_exchanged(q, joints=("hip", "knee", "ankle"), negated=("twist",)))

    def subtree(self, factor: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The degrees of freedom and parts of factor ``factor`` and all its descendants (a limb, from its root)."""
        members = {factor}
        for i, f in enumerate(self.factors):  # parents come before children in tree order
            if f.parent in members:
                members.add(i)
        dofs = tuple(sorted(d for i in members for d in self.factors[i].dofs))
        parts = tuple(sorted(p for i in members for p in self.factors[i].parts))
        return dofs, parts

    def legs(self) -> dict[int, tuple[int, tuple[int, ...]]]:
        """The legs: for each factor that is a child of the torso's and whose limb carries an
        ``...Ankle`` joint, ``factor -> (ankle joint, the limb's degrees of freedom that move it)``
        (found by moving each degree of freedom of the limb from the zero pose)."""
        out = {}
        q0 = self.zero_pose(1)
        base = self.joints(q0)[0]
        for i, f in enumerate(self.factors):
            if f.parent != 0:
                continue
            dofs, _ = self.subtree(i)
            moved = {}
            for d in dofs:
                q = q0.clone()
                q[0, d] += 0.2
                moved[d] = (self.joints(q)[0] - base).norm(dim=-1) > 1e-4  # (J,)
            for j, name in enumerate(self.joint_names):
                reach = tuple(d for d in dofs if bool(moved[d][j]))
                if name.endswith("Ankle") and reach:
                    out[i] = (j, reach)
        return out

    def reach_chain(self, joint: int, dofs: tuple[int, ...]) -> tuple[list[int], list[int], float]:
        """:meth:`reach`'s chain for ``joint`` moved by ``dofs``: the frames from the root to the joint's link,
        each degree of freedom's place in it, and the side the last one (the knee) bends to within its
        limits (1 or -1). Raises ValueError where :meth:`reach` cannot move the joint with them."""
        chain = [int(self.marker_link[joint])]
        while self._parent[chain[-1]] >= 0:
            chain.append(self._parent[chain[-1]])
        chain.reverse()
        first = self._dof_frame(int(dofs[0]))
        if first not in chain:
            raise ValueError(f"joint {self.joint_names[joint]!r} is not below degree of freedom {self.dof_names[int(dofs[0])]!r}")
        if any(self._kind[f] == "prismatic" for f in chain[chain.index(first):]):
            raise ValueError("reach: the chain below the first degree of freedom must have revolute joints only")
        slot = [chain.index(self._dof_frame(int(k))) for k in dofs]
        k = int(dofs[-1])
        return chain, slot, 1.0 if float(self.upper[k]) >= -float(self.lower[k]) else -1.0

    @torch.no_grad()
    def reach(self, q: torch.Tensor, joint: int, dofs: tuple[int, ...], target: torch.Tensor, iterations: int = 6, damping: float = 1e-3) -> torch.Tensor:
        """Poses ``q (N, D)`` with the revolute ``dofs`` (of one chain, root first) moved so that joint
        ``joint`` comes near ``target (N, 3)``: inverse kinematics within the joint limits.

        With two or more, the last (the knee) is first bent to the target's distance from the
        first's joint (the law of cosines, the segments straight at 0). Then damped least squares
        steps, each at most 0.5 rad a degree of freedom: a revolute joint's column of the Jacobian
        is its world axis crossed with the lever to the joint. Only the chain's frames below the
        first degree of freedom are composed again at each step.
        """
        q = self.clamp(q.clone())
        dt, dev = q.dtype, q.device
        chain, slot, sign = self.reach_chain(joint, dofs)
        split = slot[0]
        pris = {f: i for i, f in enumerate(self._pris_frame.tolist())}
        off_R, off_t = self.off_R[chain].to(dt), self.off_t[chain].to(dt)
        rev = [i for i, f in enumerate(chain) if self._kind[f] == "revolute" and self._dof[f] >= 0]
        rev_dof = torch.as_tensor([self._dof[chain[i]] for i in rev], dtype=torch.long, device=dev)
        a = self._axes[[chain[i] for i in rev]].to(dtype=dt, device=dev)  # (m, 3) in each joint's frame
        zero = torch.zeros_like(a[:, 0])
        K = torch.stack([zero, -a[:, 2], a[:, 1], a[:, 2], zero, -a[:, 0], -a[:, 1], a[:, 0], zero], -1).reshape(-1, 3, 3)
        KK, I3 = K @ K, torch.eye(3, dtype=dt, device=dev)
        marker = self.marker_pts[joint].to(dt)

        # offsets that change nothing (the identity, no shift) are skipped: the same numbers, fewer small products
        turned = [not torch.equal(off_R[i], I3) for i in range(len(chain))]
        shifted = [chain[i] in pris or bool(off_t[i].any()) for i in range(len(chain))]

        def compose(q, R, t, frames):  # the chain's frames ``frames`` on top of (R, t): the moving ones' (R, t), and the last (R, t)
            moving = [k for k, i in enumerate(rev) if i in frames]
            th = q[:, rev_dof[moving], None, None]
            Rj = dict(zip((rev[k] for k in moving), (I3 + torch.sin(th) * K[moving] + (1 - torch.cos(th)) * KK[moving]).unbind(1)))
            at = {}
            for i in frames:
                f = chain[i]
                if shifted[i]:
                    lt = off_t[i] if f not in pris else off_t[i] + self._pris_dir[pris[f]] * q[:, self._dof[f], None]
                    t = t + (R @ lt[..., None])[..., 0]
                if turned[i]:
                    R = R @ off_R[i]
                if i in Rj:
                    R = R @ Rj[i]
                    at[i] = (R, t)
            return at, R, t

        n = q.shape[0]
        _, Rp, tp = compose(q, I3.expand(n, 3, 3), torch.zeros(n, 3, dtype=dt, device=dev), range(split))  # above the chain's first dof: fixed

        def pose(q):  # the moving frames' (R, t) and the joint's position
            at, R, t = compose(q, Rp, tp, range(split, len(chain)))
            return at, t + (R @ marker[:, None])[..., 0]

        d = torch.as_tensor(dofs, dtype=torch.long, device=dev)
        axes = a[[rev.index(i) for i in slot]]
        eye = I3 * damping
        if len(dofs) >= 2:  # the knee bent to the target's distance
            at, p = pose(q)
            hip, knee = at[slot[0]][1], at[slot[-1]][1]
            l1, l2 = (knee - hip).norm(dim=-1), (p - knee).norm(dim=-1)
            dist = torch.minimum(torch.maximum((target - hip).norm(dim=-1), (l1 - l2).abs() + 1e-3), l1 + l2 - 1e-3)
            bend = torch.acos(((dist**2 - l1**2 - l2**2) / (2 * l1 * l2)).clamp(-1.0, 1.0))
            k = int(d[-1])
            q[:, k] = bend * sign
            q = self.clamp(q)
        for _ in range(iterations):
            at, p = pose(q)
            Rs = torch.stack([at[i][0] for i in slot], 1)  # (N, k, 3, 3)
            ts = torch.stack([at[i][1] for i in slot], 1)  # (N, k, 3)
            J = torch.linalg.cross((Rs @ axes[..., None])[..., 0], p[:, None] - ts, dim=-1).transpose(1, 2)  # (N, 3, k)
            r = (target - p)[..., None]
            dq = (J.transpose(1, 2) @ torch.linalg.solve(J @ J.transpose(1, 2) + eye, r))[..., 0]
            q[:, d] += dq.clamp(-0.5, 0.5)
            q = self.clamp(q)
        return q

    def max_step(self, fps: float) -> torch.Tensor:
        """Largest change of each degree of freedom in one frame ``(D,)``: its speed / fps."""
        return self.speed / fps

    # ------------------------------------------------------------ kinematics
    def link_frames(self, q: torch.Tensor, off_t: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """World frames of every link: rotations ``(P, F, 3, 3)`` and origins ``(P, F, 3)``.

        One batched pass: the joint rotations of all revolute frames at once,
        then the tree composed level by level (frames of one depth together).
        ``off_t (F, 3)`` replaces the model's joint offsets (another shape's, :meth:`geometry`).
        """
        off_t = self.off_t if off_t is None else off_t
        if q.ndim != 2 or q.shape[-1] != self.D:
            raise ValueError(f"poses must have shape (P, {self.D}), got {tuple(q.shape)}")
        P = q.shape[0]
        # local transforms: R_off @ R_joint, t_off + R_off @ axis * q (prismatic)
        ang = q[:, self._rev_dof]  # (P, n_rev)
        c, s = torch.cos(ang)[..., None, None], torch.sin(ang)[..., None, None]
        Rj = self._rev_I + s * self._rev_K + (1.0 - c) * self._rev_KK  # (P, n_rev, 3, 3)
        R_rev = _mm(self.off_R[self._rev_frame], Rj)  # (P, n_rev, 3, 3)
        R_loc = _take(torch.cat([self.off_R.expand(P, -1, -1, -1), R_rev], 1), self._loc_index)
        t_pris = off_t[self._pris_frame] + self._pris_dir * q[:, self._pris_dof, None]  # (P, n_pris, 3)
        t_loc = _take(torch.cat([off_t.expand(P, -1, -1), t_pris], 1), self._tloc_index)
        Rs = [_take(R_loc, self._levels[0])]
        ts = [_take(t_loc, self._levels[0])]
        for lvl, par in zip(self._levels[1:], self._level_parent[1:]):
            # every parent is in the level just above
            Rp, tp = _take(Rs[-1], par), _take(ts[-1], par)
            Rs.append(_mm(Rp, _take(R_loc, lvl)))
            ts.append(tp + _mm(Rp, _take(t_loc, lvl)[:, :, :, None])[..., 0])
        R = _take(torch.cat(Rs, 1), self._frame_order)
        t = _take(torch.cat(ts, 1), self._frame_order)
        return R, t

    def forward(self, q: torch.Tensor, shape: torch.Tensor | None = None) -> Kinematics:
        """Forward kinematics for poses ``(P, D)``; ``shape (K,)`` (factors in :attr:`shape_names` order,
        differentiable) replaces the model's own proportions."""
        if shape is None:
            off_t, pts, radii, markers = self.off_t, self.part_pts, self.radii, self.marker_pts
        else:
            off_t, pts, radii, markers = self.geometry(shape)
        R, t = self.link_frames(q, off_t)
        joints = self._markers(R, t, markers)
        Rp, tp = _take(R, self.part_link), _take(t, self.part_link)
        axes = torch.einsum("plij,lkj->plki", Rp, pts) + tp[:, :, None]
        return Kinematics(joints=joints, axes=axes, radii=radii, rotations=R, translations=t)

    __call__ = forward

    def joints(self, q: torch.Tensor) -> torch.Tensor:
        """Joint positions ``(P, J, 3)``: :meth:`forward`'s, without the parts' axes."""
        return self._markers(*self.link_frames(q), self.marker_pts)

    def _markers(self, R: torch.Tensor, t: torch.Tensor, markers: torch.Tensor) -> torch.Tensor:
        """The joints ``(P, J, 3)``: each marker point ``markers (J, 3)`` in its link's world frame (``R``, ``t``: :meth:`link_frames`)."""
        return (_take(R, self.marker_link) @ markers[..., None])[..., 0] + _take(t, self.marker_link)


def load_body(name: str = "paper8", height: float | None = None, dtype=torch.float32, device=None, shape: Mapping[str, float] | None = None) -> BodyModel:
    """Load a body model by name (``paper8`` or ``full``) scaled to ``height`` metres, with the subject's ``shape``."""
    return BodyModel(name, height=height, dtype=dtype, device=device, shape=shape)
