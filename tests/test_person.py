"""The person model (observe.silhouette=person, the cache beside the run) and the 2D keypoint score K.

Tests that run the model itself need the optional extra (``pip install -e ".[person]"``)
and skip without it; the rest use a stand-in detector.
"""

import math
import shutil

import numpy as np
import pytest
import torch

from _synthetic import maps_for, other_body, room_cameras
from mocap_torch.body import load_body
from mocap_torch.capture import load_capture
from mocap_torch.observe import SILHOUETTE_SOURCES, ObservationModel, ObserveSettings, combine_person, observe
from mocap_torch.observe import person as pm
from mocap_torch.scores import FrameMaps, Likelihood, keypoint_score, parse_scores
from mocap_torch.synth import cached_scene


# ----------------------------------------------------------------------------- K's kernel
def _naive_k(uv, visible, kp, scale, jw):
    P, V, J, _ = uv.shape
    out = torch.zeros(P, V, dtype=torch.float64)
    for p in range(P):
        for v in range(V):
            num = den = 0.0
            for j in range(J):
                c = float(kp[v, j, 2]) * float(jw[j]) * float(visible[p, v, j])
                d2 = float(((uv[p, v, j] - kp[v, j, :2]) ** 2).sum()) / float(scale[v]) ** 2
                num += c * math.log1p(d2)
                den += c
            out[p, v] = -num / max(den, 1e-6)
    return out


def test_keypoint_kernel_matches_a_naive_loop():
    g = torch.Generator().manual_seed(0)
    P, V, J = 7, 3, 9
    uv = torch.rand(P, V, J, 2, generator=g, dtype=torch.float64) * 100
    kp = torch.cat([torch.rand(V, J, 2, generator=g, dtype=torch.float64) * 100, torch.rand(V, J, 1, generator=g, dtype=torch.float64)], -1)
    kp[1, :, 2] = 0.0  # a camera without keypoints scores 0
    visible = torch.rand(P, V, J, generator=g) > 0.2
    scale = torch.tensor([5.0, 7.0, 11.0], dtype=torch.float64)
    jw = (torch.rand(J, generator=g) > 0.3).double()
    got = keypoint_score(uv, visible, kp, scale, jw)
    assert got.shape == (P, V)
    torch.testing.assert_close(got, _naive_k(uv, visible, kp, scale, jw))
    assert (got[:, 1] == 0).all()


# ----------------------------------------------------------------------------- K through the likelihood
@pytest.fixture(scope="module")
def frame():
    truth = other_body("paper8")
    cams = room_cameras(320, 240)
    q = truth.zero_pose(1)
    n = truth.dof_names
    q[0, n.index("tx")], q[0, n.index("ty")], q[0, n.index("heading")] = 3.2, 2.8, 0.7
    q[0, n.index("lhip_flex")], q[0, n.index("rhip_flex")], q[0, n.index("rknee")] = 0.35, -0.3, 0.4
    maps = maps_for(truth, q, cams)
    uv, _ = cams.project(truth.joints(q)[0])  # (J, V, 2)
    kp = torch.cat([uv.transpose(0, 1), torch.ones(len(cams), uv.shape[0], 1)], -1)
    size = torch.full((len(cams),), 100.0)
    maps = FrameMaps(maps.cameras, maps.silhouette, maps.distance, maps.silhouette_area, maps.max_distance, keypoints=kp, keypoint_size=size)
    model = load_body("paper8", height=1.82)
    q[0, n.index("tz")] = model.standing_height
    return model, maps, q


def _moved(model, q):
    out = [q[0]]
    for d in (0.05, 0.10, 0.20):
        p = q[0].clone()
        p[0] += d
        out.append(p)
    p = q[0].clone()
    p[model.dof_names.index("lknee")] += 0.6
    out.append(p)
    return torch.stack(out)


def test_scores_accept_k():
    assert parse_scores("PCOK") == ("P", "C", "O", "K")
    assert parse_scores("kp") == ("P", "K")
    with pytest.raises(ValueError, match="K"):
        parse_scores("PX")


def test_k_prefers_the_true_pose(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="K")
    qs = _moved(model, q)
    k = lik.scores(qs, maps)["K"]
    assert k.shape == (len(qs), len(maps.cameras))
    assert int(k.sum(1).argmax()) == 0
    w = lik(qs, maps)
    assert int(w.argmax()) == 0
    # K is fused with its own temperature, as P, C and O
    hot = Likelihood(model, scores="K", temperatures=type(lik.settings.temperatures)(K=5.0))
    assert (w.max() - w.min()) > (hot(qs, maps).max() - hot(qs, maps).min())


def test_k_with_every_score_and_the_objective(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="PCOK")
    qs = _moved(model, q)
    s = lik.scores(qs, maps, displacement=torch.tensor([0.1, 0.0, 0.0]))
    assert set(s) == {"P", "C", "O", "K"}
    qg = qs.clone().requires_grad_(True)
    obj = lik.objective(qg, maps)
    obj.sum().backward()
    assert torch.isfinite(qg.grad).all() and qg.grad.abs().sum() > 0
    # without keypoints in the frame K is left out, not an error
    bare = FrameMaps(maps.cameras, maps.silhouette, maps.distance, maps.silhouette_area, maps.max_distance)
    assert "K" not in lik.scores(qs, bare)


def test_compiled_k_matches_eager(frame):
    model, maps, q = frame
    qs = _moved(model, q)
    eager = Likelihood(model, scores="K").scores(qs, maps)["K"]
    compiled = Likelihood(model, scores="K", compile=True)
    torch.testing.assert_close(compiled.scores(qs, maps)["K"], eager)
    torch.testing.assert_close(compiled.scores(qs[:3], maps)["K"], eager[:3])  # another particle count, the same graph


def test_k_counts_only_the_joints_of_the_partial_body(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="K")
    torso = model.factors[0].cumulative_parts
    w = lik.joint_weight(torso)
    names = model.joint_names
    assert w[names.index("Pelvis")] == 1 and w[names.index("LHip")] == 1
    assert w[names.index("LKnee")] == 0  # the hip flexion places it: not the torso factor's
    assert w[names.index("LAnkle")] == 0
    # moving a knee changes no torso-factor K
    qs = _moved(model, q)
    k = lik.scores(qs, maps, parts=torso)["K"]
    torch.testing.assert_close(k[0], k[-1])
    assert lik.joint_weight(None).sum() == len(names)


def test_k_reads_a_mirrored_detection_alike(frame):
    model, maps, q = frame
    lik = Likelihood(model, scores="K")
    mirrored = maps.keypoints[:, lik._mirror()]
    m2 = FrameMaps(maps.cameras, maps.silhouette, maps.distance, maps.silhouette_area, maps.max_distance, keypoints=mirrored, keypoint_size=maps.keypoint_size)
    qs = _moved(model, q)
    torch.testing.assert_close(lik.scores(qs, maps)["K"], lik.scores(qs, m2)["K"])
    strict = Likelihood(model, scores="K", keypoint_mirror=False)
    assert not torch.allclose(strict.scores(qs, maps)["K"], strict.scores(qs, m2)["K"])


# ----------------------------------------------------------------------------- mapping and the subject rule
def _landmarks(V=2):
    lm = torch.zeros(V, 33, 3)
    for i in range(33):
        lm[:, i, 0] = 100 + i
        lm[:, i, 1] = 50 + 3 * i
        lm[:, i, 2] = 0.9
    return lm


def test_map_keypoints_follows_the_table():
    body = load_body("paper8")
    lm = _landmarks()
    lm[1, 25, 2] = 0.2  # an unsure left knee
    kp, size = pm.map_keypoints(lm, body.joint_names, 0.5)
    names = list(body.joint_names)
    pel = kp[0, names.index("Pelvis")]
    assert torch.allclose(pel[:2], 0.5 * lm[0, [23, 24], :2].mean(0)) and pel[2] == pytest.approx(0.9)
    assert kp[0, names.index("LHip"), 2] == pytest.approx(0.45)  # half weight
    assert kp[0, names.index("Head"), 2] == 0  # not mapped
    assert kp[1, names.index("LKnee"), 2] == 0 and kp[0, names.index("LKnee"), 2] > 0
    assert (size > 1).all()
    nobody = torch.full_like(lm, float("nan"))
    kp2, _ = pm.map_keypoints(nobody, body.joint_names, 0.5)
    assert (kp2[..., 2] == 0).all() and torch.isfinite(kp2).all()


def test_only_the_detection_that_agrees_with_the_estimate_counts():
    lm = _landmarks(2)
    projected = lm[:, [11, 12, 23, 24, 25, 27], :2].clone()  # the estimate's joints where camera 0's detection is
    projected[1] += 300.0  # camera 1 saw someone else
    assert pm.agrees_with_estimate(lm, projected).tolist() == [True, False]
    assert not pm.agrees_with_estimate(torch.full_like(lm, float("nan")), projected).any()


def test_without_an_estimate_the_person_most_cameras_agree_on_counts():
    """A bystander near one camera is that camera's detection; the rays through the torsos of the
    other three meet at the subject, so that camera is left out. Two detections are both kept."""
    from mocap_torch.synth import build_scene

    cams = build_scene(preset="open", frames=1).cameras.to(dtype=torch.float32)
    subject = torch.tensor([[3.4, 2.9, 1.35], [3.6, 2.9, 1.35], [3.4, 3.0, 0.9], [3.6, 3.0, 0.9]])  # shoulders, hips
    bystander = subject + torch.tensor([2.4, 2.0, 0.0])
    lm = torch.zeros(4, 33, 3)
    for v in range(4):
        uv, _ = cams.project(bystander if v == 2 else subject)  # (4, V, 2)
        lm[v, list(pm.CORE), :2] = uv[:, v]
        lm[v, list(pm.CORE), 2] = 0.9
    assert pm.consistent_views(lm, cams).tolist() == [True, True, False, True]
    two = lm.clone()
    two[[0, 3]] = float("nan")
    assert pm.consistent_views(two, cams).tolist() == [False, True, True, False]  # nothing to tell them apart by


def test_detections_follow_frames_decoded_smaller():
    """A video decoded at 1/4 (capture.reduce): the keypoints in its pixels, the masks as they were."""
    kp = np.full((2, 3, 33, 3), np.nan, np.float32)
    kp[:, :2] = 1.0
    kp[:, :2, :, :2] = 400.0
    d = pm.PersonDetections(0, kp, np.ones((2, 3, 12, 16), bool), (16, 12), "x")
    r = d.reduced(4)
    assert np.allclose(r.keypoints[:, :2, :, :2], 100.0) and np.allclose(r.keypoints[:, :2, :, 2], 1.0)
    assert np.isnan(r.keypoints[:, 2]).all() and r.masks is d.masks and d.reduced(1) is d
    assert np.allclose(d.keypoints[:, :2, :, :2], 400.0)  # the original untouched


def test_restrict_to_person_drops_the_other_blob():
    m = np.zeros((60, 80), bool)
    m[10:40, 10:20] = True  # the detected person
    m[10:40, 60:70] = True  # somebody else
    out = pm.restrict_to_person(m, (20.0, 20.0, 40.0, 80.0), 0.5)
    assert out[20, 15] and not out[20, 65]


# ----------------------------------------------------------------------------- the silhouette source
def test_silhouette_choices_are_validated():
    assert SILHOUETTE_SOURCES == ("auto", "background", "person", "masks")
    for s in SILHOUETTE_SOURCES:
        assert ObserveSettings(silhouette=s).silhouette == s
    with pytest.raises(ValueError, match="auto"):
        ObserveSettings(silhouette="plate")
    with pytest.raises(ValueError, match="person_band"):
        ObserveSettings(person_band=-1)


def test_silhouette_sources():
    V, H, W = 2, 48, 64
    g = torch.Generator().manual_seed(1)
    bg = torch.rand(V, 3, H, W, generator=g) * 0.2
    img = bg.clone()
    img[:, :, 10:40, 20:30] = 0.9  # the subject
    img[:, :, 5:10, 50:60] = 0.9  # a shadow the person model does not have
    person = torch.zeros(V, 1, H // 2, W // 2)
    person[:, :, 5:20, 10:15] = 1.0
    found = torch.tensor([True, False])
    kw = dict(scale=0.5, morph_kernel=1)
    b = observe(img, None, bg, ObserveSettings(silhouette="background", **kw)).silhouette
    assert b[0, 0, 3, 27] == 1  # the shadow is foreground
    p = observe(img, None, None, ObserveSettings(silhouette="person", **kw), person=person, person_found=found).silhouette
    assert p[0].sum() == 15 * 5 and p[1].sum() == 0  # nobody found: empty
    a = observe(img, None, bg, ObserveSettings(silhouette="auto", **kw), person=person, person_found=found).silhouette
    assert torch.equal(a[0], p[0]) and torch.equal(a[1], b[1])  # the model where it found the subject, else the difference
    torch.testing.assert_close(a.bool(), combine_person(b.bool(), person.bool(), found, 0))
    masks = torch.zeros(V, 1, H, W)
    masks[:, :, 0:4, 0:4] = 1
    m = observe(img, masks, bg, ObserveSettings(silhouette="auto", **kw), person=person).silhouette
    assert m.sum() == V * 4  # the masks win in auto
    assert observe(img, masks, bg, ObserveSettings(silhouette="background", **kw)).silhouette.sum() == b.sum()
    with pytest.raises(ValueError, match="masks"):
        observe(img, None, bg, ObserveSettings(silhouette="masks", **kw))
    with pytest.raises(ValueError, match="person"):
        observe(img, None, bg, ObserveSettings(silhouette="person", **kw))
    om = ObservationModel(ObserveSettings(silhouette="background", **kw), background=bg)
    assert torch.equal(om(img, masks).silhouette, b)  # background: the plate even when masks are given


# ----------------------------------------------------------------------------- the cache
class _Stand_in:
    """A detector that reports a fixed person in every view, and counts its calls."""

    name = "stand-in"
    fingerprint = "stand-in-1"

    def __init__(self):
        self.calls = 0

    def __call__(self, v, image):
        self.calls += 1
        H, W = image.shape[:2]
        lm = _landmarks(1)[0].numpy()
        mask = np.zeros((H, W), np.float32)
        mask[60:200, 100:140] = 1.0
        return lm, mask


class _Refuses:
    fingerprint = "stand-in-1"

    def __call__(self, v, image):
        raise AssertionError("the detector ran again: the cache was not reused")


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory):
    src = cached_scene(preset="home", frames=12, seed=0)
    dst = tmp_path_factory.mktemp("scene") / "cap"
    shutil.copytree(src, dst)
    return dst


def test_keypoints_are_cached_beside_the_run_and_reused(small_scene, tmp_path):
    cap = load_capture(small_scene)
    size = (cap.image_size[0] // 2, cap.image_size[1] // 2)
    det = _Stand_in()
    d = pm.person_detections(cap, size, 0, 4, run_dir=tmp_path, detector=det, progress=False, shared_cache=False)
    assert det.calls == 4 * len(cap.camera_names)
    assert (tmp_path / "person.npz").is_file()
    assert d.frames == 4 and d.found.all() and d.masks.shape == (4, len(cap.camera_names), size[1], size[0])
    again = pm.person_detections(cap, size, 0, 4, run_dir=tmp_path, detector=_Refuses(), progress=False, shared_cache=False)
    np.testing.assert_array_equal(again.keypoints, d.keypoints)
    np.testing.assert_array_equal(again.masks, d.masks)
    kp, m, found = again.frame(2)
    assert kp.shape == (len(cap.camera_names), 33, 3) and m.shape == (len(cap.camera_names), 1, size[1], size[0]) and found.all()
    # another frame range, or a changed image, is computed anew
    with pytest.raises(AssertionError, match="ran again"):
        pm.person_detections(cap, size, 0, 5, run_dir=tmp_path, detector=_Refuses(), progress=False, shared_cache=False)
    cap.close()
    img = small_scene / "images" / "cam1" / "000001.png"
    data = img.read_bytes()
    try:
        shutil.copy(small_scene / "images" / "cam1" / "000002.png", img)
        cap = load_capture(small_scene)
        with pytest.raises(AssertionError, match="ran again"):
            pm.person_detections(cap, size, 0, 4, run_dir=tmp_path, detector=_Refuses(), progress=False, shared_cache=False)
        cap.close()
    finally:
        img.write_bytes(data)


def test_tracking_with_k_and_person_silhouettes_uses_the_cache(small_scene, tmp_path, monkeypatch):
    """End to end with the stand-in detector: scores=PCOK and observe.silhouette=person run, and a rerun reuses person.npz."""
    from test_track import _cfg

    from mocap_torch import track

    made = []

    def detections(capture, size, start=0, stop=None, run_dir=None, detector=None, progress=True, shared_cache=True):
        made.append(1)
        return pm.person_detections(capture, size, start, stop, run_dir, _Stand_in() if len(made) == 1 else _Refuses(), False, False)

    monkeypatch.setattr(track, "person_detections", detections)
    monkeypatch.setattr(track, "person_model_available", lambda: True)
    over = [f"capture.path={small_scene}", "capture.frames=3", "scores=PCOK", "observe.silhouette=person", "output.progress=false",
            "output.overlay_every=0", "output.plots=false", "likelihood.compile=false", "check.calibration=false", "resume=false", "body.shape=none", "filter.refine=none"]  # fmt: skip
    s1 = track.run(_cfg(*over), tmp_path)
    assert s1["frames"] == 3 and (tmp_path / "person.npz").is_file()
    import json

    info = json.loads((tmp_path / "run.json").read_text())
    assert info["person_model"]["found_rate"] == 1.0
    track.run(_cfg(*over), tmp_path)  # _Refuses: the cache beside the run is read
    assert len(made) == 2


def test_asking_for_the_person_model_without_the_extra_fails_clearly(small_scene, tmp_path, monkeypatch):
    from test_track import _cfg

    from mocap_torch import track
    from mocap_torch.config import ConfigError

    monkeypatch.setattr(track, "person_model_available", lambda: False)
    for over in ("scores=PCOK", "observe.silhouette=person"):
        with pytest.raises(ConfigError, match=r"\[person\]"):
            track.run(_cfg(f"capture.path={small_scene}", over), tmp_path / "x")
    with pytest.raises(ConfigError, match="observe.silhouette"):
        track.run(_cfg(f"capture.path={small_scene}", "observe.silhouette=plates"), tmp_path / "x")
    with pytest.raises(ConfigError, match="no masks"):
        track.run(_cfg(f"capture.path={small_scene}", "observe.silhouette=masks"), tmp_path / "x")
    assert not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- the model itself (the optional extra)
def test_blazepose_on_the_real_frame(shared_data):
    if not pm.person_model_available():
        pytest.skip('the person model is not installed (pip install -e ".[person]")')
    cap = load_capture(shared_data / "sequenceB_1")
    b = cap.read(0)
    imgs = (b.images.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()
    det = pm.BlazePose(len(cap.camera_names))
    ious = []
    for v in range(len(cap.camera_names)):
        lm, mask = det(v, np.repeat(imgs[v], 3, -1) if imgs.shape[-1] == 1 else imgs[v])
        assert lm is not None and lm.shape == (33, 3)
        truth = b.masks[v, 0].numpy() > 0.5
        m = mask > 0.5
        ious.append((m & truth).sum() / (m | truth).sum())
    det.close()
    assert np.mean(ious) > 0.6, ious
