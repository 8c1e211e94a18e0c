import math

import pytest
import torch

from mocap_torch.body import JOINT_NAMES, load_body
from mocap_torch.body import urdf_gen


@pytest.mark.parametrize("name,dofs,parts", [("paper8", 8, 8), ("full", 26, 12)])
def test_counts(name, dofs, parts):
    m = load_body(name)
    assert m.D == dofs
    assert m.L == parts
    assert set(m.joint_names) <= set(JOINT_NAMES)
    if name == "full":
        assert m.D >= 25 and m.L >= 10 and set(m.joint_names) == set(JOINT_NAMES)
        for p in ("torso", "head", "LUpperArm", "RForearm", "LThigh", "RShin"):
            assert p in m.part_names


def test_paper8_dofs_are_the_papers():
    m = load_body("paper8")
    assert m.dof_names == ("tx", "ty", "tz", "heading", "lhip_flex", "lknee", "rhip_flex", "rknee")


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_urdf_files_match_generator(name):
    assert (urdf_gen.URDF_DIR / f"{name}.urdf").read_text() == urdf_gen.MODELS[name]()


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_fk_matches_pytorch_kinematics(name):
    m = load_body(name, dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    lo, hi = m.lower.clamp(-3, 3), m.upper.clamp(-3, 3)
    q = lo + (hi - lo) * torch.rand(16, m.D, generator=g, dtype=torch.float64)
    R, t = m.link_frames(q)
    ref = m.chain.forward_kinematics(q.to(m.chain.dtype))
    for i, frame in enumerate(m.frame_names):
        T = ref[frame].get_matrix().double()
        assert torch.allclose(T[:, :3, 3], t[:, i], atol=1e-5), frame
        assert torch.allclose(T[:, :3, :3], R[:, i], atol=1e-5), frame


def test_fk_hand_computed():
    m = load_body("paper8", dtype=torch.float64)
    q = m.zero_pose(1)
    n = m.dof_names
    q[0, n.index("tx")], q[0, n.index("ty")], q[0, n.index("tz")] = 1.0, 2.0, 0.9
    q[0, n.index("heading")] = math.pi / 2  # facing +y; the subject's left is -x
    q[0, n.index("lhip_flex")] = math.pi / 2  # left thigh straight forward
    q[0, n.index("rknee")] = math.pi / 2  # right shin straight back
    j = dict(zip(m.joint_names, m.joints(q)[0]))
    hip = urdf_gen.HIP_HALF
    assert torch.allclose(j["Pelvis"], torch.tensor([1.0, 2.0, 0.9], dtype=torch.float64))
    assert torch.allclose(j["LHip"], torch.tensor([1.0 - hip, 2.0, 0.9], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(j["LKnee"], torch.tensor([1.0 - hip, 2.0 + urdf_gen.THIGH, 0.9], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(j["RKnee"], torch.tensor([1.0 + hip, 2.0, 0.9 - urdf_gen.THIGH], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(
        j["RAnkle"], torch.tensor([1.0 + hip, 2.0 - urdf_gen.SHIN, 0.9 - urdf_gen.THIGH], dtype=torch.float64), atol=1e-9
    )
    assert torch.allclose(j["Head"], torch.tensor([1.0, 2.0, 0.9 + urdf_gen.TORSO + urdf_gen.HEAD], dtype=torch.float64))


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_batched_equals_loop(name):
    m = load_body(name)
    q = m.clamp(m.zero_pose(7) + 0.3 * torch.randn(7, m.D, generator=torch.Generator().manual_seed(1)))
    k = m(q)
    for i in range(7):
        ki = m(q[i : i + 1])
        assert torch.allclose(ki.joints[0], k.joints[i], atol=1e-6)
        assert torch.allclose(ki.axes[0], k.axes[i], atol=1e-6)
    T = k.part_transforms(m)
    assert T.shape == (7, m.L, 4, 4)


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_gathers_without_gradient_give_the_same_kinematics(name):
    """Forward kinematics gathers with ``index_select`` where no gradient flows and indexes where one
    does: the frames, joints and axes are the same to the bit either way, and ``joints`` is ``forward``'s."""
    body = load_body(name)
    g = torch.Generator().manual_seed(4)
    q = body.clamp(body.zero_pose(37) + 0.5 * torch.randn(37, body.D, generator=g))
    with torch.no_grad():
        R0, t0 = body.link_frames(q)
        k0, j0 = body.forward(q), body.joints(q)
    qg = q.clone().requires_grad_(True)
    R1, t1 = body.link_frames(qg)
    k1 = body.forward(qg)
    assert torch.equal(R0, R1.detach()) and torch.equal(t0, t1.detach())
    assert torch.equal(k0.joints, k1.joints.detach()) and torch.equal(k0.axes, k1.axes.detach())
    assert torch.equal(j0, k0.joints) and torch.equal(body.joints(qg).detach(), j0)
    k1.joints.sum().backward()  # the gradient path still indexes
    assert qg.grad is not None and bool(torch.isfinite(qg.grad).all()) and bool((qg.grad != 0).any())


def test_height_scaling():
    a, b = load_body("full"), load_body("full", height=1.75 * 1.1)
    ja = a.joints(a.zero_pose()) - a.zero_pose()[:, :3]
    jb = b.joints(b.zero_pose()) - b.zero_pose()[:, :3]
    assert torch.allclose(jb, 1.1 * ja, atol=1e-5)
    assert torch.allclose(b.radii, 1.1 * a.radii)
    assert b.standing_height == pytest.approx(1.1 * a.standing_height)
    with pytest.raises(ValueError, match="height"):
        load_body("full", height=-1.0)


def test_unknown_model_lists_known():
    with pytest.raises(ValueError, match="paper8"):
        load_body("nope")


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_factor_tree(name):
    m = load_body(name)
    f = m.factors
    assert f[0].parent == -1 and set(m.position_dofs) | {m.heading_dof} <= set(f[0].dofs)
    assert sorted(d for x in f for d in x.dofs) == list(range(m.D))
    assert sorted(p for x in f for p in x.parts) == list(range(m.L))
    for i, x in enumerate(f[1:], 1):
        assert 0 <= x.parent < i  # parents come first
        assert set(f[i - 1].cumulative_parts) < set(x.cumulative_parts)
    assert set(f[-1].cumulative_parts) == set(range(m.L))


def test_limits_and_speeds():
    m = load_body("full")
    assert (m.lower < m.upper).all()
    assert (m.speed > 0).all()
    q = m.clamp(torch.full((3, m.D), 1e6))
    assert (q <= m.upper).all()
    step = m.max_step(30.0)
    assert torch.allclose(step, m.speed / 30.0)


def test_turned_around():
    m = load_body("paper8", dtype=torch.float64)
    q = m.zero_pose(1)
    q[0, m.dof_names.index("lhip_flex")] = 0.4
    t = m.turned_around(q)
    assert float(t[0, m.heading_dof]) == pytest.approx(math.pi)
    assert float(t[0, m.dof_names.index("rhip_flex")]) == pytest.approx(-0.4)
    # the forward leg stays forward in the world
    kq, kt = m.joints(q)[0], m.joints(t)[0]
    lk = m.joint_names.index("LKnee")
    rk = m.joint_names.index("RKnee")
    assert torch.allclose(kq[lk, 0], kt[rk, 0], atol=1e-6)


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_legs_exchanged_mirror_the_legs_across_the_body(name):
    """Each leg takes the other's stance, mirrored across the body's midplane (the twist's sign
    included); the arms stay, and exchanging twice is the pose itself."""
    m = load_body(name, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    q = m.zero_pose(6)
    legs = [i for i, n in enumerate(m.dof_names) if any(k in n for k in ("hip", "knee", "ankle"))]
    arms = [i for i, n in enumerate(m.dof_names) if any(k in n for k in ("shoulder", "elbow"))]
    for i in legs + arms:  # anywhere within the limits; the torso upright at the origin, facing +x
        q[:, i] = m.lower[i] + torch.rand(6, generator=g, dtype=q.dtype) * (m.upper[i] - m.lower[i])
    x = m.legs_exchanged(q)
    assert torch.allclose(m.legs_exchanged(x), q) and torch.equal(x[:, arms], q[:, arms])
    jq, jx = m.joints(q), m.joints(x)
    mirror = torch.tensor([1.0, -1.0, 1.0], dtype=q.dtype)  # y -> -y: the midplane is y = 0
    for side, other in (("L", "R"), ("R", "L")):
        for joint in ("Hip", "Knee", "Ankle"):
            a, b = m.joint_names.index(side + joint), m.joint_names.index(other + joint)
            assert torch.allclose(jx[:, a], jq[:, b] * mirror, atol=1e-6), (side + joint)
    if arms:
        w = m.joint_names.index("LWrist")
        assert torch.allclose(jx[:, w], jq[:, w])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    m = load_body("full")
    q = m.zero_pose(5) + 0.1
    j = m.joints(q)
    mc = load_body("full", device="cuda")
    assert torch.allclose(mc.joints(q.cuda()).cpu(), j, atol=1e-5)


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_legs_name_each_ankle_and_the_joints_that_move_it(name):
    m = load_body(name)
    legs = {m.factors[i].name: (m.joint_names[j], [m.dof_names[d] for d in dofs]) for i, (j, dofs) in m.legs().items()}
    abd = {"paper8": [], "full": ["hip_abd"]}[name]  # the twist does not move a straight leg's ankle; the ankle's own joint neither
    assert legs == {f"{s}thigh": (f"{s.upper()}Ankle", [f"{s}hip_flex", *(s + a for a in abd), f"{s}knee"]) for s in "lr"}


@pytest.mark.parametrize("name", ["paper8", "full"])
def test_reach_puts_the_ankle_on_a_reachable_target(name):
    """Ankle targets of leg poses up to 0.8 rad from a standing start (the knee bent up to 1.6) are
    reached to within 1 cm, within the joint limits, and the rest of the body is left as it was."""
    m = load_body(name, height=1.7, dtype=torch.float64)
    g = torch.Generator().manual_seed(5)
    start = m.zero_pose(40)
    start[:, 2] = m.standing_height
    start[:, 3] = torch.rand(40, generator=g, dtype=start.dtype) * 6.0  # any heading
    for joint, dofs in m.legs().values():
        d = list(dofs)
        goal = start.clone()
        goal[:, d] = m.clamp(goal + (torch.rand(40, m.D, generator=g, dtype=start.dtype) * 1.6 - 0.8))[:, d]
        knee = d[-1]
        goal[:, knee] = torch.rand(40, generator=g, dtype=start.dtype) * 1.6
        target = m.joints(goal)[:, joint]
        got = m.reach(start, joint, dofs, target)
        err = (m.joints(got)[:, joint] - target).norm(dim=-1)
        assert err.max() < 0.01, err
        assert torch.equal(m.clamp(got), got)
        rest = [k for k in range(m.D) if k not in d]
        assert torch.equal(got[:, rest], start[:, rest])
    with pytest.raises(ValueError, match="not below"):
        m.reach(start, m.joint_names.index("LAnkle"), m.legs()[next(i for i, f in enumerate(m.factors) if f.name == "rthigh")][1], target)
