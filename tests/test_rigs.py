"""Rigs that mix cameras, and videos a few pixels off their calibration (issue #15, item 1).

The done-when tests: a capture whose cameras differ in size loads, observes and
tracks; one whose video is 8 px narrower than its calibration loads with a
warning that says what was assumed; a larger mismatch is refused with one line.
"""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from mocap_torch.capture import CameraCalibration, load_capture, write_calibration
from mocap_torch.errors import CaptureError
from mocap_torch.observe import ObservationModel, observe, resize_images
from test_capture import _codec, write_video

BIG, SMALL = (288, 160), (144, 80)  # 8 px of 288 is within the tolerance (16 px and 3 %)


def _calib(name: str, w: int, h: int, v: int = 0) -> CameraCalibration:
    return CameraCalibration(
        name=name, size=(float(w), float(h)),
        matrix=[[0.9 * w, 0.0, (w - 1) / 2 + 1.5], [0.0, 0.9 * w, (h - 1) / 2 - 1.0], [0.0, 0.0, 1.0]],
        distortions=[0.0, 0.0, 0.0, 0.0], rotation=[0.1 + v, -0.2, 0.3], translation=[0.1, 0.2 * v, 4.0],
    )  # fmt: skip


def _frames(n: int, w: int, h: int, seed: int) -> np.ndarray:
    """Smooth colour frames (a video codec keeps them), ``(n, h, w, 3)`` uint8."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    out = np.empty((n, h, w, 3), np.uint8)
    for i in range(n):
        f = [128 + 90 * np.sin(x / (9 + 3 * c) + y / (13 + c) + 0.3 * i + rng.uniform(0, 6)) for c in range(3)]
        out[i] = np.stack(f, -1).clip(0, 255).astype(np.uint8)
    return out


def _mixed_capture(root: Path, n: int = 3) -> dict:
    """cam1, cam2 at 288x160 and cam3 at 144x80 (a rig that mixes cameras): images, masks and plates."""
    sizes = {"cam1": BIG, "cam2": BIG, "cam3": SMALL}
    write_calibration(root / "calibration.toml", [_calib(c, *wh, v) for v, (c, wh) in enumerate(sizes.items())])
    data = {}
    for v, (c, (w, h)) in enumerate(sizes.items()):
        imgs = _frames(n, w, h, v)
        masks = np.zeros((n, h, w), np.uint8)
        masks[:, h // 4 : 3 * h // 4, w // 3 : w // 2] = 255
        for d in ("images", "masks"):
            (root / d / c).mkdir(parents=True)
        for i in range(n):
            Image.fromarray(imgs[i]).save(root / "images" / c / f"{i:06d}.png")
            Image.fromarray(masks[i]).save(root / "masks" / c / f"{i:06d}.png")
        (root / "background").mkdir(exist_ok=True)
        bg = _frames(1, w, h, 10 + v)[0]
        Image.fromarray(bg).save(root / "background" / f"{c}.png")
        data[c] = (imgs, masks, bg)
    return data


def test_mixed_sizes_load_padded(tmp_path):
    root = tmp_path / "cap"
    data = _mixed_capture(root)
    cap = load_capture(root)
    assert cap.image_sizes == [BIG, BIG, SMALL] and cap.image_size == BIG and not cap.warnings
    cams = cap.cameras()
    assert cams.size.tolist() == [list(BIG), list(BIG), list(SMALL)]
    assert torch.allclose(cams.K[2], torch.tensor(_calib("cam3", *SMALL, 2).matrix))  # as calibrated
    b = cap.read(1)
    assert b.images.shape == (3, 3, BIG[1], BIG[0]) and b.masks.shape == (3, 1, BIG[1], BIG[0]) and b.present.all()
    w, h = SMALL
    small = (b.images[2].permute(1, 2, 0) * 255).round().byte().numpy()
    np.testing.assert_array_equal(small[:h, :w], data["cam3"][0][1])
    assert not small[h:].any() and not small[:, w:].any()  # padded at the right and bottom with zeros
    np.testing.assert_array_equal(b.masks[2, 0, :h, :w].numpy() * 255, data["cam3"][1][1])
    assert not b.masks[2, 0, h:].any() and not b.masks[2, 0, :, w:].any()
    bg = cap.background()
    assert bg.shape == (3, 3, BIG[1], BIG[0]) and not bg[2, :, h:].any()
    np.testing.assert_array_equal((bg[2, :, :h, :w].permute(1, 2, 0) * 255).round().byte().numpy(), data["cam3"][2])
    # shrunk as decoded: each camera by 2, padded likewise, the block means the tracker's resize makes of the full frame, to the bit
    r = cap.read(1, reduce=2)
    assert r.images.shape == (3, 3, BIG[1] // 2, BIG[0] // 2)
    want = resize_images(b.images[2:3, :, :h, :w], (w // 2, h // 2))[0]
    assert torch.equal(r.images[2, :, : h // 2, : w // 2], want)
    assert torch.equal(r.images[:2], resize_images(b.images[:2], (BIG[0] // 2, BIG[1] // 2)))
    assert torch.equal(cap.background(reduce=2)[2, :, : h // 2, : w // 2], resize_images(bg[2:3, :, :h, :w], (w // 2, h // 2))[0])
    assert cap.cameras(reduce=2).size.tolist() == [[144, 80], [144, 80], [72, 40]]
    assert not cap.reduces(32) and cap.reduces(16)  # 144x80 / 32 is not whole
    with pytest.raises(ValueError, match="not all divisible"):
        cap.read(0, reduce=3)
    cap.close()


def test_mixed_sizes_observe_each_camera_at_one_scale(tmp_path):
    """Each camera observed on its own part at the batch's scale; the padding reads as off the image."""
    root = tmp_path / "cap"
    _mixed_capture(root)
    cap = load_capture(root)
    b, bg = cap.read(0), cap.background()
    sizes = cap.cameras().size
    for masks in (b.masks, None):
        model = ObservationModel(scale=0.5, background=bg)
        obs = model(b.images, masks, sizes=sizes)
        assert obs.size == (144, 80) and obs.scale == 0.5 and obs.silhouette.shape == (3, 1, 80, 144)
        alone = observe(b.images[2:, :, :80, :144], None if masks is None else masks[2:, :, :80, :144],
                        None if masks is not None else bg[2:, :, :80, :144], scale=0.5)  # fmt: skip
        assert alone.size == (72, 40)
        assert torch.equal(obs.silhouette[2, :, :40, :72], alone.silhouette[0])
        assert torch.equal(obs.distance[2, :, :40, :72], alone.distance[0])
        assert float(obs.silhouette_area[2]) == float(alone.silhouette_area[0])
        pad = torch.ones(80, 144, dtype=torch.bool)
        pad[:40, :72] = False
        assert not obs.silhouette[2, 0][pad].any() and not obs.edges[2, 0][pad].any()
        assert (obs.distance[2, 0][pad] == model.max_distance).all()  # what a point off the image reads
        full = observe(b.images[:2], None if masks is None else masks[:2], None if masks is not None else bg[:2], scale=0.5)
        assert torch.equal(obs.distance[:2], full.distance) and torch.equal(obs.silhouette[:2], full.silhouette)
    cap.close()


def _two_videos(root: Path, second: tuple[int, int], n: int = 4) -> np.ndarray:
    """cam1 at 288x160 and cam2 at ``second``, both calibrated at 288x160."""
    (root / "videos").mkdir(parents=True)
    write_calibration(root / "calibration.toml", [_calib("cam1", *BIG, 0), _calib("cam2", *BIG, 1)])
    codec = _codec("libx264rgb")
    write_video(root / "videos" / "cam1.mp4", _frames(n, *BIG, 0), codec)
    frames = _frames(n, *second, 1)
    write_video(root / "videos" / "cam2.mp4", frames, codec)
    return frames


def test_video_8px_narrower_than_its_calibration(tmp_path):
    root = tmp_path / "vid"
    frames = _two_videos(root, (280, 160))
    cap = load_capture(root)
    (msg,) = cap.warnings
    assert msg == f"{root / 'videos' / 'cam2.mp4'}: video is 280x160 but calibration.toml says 288x160: padded 8 px at the right (principal point kept)"
    assert cap.image_sizes == [BIG, (280, 160)] and cap.image_size == BIG
    cams = cap.cameras()
    assert cams.size.tolist() == [[288, 160], [280, 160]]
    assert torch.allclose(cams.K[1], torch.tensor(_calib("cam2", *BIG, 1).matrix))  # principal point kept
    b = cap.read(2)
    got = (b.images[1].permute(1, 2, 0) * 255).round().byte().numpy()
    tol = 0 if "rgb" in _codec("libx264rgb") else 4
    assert np.abs(got[:, :280].astype(int) - frames[2]).max() <= tol and not got[:, 280:].any()
    cap.close()


def test_video_8px_wider_is_cropped(tmp_path):
    root = tmp_path / "vid"
    frames = _two_videos(root, (296, 160))
    cap = load_capture(root)
    (msg,) = cap.warnings
    assert msg.endswith("video is 296x160 but calibration.toml says 288x160: cropped 8 px at the right (principal point kept)")
    assert cap.image_sizes == [BIG, BIG]
    got = (cap.read(1).images[1].permute(1, 2, 0) * 255).round().byte().numpy()
    tol = 0 if "rgb" in _codec("libx264rgb") else 4
    assert got.shape == (160, 288, 3) and np.abs(got.astype(int) - frames[1][:, :288]).max() <= tol
    cap.close()


@pytest.mark.parametrize("size", [(256, 160), (288, 144), (144, 80)])
def test_video_far_off_is_refused_in_one_line(tmp_path, size):
    root = tmp_path / "vid"
    _two_videos(root, size)
    with pytest.raises(CaptureError) as e:
        load_capture(root)
    msg = str(e.value)
    w, h = size
    assert msg.startswith(f"{root / 'videos' / 'cam2.mp4'}: video is {w}x{h} but calibration.toml says 288x160, ") and "\n" not in msg
    assert msg.endswith(f"calibrate camera 'cam2' at {w}x{h} (its size and matrix in calibration.toml) or convert the video to 288x160")


def test_reduced_decoding_keeps_the_pixel_centres(tmp_path):
    """``reduce=2`` (the decoder's area filter) against full frames block-averaged: the same image, not shifted."""
    root = tmp_path / "vid"
    _two_videos(root, (280, 160))
    cap = load_capture(root)
    assert cap.reduces(2) and cap.reduces(8) and not cap.reduces(16)  # 280 / 16 is not whole
    full, red = cap.read(3), cap.read(3, reduce=2)
    assert red.images.shape == (2, 3, 80, 144)
    want = resize_images(full.images[1:, :, :, :280], (140, 80))[0]
    got = red.images[1, :, :, :140]
    assert not red.images[1, :, :, 140:].any()
    assert float((got - want).abs().mean()) < 1.5 / 255
    # no shift: the error grows when one of them is moved by a pixel
    for d in (1, -1):
        assert float((got - want).abs()[:, 4:-4, 4:-4].mean()) < 0.3 * float((got.roll(d, -1) - want).abs()[:, 4:-4, 4:-4].mean())
    cams = cap.cameras(reduce=2)
    assert torch.allclose(cams.K, cap.cameras().scaled(0.5).K)
    cap.close()


def test_far_off_video_through_mocap_track_is_one_line_exit_2(tmp_path):
    root = tmp_path / "vid"
    _two_videos(root, (144, 80))
    out = tmp_path / "run"
    r = subprocess.run(
        ["mocap-track", f"capture.path={root}", f"hydra.run.dir={out}", "output.progress=false", "body.shape=none", "filter.refine=none"],
        capture_output=True, text=True, timeout=300, env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )  # fmt: skip
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert lines[0].startswith(f"mocap-track: {root / 'videos' / 'cam2.mp4'}: video is 144x80 but calibration.toml says 288x160")
    assert not out.exists()


def test_fractional_processing_size_is_a_config_error(tmp_path):
    from hydra import compose, initialize_config_dir

    from mocap_torch.config import ConfigError, register
    from mocap_torch.paths import config_dir
    from mocap_torch.track import run

    root = tmp_path / "cap"
    _mixed_capture(root)
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="track", overrides=[f"capture.path={root}", "observe.scale=0.3"])
    with pytest.raises(ConfigError, match=r"observe: .*144x80.*choose an observe\.scale"):
        run(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _mixed_scene(scene: Path, root: Path) -> None:
    """The home scene as a rig that mixes cameras: cam3 and cam4 at half the size (their images box-averaged,
    their calibration scaled), cam2's images 8 px narrower than its calibration (cropped at the right)."""
    from mocap_torch.capture import read_calibration
    from mocap_torch.cameras import Cameras

    calibs = read_calibration(scene / "calibration.toml")
    for c in calibs[2:]:
        cams = Cameras.from_calibration([c]).scaled(0.5)
        c.matrix = cams.K[0].double().tolist()
        c.size = (c.size[0] / 2, c.size[1] / 2)
    root.mkdir()
    write_calibration(root / "calibration.toml", calibs)
    for name in ("scene.toml", "ground_truth.trc"):
        (root / name).symlink_to(scene / name)
    (root / "background").mkdir()
    for c in calibs:
        def fit(im: Image.Image) -> Image.Image:
            if c.name in ("cam3", "cam4"):
                return im.reduce(2)
            return im.crop((0, 0, im.width - 8, im.height)) if c.name == "cam2" else im
        (root / "images" / c.name).mkdir(parents=True)
        for p in sorted((scene / "images" / c.name).iterdir()):
            with Image.open(p) as im:
                fit(im.convert("RGB")).save(root / "images" / c.name / p.name, compress_level=1)
        with Image.open(scene / "background" / f"{c.name}.png") as im:
            fit(im.convert("RGB")).save(root / "background" / f"{c.name}.png")


def test_mixed_rig_tracks(tmp_path):
    """Two 640x480 cameras (one of them 8 px narrower than calibrated) and two 320x240 ones: loads, tracks, and
    says what it processed."""
    import json

    from hydra import compose, initialize_config_dir

    from mocap_torch.config import register
    from mocap_torch.paths import config_dir
    from mocap_torch.synth import cached_scene
    from mocap_torch.track import run

    root = tmp_path / "mixed"
    _mixed_scene(cached_scene(preset="home", frames=45, seed=0), root)
    cap = load_capture(root)
    assert cap.image_sizes == [(640, 480), (632, 480), (320, 240), (320, 240)] and cap.image_size == (640, 480)
    (msg,) = cap.warnings
    assert msg.endswith("cam2/000000.png: image of camera 'cam2' is 632x480 but calibration.toml says 640x480 (its background too): "
                        "padded 8 px at the right (principal point kept)"), msg
    cap.close()
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="track", overrides=[f"capture.path={root}", "capture.frames=30", "output.progress=false",
                                                      "output.video=true", "output.overlay_every=0", "body.shape=none", "filter.refine=none"])  # fmt: skip
    out = tmp_path / "run"
    summary = run(cfg, out)
    assert summary["frames"] == 30
    info = json.loads((out / "run.json").read_text())
    assert info["processing"] == {"scale": 0.5, "decoded_at": 0.5,
                                  "sizes": {"cam1": [320, 240], "cam2": [316, 240], "cam3": [160, 120], "cam4": [160, 120]}}  # fmt: skip
    assert info["capture_warnings"] == [msg]
    assert summary["metrics"]["joints_cm"]["Pelvis"]["mean"] < 15.0, summary["metrics"]["joints_cm"]
    import av

    with av.open(str(out / "overlay.mp4")) as v:
        assert v.streams.video[0].width == 640 and sum(1 for _ in v.decode(video=0)) == 30


def test_the_person_model_sees_each_camera_at_its_own_size(tmp_path):
    """On a rig that mixes cameras the detector gets each camera's own image (not the padded batch), and its
    mask fills that camera's part of the padded maps at the one scale, as the observation pads them."""
    from mocap_torch.observe import person as pm

    root = tmp_path / "cap"
    _mixed_capture(root, n=2)
    cap = load_capture(root)
    seen = []

    class Detector:
        fingerprint = "stand-in-mixed"

        def __call__(self, v, image):
            seen.append(image.shape)
            h, w = image.shape[:2]
            lm = np.zeros((33, 3), np.float32)
            lm[:, 0], lm[:, 1], lm[:, 2] = 0.3 * w, np.linspace(0.2 * h, 0.8 * h, 33), 1.0
            return lm, np.ones((h, w), np.float32)

    size = (BIG[0] // 2, BIG[1] // 2)  # the largest camera's processing size at scale 0.5
    d = pm.person_detections(cap, size, 0, 2, detector=Detector(), progress=False, shared_cache=False)
    assert seen == [(BIG[1], BIG[0], 3), (BIG[1], BIG[0], 3), (SMALL[1], SMALL[0], 3)] * 2
    m = d.masks  # (F, V, h, w) at the padded processing size
    assert m.shape == (2, 3, BIG[1] // 2, BIG[0] // 2)
    assert m[:, :2].all()
    small = m[:, 2]
    assert small[:, : SMALL[1] // 2, : SMALL[0] // 2].all() and small.sum() == 2 * (SMALL[1] // 2) * (SMALL[0] // 2)
    # the tracker's observation takes them as they are: cam3's silhouette is its own part alone
    obs = ObservationModel(silhouette="person", scale=0.5)
    batch = next(iter(cap.frames(masks=False)))
    _, pmask, found = d.frame(0)
    o = obs(batch.images, None, cap.image_sizes, pmask, found)
    assert int(o.silhouette[2].sum()) == (SMALL[1] // 2) * (SMALL[0] // 2) and int(o.silhouette[0].sum()) == (BIG[1] // 2) * (BIG[0] // 2)
    cap.close()
