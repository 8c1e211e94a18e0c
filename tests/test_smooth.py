"""Offline smoothing (mocap_torch.smooth) and per-joint uncertainty (mocap_torch.uncertainty), alone and in mocap-track."""

import csv
import json

import numpy as np
import pytest
import torch
from scipy import signal

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body
from mocap_torch.scores import native
from mocap_torch.smooth import SmoothSettings, butterworth, contiguous_runs, padding, smooth_trajectory
from mocap_torch.uncertainty import factor_spread, joint_factors, joint_spread

FPS = 30.0


def _two_tones(frames=150):
    t = np.arange(frames) / FPS
    return t, np.sin(2 * np.pi * 1.0 * t), 0.5 * np.sin(2 * np.pi * 12.0 * t)


# ----------------------------------------------------------------------------- the filter itself
def test_butterworth_is_filtfilt_with_its_default_padding():
    _, slow, fast = _two_tones()
    x = slow + fast + 0.3
    b, a = signal.butter(2, 6.0, fs=FPS)  # order 4 zero-lag = 2nd order each way
    ref = signal.filtfilt(b, a, x)  # padtype odd, padlen 3 * max(len(a), len(b)) = 9
    assert padding(4) == 9
    assert np.allclose(butterworth(x, FPS, 6.0, 4), ref, rtol=0, atol=1e-10)
    # along the frames of a (F, J, 3) trajectory, every coordinate on its own
    rng = np.random.default_rng(0)
    X = np.cumsum(rng.normal(size=(60, 5, 3)), 0)
    ref = np.stack([[signal.filtfilt(b, a, X[:, j, k]) for k in range(3)] for j in range(5)]).transpose(2, 0, 1)
    assert np.allclose(butterworth(X, FPS, 6.0, 4), ref, rtol=0, atol=1e-9)
    # order 6: 3rd order each way, filtfilt's padding 12
    b, a = signal.butter(3, 4.0, fs=FPS)
    assert padding(6) == 12 and np.allclose(butterworth(x, FPS, 4.0, 6), signal.filtfilt(b, a, x), rtol=0, atol=1e-9)


def test_keeps_1_hz_and_loses_12_hz_without_lag():
    _, slow, fast = _two_tones()
    y = butterworth(slow + fast, FPS, 6.0, 4)
    mid = slice(15, -15)
    assert np.abs((slow + fast - slow)[mid]).max() > 0.45  # what there was to remove
    assert np.abs(y[mid] - slow[mid]).max() < 0.01  # the 1 Hz kept, in phase (zero lag), the 12 Hz gone
    lag = np.argmax(signal.correlate(y, slow, mode="full")) - (len(y) - 1)
    assert lag == 0


def test_settings_are_checked():
    with pytest.raises(ValueError, match="even"):
        SmoothSettings("butterworth", 6.0, 3)
    with pytest.raises(ValueError, match="smooth:"):
        SmoothSettings("kalman")
    with pytest.raises(ValueError, match="smooth_cutoff"):
        SmoothSettings("butterworth", -1.0)
    with pytest.raises(ValueError, match="half the frame rate"):
        SmoothSettings("butterworth", 20.0).check_rate(30.0)
    with pytest.raises(ValueError, match="too short"):
        butterworth(np.zeros(9), FPS)


# ----------------------------------------------------------------------------- runs, unseen frames, gaps
def test_runs_split_at_unseen_frames_and_restarts():
    assert contiguous_runs(np.array([1, 1, 0, 1, 1, 1], bool), np.array([0, 0, 0, 0, 1, 0], bool)) == [(0, 2), (3, 4), (4, 6)]
    rng = np.random.default_rng(1)
    F = 60
    x = np.cumsum(rng.normal(scale=0.01, size=(F, 4, 3)), 0) + rng.normal(scale=0.005, size=(F, 4, 3))
    unseen = np.zeros(F, bool)
    unseen[[30, 53]] = True
    restart = np.zeros(F, bool)
    restart[45] = True
    s = SmoothSettings("butterworth", 6.0, 4)
    out = smooth_trajectory(x, FPS, s, unseen=unseen, restart=restart, index=np.arange(F))
    # runs [0, 30) [31, 45) smoothed; [45, 53) and [54, 60) too short (<= 9 frames): raw
    assert out.runs == [(0, 30), (31, 45)] and out.short == [(45, 53), (54, 60)]
    assert list(out.status[[0, 29, 30, 31, 44, 45, 52, 53, 54, 59]]) == ["smoothed"] * 2 + ["empty"] + ["smoothed"] * 2 + ["raw"] * 2 + ["empty"] + ["raw"] * 2
    assert np.isnan(out.joints[[30, 53]]).all()  # unseen: left empty, not filled in
    assert np.isfinite(np.delete(out.joints, [30, 53], 0)).all()
    assert np.array_equal(out.joints[45:53], x[45:53]) and np.array_equal(out.joints[54:], x[54:])
    # each run on its own: nothing leaks across the unseen frame or the restart
    assert np.allclose(out.joints[:30], butterworth(x[:30], FPS)) and np.allclose(out.joints[31:45], butterworth(x[31:45], FPS))
    assert not np.allclose(out.joints[:30], x[:30])
    summary = out.summary(first=100)
    assert summary["frames_empty"] == 2 and summary["frames_raw"] == 14 and summary["runs"] == [[100, 130], [131, 145]]
    # a gap in the frame indices ends a run too, and a frame whose joints are not finite stays empty
    idx = np.r_[np.arange(20), np.arange(25, 65)]
    y = x.copy()
    y[40] = np.nan
    g = smooth_trajectory(y, FPS, s, index=idx)
    assert g.runs == [(0, 20), (20, 40), (41, 60)] and g.status[40] == "empty"
    # output.smooth=none: the trajectory as tracked, unseen frames included
    n = smooth_trajectory(x, FPS, SmoothSettings(), unseen=unseen)
    assert np.array_equal(n.joints, x) and set(n.status) == {"raw"} and n.summary() == {"method": "none"}


# ----------------------------------------------------------------------------- uncertainty
def test_joint_spread_is_the_weighted_standard_deviation():
    body = load_body("paper8")
    q = body.zero_pose(3)
    q[:, 2] = body.standing_height
    q[0, 0], q[1, 0], q[2, 0] = -0.1, 0.1, 5.0  # tx
    lw = torch.tensor([0.0, 0.0, -torch.inf])
    s = joint_spread(body, q, lw)
    assert s.shape == (body.J,) and torch.allclose(s, torch.full((body.J,), 10.0), atol=1e-3)  # +-10 cm, equal weights
    assert torch.allclose(joint_spread(body, q, torch.tensor([0.0, -torch.inf, -torch.inf])), torch.zeros(body.J), atol=1e-4)
    owners = joint_factors(body)
    names = {n: body.factors[int(i)].name for n, i in zip(body.joint_names, owners)}
    assert names["Pelvis"] == "pelvis" and names["LKnee"] == "lthigh" and names["LAnkle"] == "lshin" and names["RAnkle"] == "rshin"
    # each joint measured at its own factor's weighting
    lknee = body.dof_names.index("lknee")
    q2 = q[:2].clone()
    q2[:, 0] = 0.0
    q2[0, lknee], q2[1, lknee] = 0.2, 0.8
    stages = [(i, q[:2] if i == 0 else q2, torch.zeros(2)) for i in range(len(body.factors))]
    fs = factor_spread(body, stages, owners)
    j = body.joint_names.index
    assert fs[j("Pelvis")] == pytest.approx(10.0, abs=1e-3) and fs[j("LKnee")] < 1e-3 and fs[j("LAnkle")] > 5.0
    # the batched sets give what each set alone gives (a set of no finite weight: equal weights)
    g = torch.Generator().manual_seed(2)
    stages = [(i, body.clamp(q[:1].expand(30, -1) + 0.1 * torch.randn(30, body.D, generator=g)), 3 * torch.randn(30, generator=g)) for i in range(5)]
    stages[2] = (2, stages[2][1], torch.full((30,), -torch.inf))
    fs = factor_spread(body, stages, owners)
    ref = torch.stack([joint_spread(body, stages[int(owners[k])][1], stages[int(owners[k])][2])[k] for k in range(body.J)])
    assert torch.allclose(fs, ref, atol=1e-4)
    if native.available():  # the C library's joints, as the tracker takes them
        torch.testing.assert_close(factor_spread(body, stages, owners, native=True), fs, rtol=1e-5, atol=1e-5)


def test_hidden_frame_has_a_larger_spread_than_a_clear_one():
    from mocap_torch.filter import FactoredFilter, make_diffusion
    from mocap_torch.scores import Likelihood

    body = load_body("paper8")
    cams = room_cameras(160, 120)
    truth = walk(body, 10)
    maps = [maps_for(body, truth[i : i + 1], cams) for i in range(truth.shape[0])]
    filt = FactoredFilter(body, Likelihood(body, scores="PC"), make_diffusion("adaptive", particles=50), FPS, seed=0)
    filt.reset(truth[0])  # found: no search
    owners = joint_factors(body)
    clear, hidden = [], []
    for i, m in enumerate(maps):
        if i >= 6:  # every camera loses the subject: flat scores
            m = type(m)(m.cameras, m.silhouette, m.distance, m.silhouette_area, m.max_distance, camera_weight=torch.zeros(4))
        filt.step(m)
        (hidden if i >= 6 else clear).append(factor_spread(body, filt.stages, owners))
    clear_mean = torch.stack(clear[2:]).mean()
    hidden_mean = torch.stack(hidden).mean()
    assert hidden_mean > 2.0 * clear_mean, (clear_mean, hidden_mean)
    # and it keeps growing while nothing is seen
    assert hidden[-1].mean() > hidden[0].mean()


# ----------------------------------------------------------------------------- in mocap-track
FRAMES = 20
UNSEEN = (8, 9, 10)


@pytest.fixture(scope="module")
def half_blind(tmp_path_factory):
    """The short home scene with cam2, cam3 and cam4 black at frames 8-10: only cam1 sees the subject there."""
    from PIL import Image

    from mocap_torch.synth import cached_scene

    scene = cached_scene(preset="home", frames=45, seed=0)
    root = tmp_path_factory.mktemp("half_blind")
    for name in ("calibration.toml", "scene.toml", "ground_truth.trc", "background"):
        (root / name).symlink_to(scene / name)
    for cam in ("cam1", "cam2", "cam3", "cam4"):
        d = root / "images" / cam
        d.mkdir(parents=True)
        for p in sorted((scene / "images" / cam).iterdir()):
            if cam != "cam1" and int(p.stem) in UNSEEN:
                Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(d / p.name)
            else:
                (d / p.name).symlink_to(p)
    return root


def test_track_smoothed_keeps_unseen_frames_marked(half_blind, tmp_path):
    from hydra import compose, initialize_config_dir

    from mocap_torch.capture import read_trc
    from mocap_torch.config import register
    from mocap_torch.paths import config_dir
    from mocap_torch.track import run

    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(
            config_name="track",
            overrides=[f"capture.path={half_blind}", "output.progress=false", "output.overlay_every=0", "output.plots=false", "output.smooth=butterworth",
                       "output.smooth_order=2", f"capture.frames={FRAMES}", "check.calibration=false", "body.shape=none", "filter.refine=none"],
        )  # fmt: skip
    out = tmp_path / "run"
    run(cfg, out)
    raw, trc = read_trc(out / "trajectory_raw.trc"), read_trc(out / "trajectory.trc")
    with open(out / "states.csv", newline="") as fh:
        states = list(csv.DictReader(fh))
    flags = [r["flag"] for r in states]
    assert [flags[i] for i in UNSEEN] == ["unseen"] * 3 and "unseen" not in flags[:8] + flags[11:]
    assert [r["trajectory"] for r in states] == ["empty" if i in UNSEEN else "smoothed" for i in range(FRAMES)]
    assert np.isfinite(raw.xyz).all() and np.isnan(trc.xyz[list(UNSEEN)]).all()
    # each side of the unseen frames smoothed on its own (order 2: runs of more than 6 frames); the C3D holds the same trajectory
    expect = smooth_trajectory(raw.xyz, FPS, SmoothSettings("butterworth", 6.0, 2), unseen=np.isin(np.arange(FRAMES), UNSEEN), restart=np.arange(FRAMES) == 0)
    assert np.allclose(trc.xyz, expect.joints, atol=2e-6, equal_nan=True)
    import warnings

    import c3d

    with open(out / "trajectory.c3d", "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pts = np.stack([p for _, p, *_ in c3d.Reader(fh).read_frames(copy=True)])
    assert np.allclose(pts[0, :, :3] / 1000.0, trc.xyz[0], atol=1e-3) and (pts[list(UNSEEN), :, 3] < 0).all()  # unseen: invalid points
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["raw"]) == {"joints_cm", "pixels", "recovery_s"} and m["smoothing"]["frames_empty"] == 3
    assert json.loads((out / "run.json").read_text())["smoothing"]["runs"] == [[0, 8], [11, 20]]
    # uncertainty.csv beside the TRC: frame, time and one column per joint; the summary in states.csv
    with open(out / "uncertainty.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "time", *(f"{n}_cm" for n in trc.names)] and len(rows) == FRAMES + 1
    spread = np.array([[float(x) for x in r[2:]] for r in rows[1:]])
    assert spread.shape == (FRAMES, len(trc.names)) and np.isfinite(spread).all() and (spread >= 0).all()
    assert np.allclose([float(r["spread_cm"]) for r in states], spread.mean(1), atol=2e-3)
    assert np.allclose([float(r["spread_max_cm"]) for r in states], spread.max(1), atol=2e-3)
    # seen by one camera only, the subject's place is less certain than when four see it
    assert spread[list(UNSEEN)].mean() > spread[3:8].mean(), (spread[list(UNSEEN)].mean(1), spread[3:8].mean(1))
