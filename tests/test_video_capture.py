"""Video-only captures: calibration.toml and videos/<cam>.mp4, no images/, no background/.

The done-when test of issue #8 item 1: a synthetic scene encoded to H.264 (lossy,
as a phone records) and tracked without its plates, against the same scene
tracked from its PNGs and plates.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from PIL import Image

from mocap_torch.capture import load_capture
from mocap_torch.capture.video import _VideoSource
from mocap_torch.config import register
from mocap_torch.paths import config_dir
from mocap_torch.synth import cached_scene
from mocap_torch.config import validate
from mocap_torch.track import _background, run

FRAMES = 90  # the scene recorded: 3 s, so that a median over it sees the room behind the subject
TRACKED = 60  # the frames tracked
JOINTS = ("Pelvis", "LKnee", "LAnkle")
SEEDS = (0, 1, 2)  # the tracking's seeds: each capture tracked with each
RATIO, FLOOR_CM = 1.20, 1.0  # video within 20 % of the PNG run, plus 1 cm so that two ~5 cm runs are not compared on noise


def _cfg(*overrides):
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="track", overrides=["body.shape=none", "filter.refine=none", *overrides])  # the shape fit and the refinement have tests of their own (test_shape, test_refine, test_motions)


def encode_videos(scene: Path, out: Path, crf: int = 14, pix_fmt: str = "yuv420p") -> Path:
    """``out``: the scene as a video-only capture (one libx264 mp4 per camera; no images/, no background/)."""
    import av

    (out / "videos").mkdir(parents=True)
    for name in ("calibration.toml", "scene.toml", "ground_truth.trc"):
        shutil.copy(scene / name, out / name)
    fps = int(round(load_capture(scene, validate_images=False).fps))
    for cam in sorted(p.name for p in (scene / "images").iterdir()):
        frames = sorted((scene / "images" / cam).glob("*.png"))
        with av.open(str(out / "videos" / f"{cam}.mp4"), "w") as c:
            s = c.add_stream("libx264", rate=fps)
            with Image.open(frames[0]) as im:
                s.width, s.height = im.size
            s.pix_fmt = pix_fmt
            s.options = {"crf": str(crf), "preset": "veryfast"}
            for p in frames:
                with Image.open(p) as im:
                    rgb = np.asarray(im.convert("RGB"))
                for pk in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                    c.mux(pk)
            for pk in s.encode():
                c.mux(pk)
    return out


@pytest.fixture(scope="module")
def scene():
    return cached_scene(preset="home", frames=FRAMES, seed=0)


@pytest.fixture(scope="module")
def video_scene(scene, tmp_path_factory):
    return encode_videos(scene, tmp_path_factory.mktemp("video") / "cap")


def test_the_shadow_test_is_for_image_files(scene, video_scene):
    """``observe.background_method=auto``, the default, is ``shadow`` for image files and ``difference`` for videos
    (their codecs keep the colour at half resolution, which the shadow's colour test misreads); a method asked
    for is kept."""
    from mocap_torch.config import validate
    from mocap_torch.track import plan

    for path, auto, asked in ((scene, "shadow", "difference"), (video_scene, "difference", "shadow")):
        cap = load_capture(path)
        for extra, want in (((), auto), ((f"observe.background_method={asked}",), asked)):
            cfg = _cfg(f"capture.path={path}", *extra)
            assert plan(cfg, validate(cfg), cap)[0].observe.background_method == want, (path.name, extra)
        cap.close()


def test_video_capture_loads_in_step(scene, video_scene):
    cap = load_capture(video_scene)
    png = load_capture(scene)
    assert cap.source == "videos" and not cap.has_background and not cap.has_masks
    assert cap.n_frames == png.n_frames == FRAMES and cap.available.all() and not cap.warnings
    assert cap.fps == png.fps
    # frame-accurate: each decoded frame is closest to the PNG of the same index, not a neighbour
    for i in (0, 17, FRAMES - 1):
        v = cap.read(i).images
        errs = {j: float((v - png.frame(j)).abs().mean()) for j in (i - 1, i, i + 1) if 0 <= j < FRAMES}
        assert min(errs, key=errs.get) == i, errs
        assert errs[i] < 0.02, errs
    cap.close()
    png.close()


def test_streaming_never_holds_the_video(video_scene, monkeypatch, tmp_path):
    """Frames are decoded as they are consumed (a few ahead), and the background samples a few frames only."""
    reads: list[tuple[str, int]] = []
    real = _VideoSource.read

    def counting(self, i, reduce=1):
        reads.append((self.name, i))
        return real(self, i, reduce)

    monkeypatch.setattr(_VideoSource, "read", counting)
    cap = load_capture(video_scene, validate_images=False)
    prefetch = 2
    for b in cap.frames(prefetch=prefetch):
        # the frame yielded, the prefetch ones, and the one started as it was handed over
        assert max(i for _, i in reads) <= b.index + prefetch + 1, (b.index, max(i for _, i in reads))
    per_cam = {}
    for name, i in reads:
        per_cam.setdefault(name, []).append(i)
    assert all(sorted(v) == list(range(FRAMES)) for v in per_cam.values()), per_cam  # each frame decoded once
    reads.clear()
    samples = 7
    cfg = _cfg(f"capture.path={video_scene}", f"observe.background_samples={samples}")
    bg = _background(validate(cfg), cap, None, tmp_path)
    assert len(reads) == samples * len(cap.camera_names)
    assert bg.shape == (4, 3, 240, 320)  # estimated at the processing resolution (observe.scale=0.5)
    assert sorted(p.name for p in (tmp_path / "background").iterdir()) == [f"{n}.png" for n in cap.camera_names]
    cap.close()


def test_video_only_tracks_as_well_as_pngs(scene, video_scene, tmp_path):
    """The background of the video run is estimated from frames sampled across the whole 3 s recording (a
    1.5 s one is too short: a subject walking away from a camera covers the same pixels in most samples).

    The plate it estimates differs from the true plate (by more than observe's threshold) in under 1 % of
    the pixels of every camera, where a ghost of the subject would cover 3-5 %. Tracked, the mean error of
    Pelvis, LKnee and LAnkle together, its median over three seeds, is within 20 % (+1 cm) of the PNG runs':
    one joint of one 60-frame run moves by several cm with the smallest change of the images (the runs are
    chaotic). One seed alone did not tell: at seed 2 the video run's mean was 16.5 cm against the PNGs' 6.8
    with filter.predict=none, 8.7 against 7.4 with translation; at seed 0, 5.4 against 4.7 and 7.6 against 4.8.
    """
    from PIL import Image

    common = [f"capture.frames={TRACKED}", "output.progress=false", "output.overlay_every=0", "output.plots=false"]
    means = {"png": [], "video": []}
    for seed in SEEDS:
        for kind, path in (("png", scene), ("video", video_scene)):
            m = run(_cfg(f"capture.path={path}", f"seed={seed}", *common), tmp_path / f"{kind}{seed}")["metrics"]
            assert m["frames"] == TRACKED
            cm = {j: m["joints_cm"][j]["mean"] for j in JOINTS}
            print(f"\nseed {seed}, mean 3D error (cm), {kind}:", {j: round(e, 2) for j, e in cm.items()})
            means[kind].append(float(np.mean(list(cm.values()))))
    out = tmp_path / f"video{SEEDS[0]}"
    names = ["cam1.png", "cam2.png", "cam3.png", "cam4.png"]
    assert sorted(p.name for p in (out / "background").iterdir()) == names
    for n in names:
        est = np.asarray(Image.open(out / "background" / n).convert("RGB"), np.float64) / 255
        true = Image.open(scene / "background" / n).convert("RGB").resize((est.shape[1], est.shape[0]), Image.BILINEAR)
        off = (np.abs(est - np.asarray(true, np.float64) / 255).max(-1) > 0.1).mean()
        assert off < 0.01, (n, off)
    assert json.loads((out / "run.json").read_text())["skipped_cameras"] == {}
    png, vid = float(np.median(means["png"])), float(np.median(means["video"]))
    assert vid <= RATIO * png + FLOOR_CM, means
