"""The subject's body shape: factors that change lengths, their file, and the fit that recovers them."""

import dataclasses
import json

import pytest
import torch

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body, read_shape, write_shape
from mocap_torch.refine import fit_shape, girth_from_area
from mocap_torch.scores import FrameStack, Likelihood


def test_factors_scale_their_segments():
    ref = load_body("full")
    body = load_body("full", shape={"thigh": 1.1, "forearm": 0.9, "girth": 1.2})
    a, b = ref.segment_lengths(), body.segment_lengths()
    assert b["thigh"] == pytest.approx(1.1 * a["thigh"], rel=1e-5)
    assert b["forearm"] == pytest.approx(0.9 * a["forearm"], rel=1e-5)
    assert b["shin"] == pytest.approx(a["shin"], rel=1e-6) and b["trunk"] == pytest.approx(a["trunk"], rel=1e-6)
    assert torch.allclose(body.radii, 1.2 * ref.radii)
    # the standing height follows the legs: the feet stay on the floor
    assert load_body("full", shape={"thigh": 1.1}).standing_height == pytest.approx(ref.standing_height + 0.1 * a["thigh"], abs=1e-4)
    with pytest.raises(ValueError, match="unknown body segments"):
        load_body("paper8", shape={"forearm": 1.1})  # paper8 has no arms
    with pytest.raises(ValueError, match="between 0.5 and 2"):
        load_body("paper8", shape={"thigh": 3.0})


def test_shape_is_differentiable_and_set_in_place():
    body = load_body("paper8")
    s = torch.ones(len(body.shape_names), requires_grad=True)
    body(body.zero_pose(2), shape=s).joints[:, body.joint_names.index("LAnkle"), 2].sum().backward()
    g = dict(zip(body.shape_names, s.grad.tolist()))
    assert g["thigh"] < 0 and g["shin"] < 0 and g["trunk"] == 0  # longer legs put the ankle lower
    radii = body.radii
    body.set_shape({"girth": 1.1})
    assert body.radii is radii and float(body.radii[0, 0]) == pytest.approx(0.13 * 1.1, rel=1e-5)


def test_shape_file_round_trip(tmp_path):
    body = load_body("paper8", height=1.8, shape={"thigh": 1.05, "trunk": 0.95})
    rec = write_shape(tmp_path / "body_shape.json", body, [0, 5], (10.0, 8.0), 1.5)
    assert rec["lengths_m"]["thigh"] == pytest.approx(body.segment_lengths()["thigh"], abs=1e-5) and "girth_area" not in rec
    girth = {"given": 1.0, "measured": 1.1, "area_ratio": 0.91}
    assert write_shape(tmp_path / "g.json", body, [0], (1.0, 1.0), 0.1, girth=girth)["girth_area"] == girth
    assert json.loads((tmp_path / "g.json").read_text())["girth_area"] == girth
    other = load_body("paper8", height=1.8)
    other.set_shape(read_shape(tmp_path / "body_shape.json", other))
    assert other.segment_lengths() == pytest.approx(body.segment_lengths(), abs=1e-4)
    with pytest.raises(ValueError, match="full"):
        read_shape(tmp_path / "body_shape.json", load_body("full"))
    (tmp_path / "bad.json").write_text(json.dumps({"model": "paper8", "shape": {"thigh": "x"}}))
    with pytest.raises(ValueError, match="bad.json"):
        read_shape(tmp_path / "bad.json", other)


def test_fit_recovers_leg_and_trunk_lengths():
    """A subject drawn by our own rasteriser with longer legs and a shorter trunk: the fit finds them from the table
    (and, by default, the legs alone).

    The thigh/shin split, the hip width and the girth are not fitted (see fit_shape): silhouettes
    at 320x240 do not tell them apart; legs and trunk are what put the joints.
    """
    torch.set_num_threads(1)
    truth = {"thigh": 1.07, "shin": 1.07, "trunk": 0.93}
    subject = load_body("paper8", shape=truth)
    cams = room_cameras(320, 240)
    q = walk(load_body("paper8"), 40)[::5].clone()
    q[:, 2] = subject.standing_height - 0.02
    maps = [maps_for(subject, q[i : i + 1], cams) for i in range(len(q))]
    model = load_body("paper8")
    q0 = q.clone()
    q0[:, 2] = model.standing_height - 0.02  # the filter's estimate of a body it thinks is shorter
    # the trunk is asked for here: the default fits the legs alone (on the suite a fitted trunk was no better than the table)
    fit = fit_shape(Likelihood(model, scores="PC"), q0, maps, model.max_step(30.0), prior=0.0, groups=(("thigh", "shin"), ("trunk",)))
    assert fit.objective[1] < fit.objective[0]
    for name in truth:  # within 2.5 % (the table is 7 % off)
        assert fit.shape[name] == pytest.approx(truth[name], rel=0.025), fit.shape
    assert fit.lengths["thigh"] == pytest.approx(subject.segment_lengths()["thigh"], rel=0.025)


def test_default_fit_leaves_the_trunk():
    torch.set_num_threads(1)
    subject = load_body("paper8", shape={"thigh": 1.07, "shin": 1.07})
    cams = room_cameras(320, 240)
    q = walk(load_body("paper8"), 40)[::10].clone()
    q[:, 2] = subject.standing_height - 0.02
    maps = [maps_for(subject, q[i : i + 1], cams) for i in range(len(q))]
    model = load_body("paper8")
    fit = fit_shape(Likelihood(model, scores="PC"), q.clone(), maps, model.max_step(30.0), prior=0.0)
    assert fit.shape["trunk"] == 1.0 and fit.shape["thigh"] == fit.shape["shin"] == pytest.approx(1.07, rel=0.03), fit.shape


def test_the_trunk_traded_for_the_legs_keeps_the_stature():
    """``trade="trunk"`` (paper8's default): a subject of the table's stature with longer legs and a shorter trunk.
    The one leg factor moves the trunk against it: both come out near the truth and the stature stays the table's."""
    from mocap_torch.refine import _stature, _stature_kept

    torch.set_num_threads(1)
    model = load_body("paper8")
    names = model.shape_names
    base = torch.tensor([model.shape[n] for n in names], dtype=model.dtype)
    legs = torch.tensor([1.0 if n in ("thigh", "shin") else 0.0 for n in names], dtype=model.dtype)
    coupled = _stature_kept(model, base, legs[None], names.index("trunk"))[0]
    assert float(coupled[names.index("trunk")]) < -1.0  # the trunk, shorter than the legs, moves further
    v = 0.07
    truth = {n: float(x) for n, x in zip(names, base * torch.exp(v * coupled))}
    subject = load_body("paper8", shape=truth)
    assert abs(subject.stature() - model.stature()) < 0.01 and truth["thigh"] > 1.07 and truth["trunk"] < 0.9  # to first order: 6 mm taller
    cams = room_cameras(320, 240)
    q = walk(load_body("paper8"), 40)[::5].clone()
    q[:, 2] = subject.standing_height - 0.02
    maps = [maps_for(subject, q[i : i + 1], cams) for i in range(len(q))]
    q0 = q.clone()
    q0[:, 2] = model.standing_height - 0.02
    fit = fit_shape(Likelihood(model, scores="PC"), q0, maps, model.max_step(30.0), prior=0.0, trade="trunk")
    assert fit.objective[1] < fit.objective[0]
    for name in ("thigh", "shin", "trunk"):  # within 3 % (the table is 7-11 % off)
        assert fit.shape[name] == pytest.approx(truth[name], rel=0.03), fit.shape
    assert abs(_stature(model, torch.tensor([fit.shape[n] for n in names], dtype=model.dtype)) - model.stature()) < 0.015
    with pytest.raises(ValueError, match="not a segment"):
        fit_shape(Likelihood(model, scores="PC"), q0[:2], maps[:2], model.max_step(30.0), trade="arm")


@pytest.mark.parametrize("girth", [0.85, 1.25])
def test_the_girth_comes_from_the_silhouettes_area(girth):
    """A full-body subject drawn girthier or slimmer than the table (the suite's girths span 0.8-1.3), its poses
    known to a few centimetres and degrees: the area-matched girth comes within 0.04 of the truth; the body
    keeps its own girth. With fewer than three frames seen by two cameras there is nothing to measure."""
    torch.set_num_threads(1)
    subject = load_body("full", shape={"girth": girth})
    cams = room_cameras(320, 240)
    model = load_body("full")
    q = model.zero_pose(6)
    n = model.dof_names
    q[:, n.index("tx")] = torch.linspace(2.0, 3.5, 6)
    q[:, n.index("ty")] = 3.0
    q[:, n.index("tz")] = subject.standing_height - 0.02
    q[:, n.index("heading")] = torch.linspace(-0.5, 0.5, 6)
    maps = [maps_for(subject, q[i : i + 1], cams) for i in range(len(q))]
    off = q.clone()  # the filter's estimates: 3 cm and 0.1 rad off
    off[:, n.index("tx")] += 0.03
    off[:, n.index("heading")] += 0.1
    lik = Likelihood(model, scores="PC")
    g, ratio = girth_from_area(lik, off, maps)
    assert g == pytest.approx(girth, abs=0.04) and ratio == pytest.approx(1 / girth, rel=0.1)
    assert model.shape["girth"] == 1.0  # measured, not taken
    empty = [dataclasses.replace(m, silhouette_area=torch.zeros_like(m.silhouette_area)) for m in maps]
    assert girth_from_area(lik, off, empty) == (None, None)


@pytest.mark.parametrize("share_cameras", [True, False])
def test_frames_objective_is_each_frames_objective(share_cameras):
    """The fit's batched objective (every frame's cameras one lattice pass) against objective() frame by frame:
    the values, and the gradients in the shape and the poses, on frames that differ (one with a camera dropped).
    Without shared cameras it falls back to the frame-by-frame loop."""
    torch.set_num_threads(1)
    subject = load_body("full", shape={"thigh": 1.06, "shin": 1.06})
    q = walk(load_body("full"), 30)[::10].clone()
    q[:, 2] = subject.standing_height - 0.02
    cams = room_cameras(160, 120)
    maps = [maps_for(subject, q[i : i + 1], cams if share_cameras else room_cameras(160, 120)) for i in range(len(q))]
    maps[1] = dataclasses.replace(maps[1], camera_weight=torch.tensor([1.0, 0.0, 1.0, 1.0]))
    model = load_body("full")
    lik = Likelihood(model, scores="PC", n_along=10, n_across=7, n_outline=10)
    base = torch.tensor([model.shape[n] for n in model.shape_names]) * 1.04
    q0 = q + 0.02

    def both(p_form):
        out = []
        for batched in (False, True):
            shape, qq = base.clone().requires_grad_(True), q0.clone().requires_grad_(True)
            if batched:
                obj = lik.frames_objective(qq, FrameStack.of(maps), shape=shape, p_form=p_form)
            else:
                obj = torch.cat([lik.objective(qq[i : i + 1], m, shape=shape, use_orientation=False, p_form=p_form) for i, m in enumerate(maps)])
            obj.sum().backward()
            out.append((obj.detach(), shape.grad, qq.grad))
        return out

    for p_form in ("xor", None):
        (a, ga_s, ga_q), (b, gb_s, gb_q) = both(p_form)
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-5), (a, b)
        assert len(set(a.tolist())) == len(a)  # the frames really differ
        assert torch.allclose(ga_s, gb_s, rtol=1e-4, atol=1e-4) and torch.allclose(ga_q, gb_q, rtol=1e-4, atol=1e-4)
        assert float(ga_s.abs().sum()) > 0
    with pytest.raises(ValueError, match="one frame's maps per pose"):
        lik.frames_objective(q0, FrameStack.of(maps[:2]))
