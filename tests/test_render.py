import pytest
import torch

from _synthetic import room_cameras
from mocap_torch.body import load_body
from mocap_torch.render import (
    hard_silhouette,
    project_parts,
    sample_points,
    signed_distance,
    soft_outline,
    soft_silhouette,
)


@pytest.fixture(scope="module")
def scene():
    body = load_body("full")
    cams = room_cameras(160, 120)
    q = body.zero_pose(3)
    q[:, :2] = torch.tensor([[3.5, 3.0], [2.5, 2.0], [4.0, 3.5]])
    q[:, body.dof_names.index("lshoulder_abd")] = 0.6
    q[:, body.dof_names.index("rhip_flex")] = 0.5
    return body, cams, q


def test_shapes(scene):
    body, cams, q = scene
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    assert pr.ends.shape == (3, 4, body.L, 2, 2)
    assert pr.radii.shape == (3, 4, body.L, 2)
    assert soft_silhouette(pr, 120, 160).shape == (3, 4, 120, 160)
    assert soft_silhouette(pr, 120, 160, per_part=True).shape == (3, 4, body.L, 120, 160)
    assert soft_outline(pr, 120, 160).shape == (3, 4, 120, 160)
    assert hard_silhouette(pr, 120, 160).dtype == torch.bool
    sp = sample_points(pr, 6, 3, 5)
    assert sp.inner.shape == (3, 4, body.L, 18, 2)
    assert sp.area.shape == (3, 4, body.L, 18)
    assert sp.outline.shape == (3, 4, body.L, 10, 2)


def test_bad_shapes():
    cams = room_cameras()
    with pytest.raises(ValueError, match="got"):
        project_parts(torch.zeros(2, 3, 3), torch.zeros(3, 2), cams)


def test_soft_area_close_to_hard(scene):
    body, cams, q = scene
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    hard = hard_silhouette(pr, 120, 160).float().sum((-2, -1))
    soft = soft_silhouette(pr, 120, 160).sum((-2, -1))
    assert (hard > 50).all()
    assert torch.allclose(soft, hard, rtol=0.06)


def test_sample_area_matches_each_part(scene):
    body, cams, q = scene
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    hard = hard_silhouette(pr, 120, 160, per_part=True).float().sum((-2, -1))  # (P, V, L)
    sp = sample_points(pr, 8, 4, 8)
    est = sp.area.sum(-1)
    big = hard > 40  # pixel counts of tiny parts are too coarse to compare
    assert big.sum() > 20
    rel = (est[big] - hard[big]).abs() / hard[big]
    assert rel.mean() < 0.1, rel


def test_samples_lie_inside_and_on_outline(scene):
    body, cams, q = scene
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    sp = sample_points(pr)
    sd_in = signed_distance(pr, sp.inner)  # (P, V, L, P', V', L', S)? no: per own part below
    # distance of each part's samples to that same part
    P, V, L = pr.valid.shape
    idx = torch.arange(L)
    own_in = torch.stack([sd_in[p, v][idx, p, v, idx] for p in range(P) for v in range(V)])
    sd_out = signed_distance(pr, sp.outline)
    own_out = torch.stack([sd_out[p, v][idx, p, v, idx] for p in range(P) for v in range(V)])
    assert (own_in <= 1e-3).all()
    assert own_out.abs().max() < 1.0


def test_gradients_finite_and_nonzero(scene):
    body, cams, q = scene
    q = q[:1].clone().requires_grad_(True)
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    target = torch.zeros(4, 120, 160)
    target[:, 40:100, 60:100] = 1
    loss = ((soft_silhouette(pr, 120, 160)[0] - target) ** 2).sum() + soft_outline(pr, 120, 160).sum()
    loss.backward()
    g = q.grad
    assert torch.isfinite(g).all()
    assert g[0, :3].abs().sum() > 0  # the torso position moves the silhouette


def test_batched_equals_loop(scene):
    body, cams, q = scene
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    s = soft_silhouette(pr, 60, 80)
    for i in range(q.shape[0]):
        ki = body(q[i : i + 1])
        si = soft_silhouette(project_parts(ki.axes, ki.radii, cams), 60, 80)
        assert torch.allclose(si[0], s[i], atol=1e-6)


def test_behind_camera_is_invalid():
    body = load_body("paper8")
    cams = room_cameras()
    q = body.zero_pose(1)
    q[0, :2] = torch.tensor([-5.0, -5.0])  # outside the room, behind camera 1
    k = body(q)
    pr = project_parts(k.axes, k.radii, cams)
    assert not pr.valid[0, 0].any()
    assert hard_silhouette(pr, 120, 160)[0, 0].sum() == 0
    sp = sample_points(pr)
    assert sp.area[0, 0].sum() == 0


def test_overlay_mask_is_the_hard_silhouette(scene):
    """The overlay's model mask (each part tested in its box only, all boxes in one batch) is
    ``hard_silhouette``'s to the pixel: bodies in the room, one partly out of the image, one behind a camera."""
    from mocap_torch.render.draw import _model_mask

    body, cams, q = scene
    q = torch.cat([q, q[:1], q[:1]])
    q[3, :2] = torch.tensor([0.2, 0.3])  # at the room's corner: partly outside some views
    q[4, :2] = torch.tensor([-5.0, -5.0])  # behind camera 1
    g = torch.Generator().manual_seed(0)
    limbs = torch.rand(q.shape[0], body.D - 6, generator=g, dtype=q.dtype)
    q[:, 6:] = body.lower[6:] + limbs * (body.upper[6:] - body.lower[6:])
    for i in range(q.shape[0]):
        k = body(q[i : i + 1])
        pr = project_parts(k.axes, k.radii, cams)
        ref = hard_silhouette(pr, 120, 160)[0].numpy()
        mask = _model_mask(pr, 4, 120, 160)
        assert (mask == ref).all()
        assert i == 4 or ref.sum() > 50


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(scene):
    body, cams, q = scene
    k = body(q)
    s = soft_silhouette(project_parts(k.axes, k.radii, cams), 60, 80)
    bc = load_body("full", device="cuda")
    kc = bc(q.cuda())
    sc = soft_silhouette(project_parts(kc.axes, kc.radii, cams.to("cuda")), 60, 80)
    assert torch.allclose(sc.cpu(), s, atol=1e-4)


def test_overlay_video_written_by_its_thread(scene, tmp_path):
    """``overlay.mp4`` drawn and encoded on a thread of its own: every frame queued is in the file, in
    order; an error there reaches the caller and leaves no file; an aborted one leaves none either."""
    import av

    from mocap_torch.outputs import VideoWriter

    body, cams, q = scene
    images = torch.rand(4, 3, 120, 160)
    w = VideoWriter(tmp_path / "overlay.mp4", 30.0, scale=1.0, queue=2)
    for i in range(12):  # more than the queue holds: add() waits for the thread
        w.add(images * (i / 12.0), cams, body, q[0])
    w.close()
    with av.open(str(tmp_path / "overlay.mp4")) as v:
        means = [f.to_ndarray(format="gray").mean() for f in v.decode(video=0)]
    assert len(means) == 12 and all(b > a for a, b in zip(means, means[1:]))  # each frame brighter: in order

    bad = VideoWriter(tmp_path / "bad.mp4", 30.0, scale=1.0)
    bad.add(images, cams, body, q[0])
    bad.add(torch.rand(4, 3, 120), cams, body, q[0])  # not (V, C, H, W): fails on the thread
    with pytest.raises(RuntimeError, match="overlay video"):
        for _ in range(50):  # raised by a later add() or by close()
            bad.add(images, cams, body, q[0])
        bad.close()
    assert not [p for p in tmp_path.iterdir() if "bad" in p.name]  # nor its hidden temporary file

    dropped = VideoWriter(tmp_path / "dropped.mp4", 30.0, scale=1.0)
    for _ in range(3):
        dropped.add(images, cams, body, q[0])
    dropped.abort()
    assert not [p for p in tmp_path.iterdir() if "dropped" in p.name] and not dropped._thread.is_alive()
