"""BVH parsing, forward kinematics, axis conversion and the mapping onto the spec's joints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocap_torch.body import JOINT_NAMES
from mocap_torch.synth.bvh import bvh_motion, bvh_to_world, forward_kinematics, parse_bvh

CMU_UNITS = 0.056444


def _chain(order: str, values: str) -> str:
    return f"""HIERARCHY
ROOT root
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {order}
  JOINT child
  {{
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {{
      OFFSET 0 2 0
    }}
  }}
}}
MOTION
Frames: 1
Frame Time: 0.1
10 20 30 {values} 0 0 0
"""


def _rz(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def _rx(deg):
    a = math.radians(deg)
    return np.array([[1.0, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def test_parse_hierarchy_and_channels():
    b = parse_bvh(_chain("Zrotation Xrotation Yrotation", "0 0 0"))
    assert [j.name for j in b.joints] == ["root", "child", "child_End"]
    assert b.joints[0].channels == ("xposition", "yposition", "zposition", "zrotation", "xrotation", "yrotation")
    assert b.joints[1].parent == 0 and b.joints[2].parent == 1 and b.joints[2].end_site
    assert b.motion.shape == (1, 9) and b.frame_time == pytest.approx(0.1)
    p = forward_kinematics(b)[0]
    np.testing.assert_allclose(p, [[10, 20, 30], [11, 20, 30], [11, 22, 30]])


@pytest.mark.parametrize("order", ["Zrotation Xrotation Yrotation", "Xrotation Zrotation Yrotation"])
def test_rotations_compose_in_declared_order(order):
    """``CHANNELS ... A B C`` means R = R_A @ R_B @ R_C (intrinsic, in the file's order)."""
    # values follow the declared order: 90 for the first axis, 90 for the second, 0 for Y
    b = parse_bvh(_chain(order, "90 90 0"))
    p = forward_kinematics(b)[0]
    R = _rz(90) @ _rx(90) if order.startswith("Z") else _rx(90) @ _rz(90)
    np.testing.assert_allclose(p[1], np.array([10, 20, 30]) + R @ [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(p[2], p[1] + R @ [0, 2, 0], atol=1e-9)


def test_orders_differ():
    a = forward_kinematics(parse_bvh(_chain("Zrotation Xrotation Yrotation", "90 90 0")))[0]
    b = forward_kinematics(parse_bvh(_chain("Xrotation Zrotation Yrotation", "90 90 0")))[0]
    assert np.abs(a - b).max() > 0.5


def test_bad_files_name_the_line():
    with pytest.raises(ValueError, match="MOTION"):
        parse_bvh("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n}\n")
    with pytest.raises(ValueError, match="line"):
        parse_bvh("HIERARCHY\nROOT a\n{\nOFFSET 0 x 0\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n")
    with pytest.raises(ValueError, match="values"):
        parse_bvh(_chain("Zrotation Xrotation Yrotation", "0 0 0").replace("Frames: 1", "Frames: 2"))


def test_world_axes():
    """Y up BVH to Z up world: world = (x, -z, y), a proper rotation."""
    np.testing.assert_allclose(bvh_to_world(np.array([1.0, 2.0, 3.0])), [1.0, -3.0, 2.0])
    M = bvh_to_world(np.eye(3))
    assert np.linalg.det(M) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def cmu(request):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu" / "131_01.bvh"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return path, bvh_motion(path, units=CMU_UNITS, fps=30.0)


def test_cmu_names_and_resampling(cmu):
    path, m = cmu
    assert m.names[:15] == tuple(JOINT_NAMES)
    assert {"LToe", "RToe"} <= set(m.names)
    # 994 frames at 120 fps = 8.275 s -> 249 frames at 30 fps
    assert m.n_frames == 249 and m.fps == 30.0
    assert np.isfinite(m.joints).all()


def test_cmu_bone_lengths(cmu):
    _, m = cmu
    L = lambda a, b: np.linalg.norm(m.joint(a) - m.joint(b), axis=1)  # noqa: E731
    for side in "LR":
        thigh, shin = L(side + "Hip", side + "Knee"), L(side + "Knee", side + "Ankle")
        assert 0.35 < thigh.mean() < 0.5 and thigh.std() < 1e-4
        assert 0.33 < shin.mean() < 0.5 and shin.std() < 1e-4
        assert 0.2 < L(side + "Shoulder", side + "Elbow").mean() < 0.35
        assert 0.15 < L(side + "Elbow", side + "Wrist").mean() < 0.3
    assert 0.1 < L("LHip", "RHip").mean() < 0.25
    np.testing.assert_allclose(m.joint("Pelvis"), 0.5 * (m.joint("LHip") + m.joint("RHip")))
    np.testing.assert_allclose(m.joint("Neck"), 0.5 * (m.joint("LShoulder") + m.joint("RShoulder")))


def test_cmu_upright_in_the_room_and_walking(cmu):
    _, m = cmu
    P, head = m.joint("Pelvis"), m.joint("Head")
    # Z up, feet on the floor, the head on top
    assert np.median(head[:, 2]) > np.median(P[:, 2]) > np.median(m.joint("LAnkle")[:, 2]) > 0
    low = np.minimum(m.joint("LToe")[:, 2], m.joint("RToe")[:, 2])
    assert abs(np.median(low) - 0.03) < 1e-6 and low.min() > -0.08
    assert 1.3 < m.height < 2.0
    # centred in the 7 x 6 m room, walking along +x
    xy = P[:, :2]
    np.testing.assert_allclose(0.5 * (xy.min(0) + xy.max(0)), [3.5, 3.0], atol=1e-6)
    assert xy[-1, 0] - xy[0, 0] > 1.5
    # walking speed over 1 s windows: the fastest second is a walk
    v = np.linalg.norm(xy[30:] - xy[:-30], axis=1)  # metres per second
    assert 0.5 < v.max() < 2.0
    # L is the subject's own left: left of the walking direction while walking
    fwd = xy[30:] - xy[:-30]
    left = np.stack([-fwd[:, 1], fwd[:, 0]], 1)
    lr = (m.joint("LHip") - m.joint("RHip"))[15:-15, :2]
    moving = np.linalg.norm(fwd, axis=1) > 0.5
    assert ((lr * left).sum(1)[moving] > 0).mean() > 0.9


def test_cmu_yaw_and_position(cmu):
    path, _ = cmu
    m = bvh_motion(path, units=CMU_UNITS, fps=30.0, yaw_deg=90.0, position=(3.0, 2.5), frames=60)
    assert m.n_frames == 60
    xy = m.joint("Pelvis")[:, :2]
    np.testing.assert_allclose(0.5 * (xy.min(0) + xy.max(0)), [3.0, 2.5], atol=1e-6)


# --------------------------------------------------------------------------- retargeting
def _angle(m, a, b, c):
    """Per-frame angle (degrees) at joint b between b->a and b->c."""
    u, v = m.joint(a) - m.joint(b), m.joint(c) - m.joint(b)
    cos = (u * v).sum(1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _lengths(m):
    from mocap_torch.synth.retarget import segment_lengths

    return segment_lengths(m.names, m.joints)


def test_retarget_bone_lengths_height_and_angles(cmu):
    """Thigh x1.1, shin x0.9, forearm x1.08, hips x0.9: those bones and nothing else change (to 0.1 mm);
    every joint angle is the file's (to 0.01 degree); motion.height scales the whole figure to 1.6 m (to 1 mm)."""
    from mocap_torch.synth.retarget import Proportions

    path, m0 = cmu
    p = Proportions(thigh=1.1, shin=0.9, forearm=1.08, hip_width=0.9)
    m1 = bvh_motion(path, units=CMU_UNITS, fps=30.0, proportions=p)
    l0, l1 = _lengths(m0), _lengths(m1)
    want = dict(l0, thigh=1.1 * l0["thigh"], shin=0.9 * l0["shin"], forearm=1.08 * l0["forearm"], hip_width=0.9 * l0["hip_width"])
    for seg, v in want.items():
        assert l1[seg] == pytest.approx(v, abs=1e-4), seg
    m2 = bvh_motion(path, units=CMU_UNITS, fps=30.0, proportions=p, height=1.6)
    assert m2.height == pytest.approx(1.6, abs=1e-3)
    l2 = _lengths(m2)
    k = (1.6 - 0.03) / (m1.height - 0.03)  # the uniform factor about the foot clearance
    for seg, v in l1.items():
        assert l2[seg] == pytest.approx(k * v, rel=1e-6), seg
    assert l2["thigh"] / l2["shin"] == pytest.approx(1.1 / 0.9 * l0["thigh"] / l0["shin"], rel=1e-6)
    for side in "LR":
        for a, b, c in (("Hip", "Knee", "Ankle"), ("Knee", "Ankle", "Toe"), ("Shoulder", "Elbow", "Wrist")):
            ang0 = _angle(m0, side + a, side + b, side + c)
            assert np.abs(_angle(m1, side + a, side + b, side + c) - ang0).max() < 0.01
            assert np.abs(_angle(m2, side + a, side + b, side + c) - ang0).max() < 0.01
        # the thigh's direction against the torso's (the hip's flexion) is kept too
        def hip(m):
            u, v = m.joint("Neck") - m.joint("Pelvis"), m.joint(side + "Knee") - m.joint(side + "Hip")
            return np.degrees(np.arccos((u * v).sum(1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))))

        assert np.abs(hip(m2) - hip(m0)).max() < 0.01
    # definitions of the spec joints still hold, feet still on the floor
    np.testing.assert_allclose(m2.joint("Pelvis"), 0.5 * (m2.joint("LHip") + m2.joint("RHip")), atol=1e-9)
    np.testing.assert_allclose(m2.joint("Neck"), 0.5 * (m2.joint("LShoulder") + m2.joint("RShoulder")), atol=1e-9)
    low = np.minimum(m2.joint("LToe")[:, 2], m2.joint("RToe")[:, 2])
    assert abs(np.median(low) - 0.03) < 1e-6


def test_retarget_identity_is_the_file(cmu):
    from mocap_torch.synth.retarget import Proportions

    path, m0 = cmu
    m1 = bvh_motion(path, units=CMU_UNITS, fps=30.0, proportions=Proportions())
    assert np.array_equal(m0.joints, m1.joints) and m0.height == m1.height


def test_retarget_strides_follow_the_legs(cmu):
    """Longer legs: the pelvis's path is stretched by the leg ratio, so the stance foot does not slide more."""
    from mocap_torch.synth.retarget import Proportions

    path, m0 = cmu
    m1 = bvh_motion(path, units=CMU_UNITS, fps=30.0, proportions=Proportions(thigh=1.1, shin=1.1))
    ext0 = np.ptp(m0.joint("Pelvis")[:, :2], axis=0)
    ext1 = np.ptp(m1.joint("Pelvis")[:, :2], axis=0)
    assert ext1[0] == pytest.approx(1.1 * ext0[0], rel=0.02)

    def slide(m):  # the stance (lower) toe's horizontal speed, median over frames, m/s
        toes = np.stack([m.joint("LToe"), m.joint("RToe")], 1)
        low = toes[:, :, 2].argmin(1)
        xy = toes[np.arange(len(low)), low, :2]
        same = low[1:] == low[:-1]
        return np.median(np.linalg.norm(np.diff(xy, axis=0), axis=1)[same]) * 30.0

    assert slide(m1) < 1.1 * slide(m0) + 0.01


def test_synth_config_reaches_the_bvh(tmp_path):
    """body.*_scale and motion.height from the config reach bvh_motion (no rendering)."""
    from pathlib import Path

    from mocap_torch.synth import build_scene

    bvh = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu" / "131_01.bvh"
    if not bvh.is_file():
        pytest.skip(f"{bvh} not found")
    base = {"motion.bvh": str(bvh), "motion.units": CMU_UNITS, "frames": 30, "preset": "open"}
    s0 = build_scene(base)
    s1 = build_scene(dict(base, **{"body.shin_scale": 1.1, "body.upper_arm_scale": 0.9, "motion.height": 1.9}))
    l0, l1 = _lengths(s0.motion), _lengths(s1.motion)
    assert s1.motion.height == pytest.approx(1.9, abs=1e-3)
    assert (l1["shin"] / l1["thigh"]) / (l0["shin"] / l0["thigh"]) == pytest.approx(1.1, rel=1e-4)
    assert (l1["upper_arm"] / l1["forearm"]) / (l0["upper_arm"] / l0["forearm"]) == pytest.approx(0.9, rel=1e-4)
