"""The synthetic scene generator: capture folders that load, agree with their own ground truth, and repeat."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_torch.body import JOINT_NAMES
from mocap_torch.capture import load_capture
from mocap_torch.synth import (
    PRESETS,
    SynthConfig,
    build_scene,
    cached_scene,
    generate,
    get_preset,
    occlusion_intervals,
    to_config,
)
from mocap_torch.synth.config import config_dict

# --------------------------------------------------------------------------- helpers


def _hidden_by_boxes(cam: np.ndarray, X: np.ndarray, obstacles) -> bool:
    """Whether the segment camera centre -> X passes through an obstacle box (slab test, box frame)."""
    for ob in obstacles:
        c = np.asarray(ob.center, float)
        h = np.asarray(ob.size, float) / 2
        cs, sn = np.cos(ob.yaw), np.sin(ob.yaw)
        R = np.array([[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]])  # world -> box
        o, d = R @ (cam - c), R @ (X - cam)
        d = np.where(np.abs(d) < 1e-12, 1e-12, d)
        t1, t2 = (-h - o) / d, (h - o) / d
        tmin, tmax = np.minimum(t1, t2).max(), np.maximum(t1, t2).min()
        if tmax >= max(tmin, 0.0) and tmin < 1.0:
            return True
    return False


def _tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- config


def test_yaml_is_the_schema_defaults():
    """conf/synth.yaml composes (through Hydra, with its schema) to exactly the dataclass defaults."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    import mocap_torch.synth.cli  # noqa: F401  (registers synth_schema)
    from mocap_torch.paths import config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(version_base="1.3", config_dir=str(config_dir())):
        cfg = compose(config_name="synth")
    assert config_dict(to_config(cfg)) == config_dict(SynthConfig())


def test_overrides_nested_and_dotted():
    c = to_config({"preset": "open"}, frames=5, body={"girth": 1.3}, **{"walk.speed": 1.4})
    assert (c.preset, c.frames, c.body.girth, c.walk.speed, c.body.height) == ("open", 5, 1.3, 1.4, 1.75)
    with pytest.raises(ValueError, match="unknown BodyConfig key"):
        to_config(body={"grith": 1.0})


def test_unknown_preset_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="allowed: home, occlusion, open"):
        get_preset("kitchen")
    with pytest.raises(ValueError, match="allowed: home, occlusion, open"):
        build_scene(preset="kitchen")


def test_rig_is_realistic():
    sc = build_scene(preset="home", frames=2)
    cams = sc.cameras
    assert cams.names == ("cam1", "cam2", "cam3", "cam4")
    K = cams.K.numpy()
    assert ((K[:, 0, 0] > 500) & (K[:, 0, 0] < 560)).all()
    assert (np.abs(K[:, 0, 2] - 319.5) <= 6.01).all() and (np.abs(K[:, 1, 2] - 239.5) <= 6.01).all()
    assert len({round(float(f), 3) for f in K[:, 0, 0]}) == 4  # each camera its own
    k1 = cams.dist[:, 0].numpy()
    assert ((k1 >= -0.1) & (k1 <= -0.05)).all()
    C = cams.centres.numpy()
    assert (np.abs(C[:, 2] - 2.4) < 0.1).all()
    # every camera sees the room centre near the middle of its image
    uv, depth = cams.project(torch.tensor([3.5, 3.0, 0.9], dtype=torch.float64))
    assert (depth > 3).all() and (np.abs(uv.numpy() - [320, 240]) < [120, 120]).all()


def test_presets():
    assert set(PRESETS) == {"home", "occlusion", "open"}
    assert not PRESETS["open"].obstacles
    styles = {o.style for o in PRESETS["home"].obstacles}
    assert {"wardrobe", "table", "sofa"} <= styles
    assert any(o.size[2] >= 1.9 for o in PRESETS["home"].obstacles)
    assert PRESETS["home"].stops


# --------------------------------------------------------------------------- the procedural walk


def test_walk_is_a_plausible_gait():
    sc = build_scene(preset="home", frames=300)
    m = sc.motion
    assert m.names[:15] == tuple(JOINT_NAMES)
    J = {n: m.joint(n) for n in m.names}
    L = lambda a, b: np.linalg.norm(J[a] - J[b], axis=1)  # noqa: E731
    for a, b in (("LHip", "LKnee"), ("RKnee", "RAnkle"), ("LShoulder", "LElbow"), ("RElbow", "RWrist")):
        assert L(a, b).std() < 1e-9  # rigid bones
    assert 0.35 < L("LHip", "LKnee").mean() < 0.5
    P = J["Pelvis"]
    speed = np.linalg.norm(np.diff(P[:, :2], axis=0), axis=1) * 30
    assert 0.9 < np.percentile(speed, 80) < 1.4  # cruising about 1.1 m/s
    assert (speed < 0.05).sum() >= 20  # one stop of more than 0.7 s
    heading = np.unwrap(np.arctan2(*np.diff(P[:, :2], axis=0)[speed[:] > 0.3][:, ::-1].T))
    assert np.ptp(heading) > np.pi / 2  # turns
    # the feet touch the floor, the pelvis bobs a few cm while walking
    sole = np.minimum(J["LHeel"][:, 2], J["RHeel"][:, 2])
    assert sole.min() > 0 and np.median(sole) < 0.05
    walking = speed > 0.8
    assert 0.015 < np.ptp(P[1:][walking][:30, 2]) < 0.08
    # arms swing against the legs; L is the subject's own left
    fwd = np.diff(P[:, :2], axis=0)[walking]
    left = np.stack([-fwd[:, 1], fwd[:, 0]], 1)
    assert (((J["LHip"] - J["RHip"])[1:][walking][:, :2] * left).sum(1) > 0).all()
    assert (J["Head"][:, 2] > J["Neck"][:, 2]).all() and abs(J["Head"][:, 2].max() - 1.75) < 0.05


# --------------------------------------------------------------------------- written captures


@pytest.fixture(scope="module")
def home640(tmp_path_factory) -> Path:
    """A short full-size capture with masks (6 frames x 4 cameras x 640x480)."""
    out = tmp_path_factory.mktemp("synth") / "home640"
    return generate({"preset": "home", "frames": 6, "seed": 3, "masks": True}, out)


def test_capture_reads_back(home640):
    cap = load_capture(home640)
    assert cap.n_frames == 6 and cap.camera_names == ["cam1", "cam2", "cam3", "cam4"]
    assert cap.image_size == (640, 480) and cap.has_masks and cap.has_background
    img = cap.frame(0)
    assert img.shape == (4, 3, 480, 640) and 0.1 < float(img.mean()) < 0.9
    m = cap.mask(0)
    assert m.shape == (4, 1, 480, 640) and (m.flatten(1).sum(1) > 500).sum() >= 3
    bg = cap.background()
    assert bg.shape == (4, 3, 480, 640)
    # the subject is what differs from the background, noise aside
    diff = (img - bg).abs().amax(1)  # (V, H, W)
    inside = diff[m[:, 0] > 0].mean()
    outside = diff[m[:, 0] == 0].mean()
    assert inside > 0.1 > outside
    sc = cap.scene
    assert sc.fps == 30.0 and sc.subject_height == pytest.approx(1.75)
    expect = [(tuple(o.center), tuple(o.size), o.yaw) for o in get_preset("home").obstacles]
    assert [(tuple(o.center), tuple(o.size), o.yaw) for o in sc.obstacles] == expect
    gt = cap.ground_truth
    assert list(gt.names) == list(JOINT_NAMES) and gt.xyz.shape == (6, 15, 3) and np.isfinite(gt.xyz).all()
    cams = cap.cameras()
    assert cams.names == ("cam1", "cam2", "cam3", "cam4")


def _joints_in_masks(root: Path, margin: int = 1) -> int:
    """Every joint not hidden by an obstacle projects into the true mask (within ``margin`` px)."""
    cap = load_capture(root)
    cams = cap.cameras().to(dtype=torch.float64)
    C = cams.centres.numpy()
    W, H = cap.image_size
    gt = cap.ground_truth.xyz
    checked = 0
    for i in range(cap.n_frames):
        masks = cap.mask(i)[:, 0].numpy() > 0
        uv, depth = cams.project(torch.tensor(gt[i]))
        uv = uv.numpy()
        for v in range(len(cams)):
            mk = masks[v]
            for j, name in enumerate(JOINT_NAMES):
                u, vv = uv[j, v]
                if not (0 <= u < W and 0 <= vv < H) or depth[j, v] <= 0:
                    continue
                if _hidden_by_boxes(C[v], gt[i, j], cap.scene.obstacles):
                    continue
                iu, iv = int(round(u)), int(round(vv))
                win = mk[max(iv - margin, 0) : iv + margin + 1, max(iu - margin, 0) : iu + margin + 1]
                assert win.any(), f"frame {i} camera {cams.names[v]} joint {name} at ({u:.1f}, {vv:.1f}) is not in the mask"
                checked += 1
    return checked


def test_ground_truth_projects_into_the_masks(home640):
    assert _joints_in_masks(home640) > 6 * 4 * 10


@pytest.fixture(scope="module")
def occluded(tmp_path_factory) -> tuple[Path, dict]:
    """A short low-resolution walk through the occlusion preset's hiding place, with masks."""
    p = get_preset("occlusion")
    cfg = dict(preset="occlusion", frames=p.probe_frames, width=320, height=240, masks=True, seed=1)
    cfg["walk.path"] = [list(x) for x in p.probe_path]
    out = tmp_path_factory.mktemp("synth") / "occluded"
    return generate(cfg, out), cfg


def test_occlusion_intervals_agree_with_the_masks(occluded):
    root, cfg = occluded
    cap = load_capture(root)
    assert cap.scene.occlusions, "the test walk should be occluded"
    sc = build_scene(cfg)
    V = len(sc.cameras)
    frac = np.zeros((cap.n_frames, V))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: faster, and steady on a busy machine
    try:
        for i in range(cap.n_frames):
            drawn = sc.render(i, obstacles=False).masks.flatten(1).sum(1).numpy()  # the subject without obstacles
            seen = (cap.mask(i)[:, 0] > 0).flatten(1).sum(1).numpy()
            frac[i] = np.where(drawn > 0, seen / np.maximum(drawn, 1), 0.0)
    finally:
        torch.set_num_threads(threads)
    # maximal runs of >= 5 frames where >= 2 cameras see < 35 %
    hidden = (frac < 0.35).sum(1) >= 2
    runs, start = [], None
    for i, h in enumerate(list(hidden) + [False]):
        if h and start is None:
            start = i
        if not h and start is not None:
            if i - start >= 5:
                runs.append((start, i))
            start = None
    assert [(o.start, o.end) for o in cap.scene.occlusions] == runs
    assert occlusion_intervals(frac) == runs
    assert _joints_in_masks(root) > 0


def test_same_seed_same_bytes(tmp_path):
    cfg = dict(preset="open", frames=3, width=160, height=120, masks=True, seed=5)
    a = _tree_hash(generate(cfg, tmp_path / "a"))
    b = _tree_hash(generate(cfg, tmp_path / "b"))
    assert a == b and any(k.startswith("images/cam1/") for k in a)
    c = _tree_hash(generate(dict(cfg, seed=6), tmp_path / "c"))
    assert c["images/cam1/000000.png"] != a["images/cam1/000000.png"]
    assert c["calibration.toml"] == a["calibration.toml"]  # the rig has its own seed


def test_generate_refuses_to_overwrite(tmp_path):
    cfg = dict(preset="open", frames=1, width=160, height=120)
    out = generate(cfg, tmp_path / "x")
    with pytest.raises(FileExistsError):
        generate(cfg, out)
    assert generate(dict(cfg, overwrite=True), out) == out
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folders left


def test_cached_scene(tmp_path, monkeypatch):
    monkeypatch.setenv("MOCAP_TORCH_CACHE", str(tmp_path))
    a = cached_scene(preset="open", frames=2, width=160, height=120)
    assert a.parent == tmp_path / "scenes" and a.name.startswith("open-2f-s0-")
    stamp = (a / "calibration.toml").stat().st_mtime_ns
    assert cached_scene(preset="open", frames=2, width=160, height=120) == a
    assert (a / "calibration.toml").stat().st_mtime_ns == stamp  # reused, not regenerated
    b = cached_scene(preset="open", frames=2, width=160, height=120, body={"girth": 1.2})
    assert b != a
    assert sorted(p.name for p in (tmp_path / "scenes").iterdir() if not p.name.startswith(".")) == sorted([a.name, b.name])


def test_cli(tmp_path, monkeypatch, capsys):
    from mocap_torch.synth import cli

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "cli_scene"
    monkeypatch.setattr(sys, "argv", ["mocap-synth", f"out={out}", "preset=open", "frames=2", "seed=2", "width=160", "height=120"])
    cli.main()
    text = capsys.readouterr().out
    assert "time taken" in text and load_capture(out).n_frames == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli_scene"]  # no outputs/, no .hydra/
    monkeypatch.setattr(sys, "argv", ["mocap-synth", f"out={tmp_path / 'y'}", "preset=kitchen"])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    assert "allowed: home, occlusion, open" in capsys.readouterr().err


def test_bvh_scene(tmp_path, shared_data):
    bvh = shared_data / "cmu" / "131_01.bvh"
    out = generate({"motion.bvh": str(bvh), "motion.units": 0.056444, "frames": 3, "width": 160, "height": 120, "masks": True, "preset": "open"}, tmp_path / "bvh")
    cap = load_capture(out)
    assert cap.n_frames == 3 and 1.3 < cap.scene.subject_height < 2.0
    assert cap.scene.extra["synth"]["motion"] == "131_01.bvh"
    assert _joints_in_masks(out) > 0


def test_mosaic(home640):
    from mocap_torch.synth import mosaic

    m = mosaic(home640, 2)
    assert m.shape == (960, 1280, 3) and m.dtype == np.uint8


@pytest.mark.slow
def test_default_scene():
    from mocap_torch.synth import default_scene

    cap = load_capture(default_scene())
    assert cap.n_frames == 300 and len(cap.scene.occlusions) >= 1 and not cap.has_masks


def test_walk_bone_factors_keep_the_height():
    """The per-bone factors on the procedural walk: that bone's share of the height changes, the height does not."""
    from mocap_torch.synth.config import BodyConfig
    from mocap_torch.synth.motion import Skeleton

    a = Skeleton.from_body(BodyConfig(height=1.6))
    b = Skeleton.from_body(BodyConfig(height=1.6, thigh_scale=1.1, forearm_scale=0.9))
    total = lambda s: s.ankle + s.shin + s.thigh + s.torso + s.head  # noqa: E731
    assert total(a) == pytest.approx(1.6) and total(b) == pytest.approx(1.6)
    assert (b.thigh / b.shin) / (a.thigh / a.shin) == pytest.approx(1.1)
    assert (b.forearm / b.upper_arm) / (a.forearm / a.upper_arm) == pytest.approx(0.9)
    assert Skeleton.from_body(BodyConfig(height=1.6, thigh_scale=1.0)) == a


def test_a_bystander_is_in_the_frames_only(tmp_path):
    """A bystander is drawn in the frames (hiding the subject where in front), but not in the
    plates, the true masks or the ground truth; a scene without one is as before."""
    cfg = dict(preset="open", frames=2, width=160, height=120, masks=True, seed=1)
    plain = load_capture(generate(cfg, tmp_path / "plain"))
    by = load_capture(generate(dict(cfg, **{"bystander.position": [5.8, 4.9]}), tmp_path / "by"))
    assert torch.equal(by.background(), plain.background())
    img_p, m_p = plain.frame(1), plain.mask(1)[:, 0].numpy() > 0
    img_b, m_b = by.frame(1), by.mask(1)[:, 0].numpy() > 0
    assert np.array_equal(by.ground_truth.xyz, plain.ground_truth.xyz)
    changed = ((img_b - img_p).abs().amax(1) > 0.08).numpy()  # (V, H, W)
    assert changed.sum() > 100  # the bystander, somewhere in the views
    # where they stand in front of the subject, the subject's mask loses those pixels; nowhere does it gain
    assert not (m_b & ~m_p).any()
    assert (changed & ~m_p).sum() > 0.9 * changed.sum()  # mostly where the subject is not
    # facing the room's centre from the back corner: the nearest camera (cam3) sees them largest
    assert changed.reshape(4, -1).sum(1).argmax() == 2
    with pytest.raises(ValueError, match=r"bystander.position must be \[x, y\]"):
        build_scene(preset="open", frames=1, **{"bystander.position": [1.0]})


def test_a_portrait_rig_has_square_pixels():
    """Another aspect than 4:3 (a portrait 1088x1920) keeps square pixels, with the short side
    taking the reference's 480 px; 4:3 sizes scale as they did."""
    cams = build_scene(preset="open", frames=1, width=1088, height=1920).cameras
    ref = build_scene(preset="open", frames=1).cameras
    K, K0 = cams.K.numpy(), ref.K.numpy()
    s = 1088 / 480
    assert np.allclose(K[:, 0, 0], K0[:, 0, 0] * s, rtol=1e-6) and np.allclose(K[:, 1, 1], K0[:, 1, 1] * s, rtol=1e-6)
    assert np.allclose(K[:, 0, 2] - 543.5, (K0[:, 0, 2] - 319.5) * s, atol=1e-3)
    assert np.allclose(K[:, 1, 2] - 959.5, (K0[:, 1, 2] - 239.5) * s, atol=1e-3)
    uv, depth = cams.project(torch.tensor([3.5, 3.0, 0.9], dtype=torch.float64))
    assert (depth > 3).all() and (np.abs(uv.numpy() - [544, 960]) < [250, 300]).all()
    K2 = build_scene(preset="open", frames=1, width=320, height=240).cameras.K.numpy()
    assert np.allclose(K2[:, 0, 0], K0[:, 0, 0] / 2, rtol=1e-6)
