import math

import pytest
import torch

from _synthetic import maps_for, other_body, room_cameras
from mocap_torch.body import load_body
from mocap_torch.capture import Obstacle
from mocap_torch.render import hard_silhouette, project_parts
from mocap_torch.render.occluders import obstacle_depth
from mocap_torch.scores import (
    ChamferScore,
    FrameMaps,
    Likelihood,
    PixelScore,
    chamfer_score,
    dense_overlap,
    fuse,
    lattice_overlap,
    lookup,
    orientation_score,
    parse_scores,
    pixel_score,
)


@pytest.fixture(scope="module")
def frame():
    """A frame of a subject shaped unlike the model (taller, girthier), at a known pose."""
    truth = other_body("paper8")
    cams = room_cameras(320, 240)
    q = truth.zero_pose(1)
    n = truth.dof_names
    q[0, n.index("tx")], q[0, n.index("ty")], q[0, n.index("heading")] = 3.2, 2.8, 0.7
    q[0, n.index("lhip_flex")], q[0, n.index("rhip_flex")], q[0, n.index("rknee")] = 0.35, -0.3, 0.4
    maps = maps_for(truth, q, cams)
    model = load_body("paper8", height=1.82)
    q[0, n.index("tz")] = model.standing_height
    return model, maps, q


def _perturbed(model, q):
    """The true pose, then moved by 5, 10, 20 cm and turned by 10, 20 degrees."""
    out = [q[0]]
    for d in (0.05, 0.10, 0.20):
        for ax in (0, 1):
            p = q[0].clone()
            p[ax] += d
            out.append(p)
    for deg in (10, 20):
        p = q[0].clone()
        p[model.heading_dof] += math.radians(deg)
        out.append(p)
    return torch.stack(out)


@pytest.mark.parametrize("path", ["samples", "dense"])
@pytest.mark.parametrize("score", ["P", "C", "PC", "PCO"])
def test_true_pose_wins(frame, path, score):
    model, maps, q = frame
    qs = _perturbed(model, q)
    lik = Likelihood(model, scores=score, path=path)
    s = lik.scores(qs, maps)
    for name in ("P", "C"):
        if name in s:
            total = s[name].sum(1)
            assert int(total.argmax()) == 0, (name, total)
    lw = lik(qs, maps)
    assert int(lw.argmax()) == 0, lw
    assert torch.isfinite(lw).all()


def test_constant_shift_leaves_weights_unchanged():
    g = torch.Generator().manual_seed(0)
    s = {"P": torch.rand(30, 4, generator=g), "C": -5 * torch.rand(30, 4, generator=g), "O": -torch.rand(30, generator=g)}
    T = {"P": 0.02, "C": 1.0, "O": 0.05}
    w1 = torch.softmax(fuse(s, T), 0)
    w2 = torch.softmax(fuse({k: v + 3.7 for k, v in s.items()}, T), 0)
    assert torch.allclose(w1, w2, atol=1e-6)


def test_hidden_subject_gives_flat_finite_weights(frame):
    model, maps, q = frame
    empty = FrameMaps(
        maps.cameras,
        torch.zeros_like(maps.silhouette),
        torch.full_like(maps.distance, maps.max_distance),
        torch.zeros(4),
        maps.max_distance,
    )
    qs = _perturbed(model, q)
    for path in ("samples", "dense"):
        lw = Likelihood(model, scores="PC", path=path)(qs, empty)
        assert torch.isfinite(lw).all()
        w = torch.softmax(lw, 0)
        assert torch.allclose(w, torch.full_like(w, 1 / len(w)), atol=1e-5)


def test_camera_without_information_keeps_ranking(frame):
    model, maps, q = frame
    qs = _perturbed(model, q)
    lik = Likelihood(model, scores="PC")
    order = torch.argsort(lik(qs, maps))
    sil = maps.silhouette.clone()
    dist = maps.distance.clone()
    sil[2] = 0
    dist[2] = maps.max_distance
    area = sil.sum((1, 2, 3))
    blind = FrameMaps(maps.cameras, sil, dist, area, maps.max_distance)
    lw_blind = lik(qs, blind)
    # camera 2 contributes a constant: the others' ranking stands
    sub = FrameMaps(maps.cameras.select([0, 1, 3]), sil[[0, 1, 3]], dist[[0, 1, 3]], area[[0, 1, 3]], maps.max_distance)
    assert torch.allclose(torch.softmax(lw_blind, 0), torch.softmax(lik(qs, sub), 0), atol=1e-5)
    # and a dropped camera (weight 0) is the same as no camera
    dropped = FrameMaps(maps.cameras, maps.silhouette, maps.distance, maps.silhouette_area, maps.max_distance, torch.tensor([1.0, 1.0, 0.0, 1.0]))
    assert torch.allclose(torch.softmax(lik(qs, dropped), 0), torch.softmax(lik(qs, sub), 0), atol=1e-5)
    assert order[-1] == 0


def test_orientation_score():
    h = torch.tensor([0.0, 0.5, -0.5, math.pi, 2 * math.pi])
    o = orientation_score(h, torch.tensor([0.3, 0.0]))
    assert o[0] == 0 and o[4].abs() < 1e-9
    assert torch.allclose(o[1], o[2]) and o[1] < 0
    assert o[3] == pytest.approx(-(math.pi**2) * 0.3, rel=1e-5)
    assert (orientation_score(h, torch.zeros(2)) == 0).all()
    assert (orientation_score(h, None) == 0).all()


def test_parse_scores():
    assert parse_scores("PCO") == ("P", "C", "O")
    assert parse_scores("op") == ("P", "O")
    for bad in ("", "X", "PP", "PCX"):
        with pytest.raises(ValueError, match="PCO"):
            parse_scores(bad)


def test_modules_equal_functions(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="PC")
    caps, valid = lik._project(q, maps.cameras)
    o = lattice_overlap(caps, valid, lik.part_weight(None), maps.silhouette, maps.distance, 30.0, 6, 3, 6)
    assert torch.equal(PixelScore(0.1)(o.inter, o.area, maps.silhouette_area[:, None]), pixel_score(o.inter, o.area, maps.silhouette_area[:, None]))
    assert torch.equal(ChamferScore(1.0)(o.distance_sum, o.count), chamfer_score(o.distance_sum, o.count))
    # the likelihood's scores are the modules' on the kernel's sums
    s = lik.scores(q, maps)
    assert torch.allclose(s["P"], pixel_score(o.inter, o.area, maps.silhouette_area[:, None]).t(), atol=1e-6)
    assert torch.allclose(s["C"], chamfer_score(o.distance_sum, o.count).t(), atol=1e-6)
    with pytest.raises(ValueError, match="temperature"):
        PixelScore(0.0)


def test_lookup_modes_agree_at_pixel_centres():
    img = torch.rand(2, 1, 5, 7)
    pts = torch.tensor([[[[0.0, 0.0], [6.0, 4.0], [3.0, 2.0], [-3.0, 1.0]]] * 2])  # (1, 2, 4, 2)
    a = lookup(img, pts, outside=9.0, mode="nearest")
    b = lookup(img, pts, outside=9.0, mode="bilinear")
    assert torch.allclose(a, b, atol=1e-6)
    assert a[0, 0, 3] == 9.0
    with pytest.raises(ValueError, match="got"):
        lookup(img[0], pts, 0.0)


def test_partial_body_scores(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="PC")
    torso = model.factors[0].cumulative_parts
    s_part = lik.scores(q, maps, parts=torso)
    s_all = lik.scores(q, maps)
    # the torso alone explains less of the silhouette than the whole body
    assert (s_part["P"] < s_all["P"]).all()


def test_gradcheck_dense_scores():
    torch.manual_seed(0)
    model = load_body("paper8", dtype=torch.float64)
    cams = room_cameras(40, 30, dtype=torch.float64)
    q0 = model.zero_pose(1)
    q0[0, :2] = torch.tensor([3.5, 3.0], dtype=torch.float64)
    sil = torch.zeros(4, 1, 30, 40, dtype=torch.float64)
    sil[:, :, 8:25, 15:25] = 1
    dist = torch.rand(4, 1, 30, 40, dtype=torch.float64) * 5

    def f(q):
        k = model(q)
        o = dense_overlap(project_parts(k.axes, k.radii, cams), sil, dist, sigma=1.0)
        p = pixel_score(o.inter, o.area, sil.sum((1, 2, 3)))
        c = chamfer_score(o.distance_sum, o.count)
        return torch.cat([p.reshape(-1), c.reshape(-1)])

    q = q0.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(f, (q,), eps=1e-6, atol=1e-5)
    f(q).sum().backward()
    assert torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_bilinear_samples_have_gradients(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="PC", lookup="bilinear")
    q = q.clone().requires_grad_(True)
    s = lik.scores(q, maps)
    (s["P"].sum() + s["C"].sum()).backward()
    assert torch.isfinite(q.grad).all() and q.grad[0, :2].abs().sum() > 0


def test_union_gives_folding_no_gain(frame):
    """Summed over parts, a shin folded onto its thigh double counts silhouette pixels; the union does not."""
    model, maps, q = frame
    folded = q.clone()
    folded[0, model.dof_names.index("lknee")] = 2.5
    straight = q.clone()
    for union in (False, True):
        s = Likelihood(model, scores="P", union=union).scores(torch.cat([straight, folded]), maps)["P"].sum(1)
        if union:
            assert s[0] > s[1]
    # the union's model area is the hard silhouette's, the summed one larger
    k = model(folded)
    pr = project_parts(k.axes, k.radii, maps.cameras)
    hard = hard_silhouette(pr, 240, 320).float().sum((-2, -1))[0]
    lik = Likelihood(model, scores="P", union=True)
    caps, valid = lik._project(folded, maps.cameras)
    full = torch.ones(4, 1, 240, 320)  # everything silhouette: I = A
    for union, close in ((True, True), (False, False)):
        o = lattice_overlap(caps, valid, lik.part_weight(None), full, maps.distance, 30.0, 6, 3, 6, True, False, union)
        assert torch.allclose(o.inter, o.area)
        ratio = (o.area[:, 0] / hard).mean()
        assert (abs(ratio - 1) < 0.1) == close, (union, ratio)


def test_known_obstacles_hide_model_points(frame):
    model, maps, q = frame
    cams = maps.cameras
    # a wall-like box between camera 0 and the subject
    c0 = cams.centres[0]
    pel = model.joints(q)[0, 0]
    mid = (c0 + pel) / 2
    box = Obstacle(center=(float(mid[0]), float(mid[1]), 1.0), size=(0.4, 0.4, 2.0), yaw=0.0)
    depth = obstacle_depth(cams, [box], 240, 320)
    assert depth.shape == (4, 1, 240, 320)
    assert torch.isfinite(depth[0]).any() and torch.isinf(depth).any()
    # the box's depth at its centre pixel is about its distance along the optical axis
    uv, z = cams.project(mid.reshape(1, 3))
    u, v = uv[0, 0].round().long().tolist()
    assert abs(float(depth[0, 0, v, u]) - float(z[0, 0])) < 0.3
    # P of the true pose with the hidden part of the silhouette removed: knowing the occluder restores the score
    sil = maps.silhouette.clone()
    sil[0] = sil[0] * torch.isinf(depth[0])
    hidden = FrameMaps(cams, sil, maps.distance, sil.sum((1, 2, 3)), maps.max_distance)
    known = FrameMaps(cams, sil, maps.distance, sil.sum((1, 2, 3)), maps.max_distance, occluder_depth=depth)
    lik = Likelihood(model, scores="P")
    p_hidden = lik.scores(q, hidden)["P"][0, 0]
    p_known = lik.scores(q, known)["P"][0, 0]
    p_full = lik.scores(q, maps)["P"][0, 0]
    assert p_hidden < p_known
    assert abs(float(p_known - p_full)) < abs(float(p_hidden - p_full))


def test_an_overcounted_intersection_is_held_to_the_areas():
    """The lattice's I can pass the silhouette's area S (each point counts its whole cell); P then takes
    I = S and N = A - S, instead of N = 0 and P = I (the accuracy suite's folded legs: I 1411, S 1235)."""
    I, A, S = torch.tensor([1410.6]), torch.tensor([1573.5]), torch.tensor([1235.0])
    assert torch.allclose(pixel_score(I, A, S), S / (A - S + 1.0))
    assert torch.allclose(pixel_score(I, A, S, iou=True), S / (A + 1.0))
    assert torch.allclose(pixel_score(I, A, S, form="xor"), -(A - S) / 100.0)
    # within the areas nothing changes: N = A + S - 2 I
    I = torch.tensor([900.0])
    assert torch.allclose(pixel_score(I, A, S), I / (A + S - 2 * I + 1.0))
    # P never exceeds what exact pixel counts allow: min(A, S) / (|A - S| + 1)
    g = torch.Generator().manual_seed(0)
    I, A, S = (torch.rand(1000, generator=g) * 2000 for _ in range(3))
    assert (pixel_score(I, A, S) <= torch.minimum(A, S) / ((A - S).abs() + 1.0) * (1 + 1e-5)).all()


def test_p_is_capped_in_each_camera():
    """``p_max``: where N comes near 0 (S1: I = S = 1033, A = 1041, N = 8) the paper's P would be 111 in
    that camera; capped, it is ``p_max`` (the default 10), and P below the cap is as it was."""
    from mocap_torch.scores import LikelihoodSettings
    from mocap_torch.scores.modules import PixelScore

    I, A, S = torch.tensor([1039.2, 800.0]), torch.tensor([1041.3, 1000.0]), torch.tensor([1033.0, 1033.0])
    free = pixel_score(I, A, S)
    assert float(free[0]) == pytest.approx(1033.0 / 9.3, rel=1e-3)
    capped = pixel_score(I, A, S, p_max=10.0)
    assert float(capped[0]) == 10.0 and float(capped[1]) == pytest.approx(float(free[1]))
    assert LikelihoodSettings().p_max == 10.0
    assert torch.equal(PixelScore(0.3, "paper", 10.0)(I, A, S), capped)
    assert torch.equal(pixel_score(I, A, S, form="xor", p_max=10.0), pixel_score(I, A, S, form="xor"))  # the fit's form: not capped
    with pytest.raises(ValueError, match="p_max"):
        LikelihoodSettings(p_max=0.0)
