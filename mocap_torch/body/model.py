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

import torch

from .urdf_gen import REFERENCE_HEIGHT, URDF_DIR

__all__ = ["BodyModel", "Factor", "Kinematics", "load_body", "BODY_MODELS", "JOINT_NAMES"]

# The spec's joint table (dataset-format.md), in its order.
JOINT_NAMES = (
    "Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck", "Head",
    "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist",
)  # fmt: skip

BODY_MODELS = ("paper8", "full")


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


class BodyModel:
    """A body model: kinematic chain, parts, markers, limits, speeds and factor tree.

    Args:
        name: ``"paper8"`` or ``"full"``, or a path to a URDF file of the same form.
        height: the subject's height in metres; lengths and radii are scaled by
            ``height / 1.75``. ``None`` keeps the reference size.
        dtype, device: of every tensor the model returns.
    """

    def __init__(self, name: str | Path = "paper8", height: float | None = None, dtype=torch.float32, device=None):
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
        facts = root.find("mocap_body")
        self._standing_ref = float(facts.attrib["standing_height"]) if facts is not None and "standing_height" in facts.attrib else None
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
        groups = []
        for link in part_links:
            dofs, f = [], link
            while True:
                if self._dof[f] >= 0:
                    dofs.append(self._dof[f])
                f = self._parent[f]
                if f < 0 or f in part_links:
                    break
            groups.append((link, f if f >= 0 else -1, tuple(sorted(dofs))))
        # tree order: breadth first from the root factor
        by_link = {g[0]: g for g in groups}
        ordered, queue = [], [g[0] for g in groups if g[1] == -1]
        while queue:
            link = queue.pop(0)
            ordered.append(link)
            queue += [g[0] for g in groups if g[1] == link]
        index = {link: i for i, link in enumerate(ordered)}
        factors, seen = [], []
        for link in ordered:
            _, parent, dofs = by_link[link]
            parts = tuple(i for i, pl in enumerate(self.part_link.tolist()) if pl == link)
            seen += parts
            factors.append(
                Factor(self.frame_names[link], dofs, parts, index[parent] if parent >= 0 else -1, tuple(sorted(seen)))
            )
        all_dofs = sorted(d for f in factors for d in f.dofs)
        if all_dofs != list(range(self.D)):
            raise ValueError(f"{self.path}: every degree of freedom must move a part; got factors {factors}")
        return tuple(factors)

    def _cast(self) -> None:
        dd = dict(dtype=self.dtype, device=self.device)
        s = self.scale
        self.off_R = self._off_R.to(**dd)
        self.off_t = (self._off_t_ref * s).to(**dd)
        self.axes_dof = self._axes.to(**dd)
        self.part_pts = (self._part_pts_ref * s).to(**dd)
        self.radii = (self._radii_ref * s).to(**dd)
        self.marker_pts = (self._marker_ref * s).to(**dd)
        self.lower = self._lower.to(**dd)
        self.upper = self._upper.to(**dd)
        self.speed = self._speed.to(**dd)
        self.part_link = self.part_link.to(self.device)
        self.marker_link = self.marker_link.to(self.device)
        self._flatten()
        if self._standing_ref is not None:
            self._standing = self._standing_ref * s
        else:
            kin = self.forward(torch.zeros(1, self.D, dtype=self.dtype, device=self.device))
            self._standing = -float((kin.axes[0, :, :, 2] - kin.radii).min())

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
        """Pelvis height above the floor when standing straight (m), scaled with the body.

        The URDF's ``<mocap_body standing_height=.../>`` when it states one (at
        the reference height), else the height that puts the lowest point of
        the parts (a capsule's end minus its radius) on the floor in the zero pose.
        """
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

    def turned_around(self, q: torch.Tensor) -> torch.Tensor:
        """Poses ``(..., D)`` turned by 180 degrees about the vertical through the pelvis.

        Left and right limbs swap and hip flexion changes sign, so the legs
        stay roughly where they were in the world; used when the orientation
        pseudo-observation says the subject faces the wrong way.
        """
        out = q.clone()
        out[..., self.heading_dof] = q[..., self.heading_dof] + math.pi
        names = self.dof_names
        for i, n in enumerate(names):
            if n.startswith("l") and "r" + n[1:] in names:
                j = names.index("r" + n[1:])
                out[..., i], out[..., j] = q[..., j], q[..., i]
        for i, n in enumerate(names):
            if n.endswith("hip_flex"):
                out[..., i] = -out[..., i]
        return self.clamp(out)

    def max_step(self, fps: float) -> torch.Tensor:
        """Largest change of each degree of freedom in one frame ``(D,)``: its speed / fps."""
        return self.speed / fps

    # ------------------------------------------------------------ kinematics
    def link_frames(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World frames of every link: rotations ``(P, F, 3, 3)`` and origins ``(P, F, 3)``.

        One batched pass: the joint rotations of all revolute frames at once,
        then the tree composed level by level (frames of one depth together).
        """
        if q.ndim != 2 or q.shape[-1] != self.D:
            raise ValueError(f"poses must have shape (P, {self.D}), got {tuple(q.shape)}")
        P = q.shape[0]
        # local transforms: R_off @ R_joint, t_off + R_off @ axis * q (prismatic)
        ang = q[:, self._rev_dof]  # (P, n_rev)
        c, s = torch.cos(ang)[..., None, None], torch.sin(ang)[..., None, None]
        Rj = self._rev_I + s * self._rev_K + (1.0 - c) * self._rev_KK  # (P, n_rev, 3, 3)
        R_rev = _mm(self.off_R[self._rev_frame], Rj)  # (P, n_rev, 3, 3)
        R_loc = torch.cat([self.off_R.expand(P, -1, -1, -1), R_rev], 1)[:, self._loc_index]
        t_pris = self.off_t[self._pris_frame] + self._pris_dir * q[:, self._pris_dof, None]  # (P, n_pris, 3)
        t_loc = torch.cat([self.off_t.expand(P, -1, -1), t_pris], 1)[:, self._tloc_index]
        Rs = [R_loc[:, self._levels[0]]]
        ts = [t_loc[:, self._levels[0]]]
        for lvl, par in zip(self._levels[1:], self._level_parent[1:]):
            # every parent is in the level just above
            Rp, tp = Rs[-1][:, par], ts[-1][:, par]
            Rs.append(_mm(Rp, R_loc[:, lvl]))
            ts.append(tp + _mm(Rp, t_loc[:, lvl, :, None])[..., 0])
        R = torch.cat(Rs, 1)[:, self._frame_order]
        t = torch.cat(ts, 1)[:, self._frame_order]
        return R, t

    def forward(self, q: torch.Tensor) -> Kinematics:
        """Forward kinematics for poses ``(P, D)``."""
        R, t = self.link_frames(q)
        Rm, tm = R[:, self.marker_link], t[:, self.marker_link]
        joints = (Rm @ self.marker_pts[..., None])[..., 0] + tm
        Rp, tp = R[:, self.part_link], t[:, self.part_link]
        axes = torch.einsum("plij,lkj->plki", Rp, self.part_pts) + tp[:, :, None]
        return Kinematics(joints=joints, axes=axes, radii=self.radii, rotations=R, translations=t)

    __call__ = forward

    def joints(self, q: torch.Tensor) -> torch.Tensor:
        """Joint positions ``(P, J, 3)``."""
        return self.forward(q).joints


def load_body(name: str = "paper8", height: float | None = None, dtype=torch.float32, device=None) -> BodyModel:
    """Load a body model by name (``paper8`` or ``full``) scaled to ``height`` metres."""
    return BodyModel(name, height=height, dtype=dtype, device=device)
