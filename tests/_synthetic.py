"""A tiny synthetic world for unit tests: four cameras around a room and a walking body drawn by our own rasteriser.

It is independent of the scene generator (mocap_torch.synth) so that the
filter and the scores are tested on their own.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from mocap_torch.body import load_body
from mocap_torch.cameras import Cameras, rotation_to_rodrigues
from mocap_torch.render import hard_silhouette, project_parts
from mocap_torch.scores import FrameMaps


def look_at(centre, target):
    c = np.asarray(centre, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


def room_cameras(width=160, height=120, dtype=torch.float32) -> Cameras:
    Rs, ts = [], []
    for c in [(0.2, 0.2, 2.4), (6.8, 0.2, 2.4), (6.8, 5.8, 2.4), (0.2, 5.8, 2.4)]:
        R, t = look_at(c, (3.5, 3.0, 0.9))
        Rs.append(R)
        ts.append(t)
    f = 0.8 * width
    K = np.array([[[f, 0, width / 2 - 0.5], [0, f, height / 2 - 0.5], [0, 0, 1]]] * 4)
    rv = rotation_to_rodrigues(torch.tensor(np.array(Rs)))
    return Cameras.create(K, np.zeros((4, 4)), rv, np.array(ts), [[width, height]] * 4, dtype=dtype)


def walk(body, frames: int, fps: float = 30.0) -> torch.Tensor:
    """A curved walk for the paper8 model ``(F, D)``."""
    t = torch.arange(frames, dtype=body.dtype) / fps
    q = body.zero_pose(frames)
    n = body.dof_names
    q[:, n.index("tx")] = 2.0 + 1.2 * t
    q[:, n.index("ty")] = 3.0 + 0.3 * torch.sin(t)
    q[:, n.index("heading")] = torch.atan2(0.3 * torch.cos(t), torch.full_like(t, 1.2))
    q[:, n.index("tz")] = body.standing_height - 0.02
    ph = 2 * math.pi * 1.8 * t
    q[:, n.index("lhip_flex")] = 0.4 * torch.sin(ph)
    q[:, n.index("rhip_flex")] = -0.4 * torch.sin(ph)
    q[:, n.index("lknee")] = 0.3 + 0.3 * torch.sin(ph + 1)
    q[:, n.index("rknee")] = 0.3 + 0.3 * torch.sin(ph + 1 + math.pi)
    return body.clamp(q)


def maps_for(body, q: torch.Tensor, cameras: Cameras, max_distance: float = 30.0) -> FrameMaps:
    """Silhouettes and edge distance maps of the body at pose ``q (1, D)``."""
    H, W = int(cameras.size[0, 1]), int(cameras.size[0, 0])
    kin = body(q)
    sil = hard_silhouette(project_parts(kin.axes, kin.radii, cameras), H, W)[0].float()[:, None]
    eroded = -F.max_pool2d(-sil, 3, 1, 1)
    edge = (sil - eroded) > 0
    dist = np.stack([ndimage.distance_transform_edt(~e[0].numpy()) for e in edge])
    dist = torch.from_numpy(dist).to(sil.dtype).clamp_max(max_distance)[:, None]
    return FrameMaps(cameras, sil, dist, sil.sum((1, 2, 3)), max_distance)


def other_body(name="paper8"):
    """A subject of another shape than the tracker's model: taller, girthier."""
    b = load_body(name, height=1.82)
    b.radii = b.radii * 1.15
    return b
