"""The visual hull of a frame's silhouettes (mocap_torch.observe.hull), which the height measurement
and the filter's leg candidates read."""

import dataclasses

import torch

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body
from mocap_torch.observe.hull import hull_points, inside_hull


def _scene():
    body = load_body("paper8")
    truth = walk(body, 12)[10:11]
    maps = maps_for(body, truth, room_cameras(160, 120))
    return body, truth, maps


def test_the_hull_holds_the_body_and_not_the_floor_beside_it():
    body, truth, maps = _scene()
    j = body.joints(truth)[0]
    ankles = j[[body.joint_names.index(n) for n in ("LAnkle", "RAnkle", "LKnee", "RKnee", "Pelvis")]]
    assert inside_hull(maps, ankles).all()
    beside = j[[body.joint_names.index("LAnkle")]] + torch.tensor([[0.0, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 1.9]])
    assert not inside_hull(maps, beside).any()
    pts = hull_points(maps, (float(truth[0, 0]), float(truth[0, 1])), radius=0.75, step=0.05, z0=0.04, z1=0.58, dz=0.06)
    assert pts.shape[0] > 10 and pts[:, 2].max() <= 0.58 + 1e-6
    kin = body(truth)  # every point near the floor is within a part: its capsule, widened by 8 cm
    a, b = kin.axes[0, :, 0], kin.axes[0, :, 1]  # (L, 3) each capsule's axis
    t = (((pts[:, None] - a) * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1)).clamp(0, 1)
    off = (pts[:, None] - (a + t[..., None] * (b - a))).norm(dim=-1) - kin.radii.max(-1).values
    assert (off.min(1).values < 0.08).all()


def test_a_camera_that_cannot_tell_does_not_carve():
    """A camera whose silhouette is empty carves the ankles away while it takes part; dropped (weight 0)
    or with a known obstacle in front of them, it has no say."""
    body, truth, maps = _scene()
    ankles = body.joints(truth)[0, [body.joint_names.index("LAnkle"), body.joint_names.index("RAnkle")]]
    sil = maps.silhouette.clone()
    sil[0] = 0
    blind = dataclasses.replace(maps, silhouette=sil)  # its area still says it sees the subject
    assert not inside_hull(blind, ankles).any()
    assert inside_hull(dataclasses.replace(blind, camera_weight=torch.tensor([0.0, 1, 1, 1])), ankles).all()
    occ = torch.full_like(maps.silhouette, float("inf"))
    occ[0] = 0.5  # an obstacle 0.5 m in front of camera 0, over its whole image
    assert inside_hull(dataclasses.replace(blind, occluder_depth=occ), ankles).all()
