"""The capture folder: calibration, scene, loading sequenceB_1, writing and reading back, videos, errors."""

import math
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from mocap_torch.capture import (
    CameraCalibration,
    CaptureWriter,
    FrameBatch,
    Obstacle,
    Occlusion,
    Scene,
    Trc,
    load_capture,
    read_calibration,
    read_scene,
    write_calibration,
    write_scene,
)
from mocap_torch.errors import CaptureError

W, H, V, F = 32, 24, 2, 3


def make_calibs(n=V, w=W, h=H) -> list[CameraCalibration]:
    return [
        CameraCalibration(
            name=f"cam{v + 1}",
            size=(float(w), float(h)),
            matrix=[[30.0 + v, 0.0, (w - 1) / 2], [0.0, 30.5 + v, (h - 1) / 2], [0.0, 0.0, 1.0]],
            distortions=[-0.1 * v, 0.01, 0.0, 0.0] + ([0.001] if v % 2 else []),
            rotation=[0.1 + v, -0.2, 1.0 / 3.0],
            translation=[0.1, 0.2 * v, 3.0 + math.pi],
        )
        for v in range(n)
    ]


# ----------------------------------------------------------------------------- calibration
def test_calibration_round_trip(tmp_path):
    cams = make_calibs(3)
    cams[2].name = "side cam \"B\""  # needs a quoted table name and escapes
    cams[1].fisheye = True
    p = tmp_path / "calibration.toml"
    write_calibration(p, cams, metadata={"adjusted": False, "error": 0.25, "note": "tab\there"})
    back = read_calibration(p)
    assert back == cams
    assert "[metadata]" in p.read_text()
    assert not [f for f in tmp_path.iterdir() if f.name != "calibration.toml"]  # atomic: no temp left


def test_calibration_any_table_name(tmp_path):
    p = tmp_path / "calibration.toml"
    p.write_text(
        '[int_cam01_img]\nname = "cam01"\nsize = [ 1920.0, 1080.0]\n'
        "matrix = [ [ 1500.0, 0.0, 960.0], [ 0.0, 1500.0, 540.0], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ 0.0, 0.0, 0.0, 0.0]\nrotation = [ 0.0, 0.0, 0.0]\ntranslation = [ 0, 0, 2]\nfisheye = false\n\n"
        "[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    (cam,) = read_calibration(p)
    assert cam.name == "cam01" and cam.size == (1920.0, 1080.0) and cam.translation == [0.0, 0.0, 2.0]


VALID_CALIB = """[cam1]
name = "cam1"
size = [640.0, 480.0]
matrix = [[584.2, 0.0, 332.1], [0.0, 583.3, 228.6], [0.0, 0.0, 1.0]]
distortions = [-0.317, 0.139, 0.0, 0.0]
rotation = [-1.721, 1.302, 0.290]
translation = [0.206, -0.197, 4.525]
fisheye = false

[cam2]
name = "cam2"
size = [640.0, 480.0]
matrix = [[645.7, 0.0, 320.0], [0.0, 646.4, 261.1], [0.0, 0.0, 1.0]]
distortions = [-0.324, 0.161, 0.0, 0.0]
rotation = [-0.699, -2.017, 0.349]
translation = [0.542, -0.755, 4.033]
fisheye = false

[metadata]
adjusted = false
"""


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("[0.0, 646.4, 261.1], ", "", r"camera \[cam2\] key 'matrix' must be 3x3"),
        ("distortions = [-0.324, 0.161, 0.0, 0.0]", "distortions = [1.0]", r"camera \[cam2\] key 'distortions' must have 4 or 5 values, got 1"),
        ("rotation = [-0.699, -2.017, 0.349]", "rotation = [1.0, 2.0]", r"camera \[cam2\] key 'rotation' must have 3 values"),
        ("translation = [0.542, -0.755, 4.033]", "", r"camera \[cam2\]: missing key 'translation'"),
        ("translation = [0.542, -0.755, 4.033]", "translation = [0.542, nan, 4.033]", r"camera \[cam2\] key 'translation'\[1\] is not finite"),
        ("[645.7, 0.0, 320.0]", "[645.7, 0.0, inf]", r"camera \[cam2\] key 'matrix'\[0\]\[2\] is not finite"),
        ("[645.7, 0.0, 320.0]", "[-645.7, 0.0, 320.0]", r"camera \[cam2\] key 'matrix': focal lengths must be positive"),
        ('size = [640.0, 480.0]\nmatrix = [[645.7', 'size = [640.0, 0.0]\nmatrix = [[645.7', r"camera \[cam2\] key 'size' must be positive"),
        ('size = [640.0, 480.0]\nmatrix = [[645.7', 'size = [640.0, "x"]\nmatrix = [[645.7', r"camera \[cam2\] key 'size'\[1\] must be a number"),
        ('name = "cam2"', 'name = "cam1"', r"camera \[cam2\]: duplicate camera name 'cam1'"),
        ("fisheye = false\n\n[metadata]", 'fisheye = "no"\n\n[metadata]', r"camera \[cam2\] key 'fisheye' must be true or false"),
        ("[cam1]", "[cam1", r"not valid TOML"),
    ],
)
def test_calibration_errors(tmp_path, old, new, match):
    assert old in VALID_CALIB
    p = tmp_path / "calibration.toml"
    p.write_text(VALID_CALIB.replace(old, new, 1))
    with pytest.raises(CaptureError, match=r"calibration\.toml: .*" + match) as e:
        read_calibration(p)
    assert e.value.path == p


def test_calibration_missing_and_empty(tmp_path):
    with pytest.raises(CaptureError, match=r"calibration\.toml: file not found"):
        read_calibration(tmp_path / "calibration.toml")
    p = tmp_path / "calibration.toml"
    p.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(CaptureError, match=r"calibration\.toml: no cameras"):
        read_calibration(p)
    p.write_bytes(b"\xff\xfe[cam1]")
    with pytest.raises(CaptureError, match=r"calibration\.toml: not UTF-8"):
        read_calibration(p)


def _calib_parses_or_capture_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calibration.toml"
        p.write_bytes(data)
        try:
            cams = read_calibration(p)
        except CaptureError as e:
            assert str(e).startswith(str(p))
        else:
            assert cams and all(len(c.matrix) == 3 and math.isfinite(c.matrix[0][0]) for c in cams)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300))
def test_calibration_fuzz_bytes(data):
    _calib_parses_or_capture_error(data)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 2), st.sampled_from(
    ["", "[", "]", ",", "=", "0", "-1", "nan", "1e400", "99999999999999999999999", '"', "\n", "[x]", "true", "{a=1}", "[[1]]"]
)), min_size=1, max_size=5))
def test_calibration_fuzz_mutated(edits):
    data = VALID_CALIB
    for pos, op, tok in edits:
        i = int(pos * len(data))
        if op == 0:
            data = data[:i] + tok + data[i:]
        elif op == 1:
            data = data[:i] + data[i + 1 + len(tok):]
        else:
            data = data[:i] + tok + data[i + len(tok):]
    _calib_parses_or_capture_error(data.encode())


# ----------------------------------------------------------------------------- scene
def test_scene_round_trip(tmp_path):
    p = tmp_path / "scene.toml"
    assert read_scene(p) == Scene()  # no file: defaults
    s = Scene(
        fps=29.97,
        subject_height=1.72,
        obstacles=[Obstacle((1.0, 0.5, 0.9), (0.6, 1.2, 1.8), 0.3), Obstacle((0.0, 0.0, 0.5), (1.0, 1.0, 1.0))],
        occlusions=[Occlusion(120, 150)],
        extra={"generator": {"seed": 3, "name": "walk"}, "notes": "x", "subject": {"mass": 70.0}},
    )
    write_scene(p, s)
    back = read_scene(p, n_frames=300)
    assert back == s


@pytest.mark.parametrize(
    "text, match",
    [
        ("fps = 0\n", "fps must be positive"),
        ("fps = nan\n", "fps is not finite"),
        ("fps = 'x'\n", "fps must be a number"),
        ("[subject]\nheight = -1.0\n", r"\[subject\] height must be positive"),
        ("[[obstacles]]\ncenter = [0, 0, 0]\nsize = [1, 0, 1]\n", "obstacle 1 key 'size' must be positive"),
        ("[[obstacles]]\ncenter = [0, 0]\nsize = [1, 1, 1]\n", "obstacle 1 key 'center' must be an array of 3"),
        ("[[obstacles]]\nsize = [1, 1, 1]\n", "obstacle 1: missing key 'center'"),
        ("[[occlusions]]\nstart = 5\nend = 5\n", "occlusion 1: needs 0 <= start < end"),
        ("[[occlusions]]\nstart = 5\nend = 500\n", "occlusion 1: end=500 is past the capture's 300 frames"),
        ("fps = 30\nfps = 31\n", "not valid TOML"),
    ],
)
def test_scene_errors(tmp_path, text, match):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(CaptureError, match=r"scene\.toml: " + match):
        read_scene(p, n_frames=300)


# ----------------------------------------------------------------------------- sequenceB_1
def test_sequence_b_loads(shared_data):
    cap = load_capture(shared_data / "sequenceB_1")
    assert cap.camera_names == ["cam1", "cam2", "cam3", "cam4"]
    assert cap.n_frames == 1 and cap.image_size == (640, 480) and cap.source == "images"
    assert cap.has_masks and not cap.has_background and cap.ground_truth is None and cap.fps == 30.0
    img = cap.frame(0)
    assert img.shape == (4, 3, 480, 640) and img.dtype == torch.float32
    assert 0.0 <= img.min() and img.max() <= 1.0
    assert torch.equal(img[:, 0], img[:, 1])  # grey PNGs as 3 equal channels
    grey = cap.frame(0, mode="grey")
    assert grey.shape == (4, 1, 480, 640) and torch.equal(grey[:, 0], img[:, 0])
    m = cap.mask(0)
    assert m.shape == (4, 1, 480, 640) and set(m.unique().tolist()) == {0.0, 1.0}
    batches = list(cap.frames())
    assert len(batches) == 1 and batches[0].index == 0
    assert torch.equal(batches[0].images, img) and torch.equal(batches[0].masks, m)
    cap.close()


def test_sequence_b_torso_projects_into_masks(shared_data):
    cap = load_capture(shared_data / "sequenceB_1")
    uv, depth = cap.cameras().project(torch.tensor([0.1347, 0.9401, 0.8673]))
    m = cap.mask(0)
    assert (depth > 0).all()
    for v in range(4):
        u, w = uv[v].round().long().tolist()
        assert 0 <= u < 640 and 0 <= w < 480
        assert m[v, 0, w, u] == 1.0, f"camera {cap.camera_names[v]}: ({u}, {w}) not in the mask"


# ----------------------------------------------------------------------------- writing and reading back
def tiny_data(seed=0):
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, (F, V, H, W, 3), dtype=np.uint8)
    masks = (rng.random((F, V, H, W)) > 0.5).astype(np.uint8) * 255
    bg = rng.integers(0, 256, (V, H, W), dtype=np.uint8)  # grey background
    xyz = rng.normal(size=(F, 2, 3))
    xyz[1, 0] = np.nan
    gt = Trc(["Pelvis", "Head"], xyz, 30.0)
    return images, masks, bg, gt


def write_tiny(root: Path, seed=0):
    images, masks, bg, gt = tiny_data(seed)
    scene = Scene(fps=25.0, subject_height=1.8, occlusions=[Occlusion(1, 3)])
    with CaptureWriter(root, make_calibs(), scene) as w:
        for i in range(F):
            w.write_frame(i, images[i], masks[i])
        w.write_background(bg)
        w.write_ground_truth(gt)
    return images, masks, bg, gt


def to_uint8(t: torch.Tensor) -> np.ndarray:
    return (t * 255).round().to(torch.uint8).numpy()


def test_write_and_read_back(tmp_path):
    root = tmp_path / "cap"
    images, masks, bg, gt = write_tiny(root)
    assert (root / "images" / "cam2" / "000002.png").is_file() and (root / "masks" / "cam1" / "000000.png").is_file()
    cap = load_capture(root)
    assert cap.n_frames == F and cap.image_size == (W, H) and cap.camera_names == ["cam1", "cam2"]
    assert cap.has_masks and cap.has_background and cap.fps == 25.0 and cap.scene.subject_height == 1.8
    assert cap.calibrations == make_calibs()
    for i in range(F):
        img = cap.frame(i)
        assert img.shape == (V, 3, H, W)
        np.testing.assert_array_equal(to_uint8(img).transpose(0, 2, 3, 1), images[i])
        np.testing.assert_array_equal(cap.mask(i)[:, 0].numpy(), masks[i] / 255)
    got = list(cap.frames())
    assert [b.index for b in got] == list(range(F))
    for b in got:
        assert isinstance(b, FrameBatch)
        np.testing.assert_array_equal(to_uint8(b.images).transpose(0, 2, 3, 1), images[b.index])
        np.testing.assert_array_equal(b.masks[:, 0].numpy(), masks[b.index] / 255)
    assert [b.index for b in cap.frames(1, None, 2, masks=False)] == [1]
    assert all(b.masks is None for b in cap.frames(masks=False))
    grey = cap.frame(1, mode="grey")
    ref = images[1].astype(np.float64) @ np.array([0.299, 0.587, 0.114]) / 255
    np.testing.assert_allclose(grey[:, 0].numpy(), ref, atol=1e-5)
    back = cap.background()
    assert back.shape == (V, 3, H, W)
    np.testing.assert_array_equal(to_uint8(back[:, 0]), bg)
    assert cap.background(mode="grey").shape == (V, 1, H, W)
    g = cap.ground_truth
    assert g.names == gt.names and np.array_equal(g.xyz, gt.xyz, equal_nan=True)
    cams = cap.cameras(dtype=torch.float64)
    assert cams.names == ("cam1", "cam2") and cams.size.tolist() == [[W, H]] * 2
    with pytest.raises(IndexError):
        cap.frame(F)
    cap.close()


def test_frames_stream_stops_early_and_restarts(tmp_path):
    root = tmp_path / "cap"
    images, *_ = write_tiny(root)
    with load_capture(root) as cap:
        it = cap.frames()
        first = next(it)
        it.close()  # abandoned: pending decodes are cancelled
        assert first.index == 0
        assert [b.index for b in cap.frames(start=-2)] == [1, 2]


def test_writer_checks(tmp_path):
    w = CaptureWriter(tmp_path / "c", make_calibs())
    with pytest.raises(ValueError, match="expected 2 cameras"):
        w.write_frame(0, np.zeros((1, H, W), np.uint8))
    with pytest.raises(ValueError, match="16x12"):
        w.write_frame(0, np.zeros((V, 12, 16), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        w.write_frame(0, np.zeros((V, H, W), np.float32))
    w.write_frame(0, np.zeros((V, H, W), np.uint8))
    w.write_frame(2, np.zeros((V, H, W), np.uint8))
    with pytest.raises(CaptureError, match="frame 1 is missing"):
        w.close()


# ----------------------------------------------------------------------------- videos
def write_video(path: Path, frames: np.ndarray, codec: str, rate: int = 30, skip=()) -> None:
    """Encode ``frames (N, H, W, 3)``; the frames in ``skip`` are left out with their timestamps (a camera that dropped them)."""
    from fractions import Fraction

    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=rate)
        s.width, s.height = frames.shape[2], frames.shape[1]
        s.pix_fmt = {"libx264rgb": "rgb24", "ffv1": "bgr0"}.get(codec, "yuv444p")
        if "264" in codec:
            s.options = {"qp": "0", "preset": "ultrafast"}
        for i, a in enumerate(frames):
            if i in skip:
                continue
            f = av.VideoFrame.from_ndarray(a, format="rgb24")
            f.pts, f.time_base = i, Fraction(1, rate)
            for pk in s.encode(f):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)


def _codec(name: str) -> str:
    import av

    if name in av.codecs_available:
        return name
    if name == "libx264rgb" and "libx264" in av.codecs_available:
        return "libx264"
    pytest.skip(f"no {name} encoder")


@pytest.mark.parametrize("codec, ext", [("libx264rgb", ".mp4"), ("ffv1", ".mkv")])
def test_video_capture(tmp_path, codec, ext, monkeypatch):
    import av

    codec = _codec(codec)
    tol = 0 if codec in ("libx264rgb", "ffv1") else 3
    n = 40
    rng = np.random.default_rng(1)
    base = rng.integers(0, 256, (V, 1, H, W, 3), dtype=np.uint8)
    frames = ((base.astype(np.int32) + 5 * np.arange(n)[None, :, None, None, None]) % 256).astype(np.uint8)
    root = tmp_path / "vid"
    (root / "videos").mkdir(parents=True)
    write_calibration(root / "calibration.toml", make_calibs())
    for v in range(V):
        write_video(root / "videos" / f"cam{v + 1}{ext}", frames[v], codec)
    cap = load_capture(root)
    assert cap.source == "videos" and cap.n_frames == n and not cap.has_masks

    opened = []
    real_open = av.open
    monkeypatch.setattr(av, "open", lambda *a, **k: opened.append(a[0]) or real_open(*a, **k))
    seq = []
    for b in cap.frames():
        assert b.images.shape == (V, 3, H, W) and b.masks is None
        seq.append(to_uint8(b.images))
    assert len(seq) == n
    assert len(opened) <= V  # one container per camera for sequential streaming
    for i in (0, 17, n - 1):
        diff = np.abs(seq[i].transpose(0, 2, 3, 1).astype(int) - frames[:, i])
        assert diff.max() <= tol
    # random access (seeking back and forth) gives the same frames
    for i in (n - 1, 3, 30, 0, 29, 31):
        np.testing.assert_array_equal(to_uint8(cap.frame(i)), seq[i])
    cap.close()


def test_images_win_over_videos(tmp_path):
    root = tmp_path / "cap"
    write_tiny(root)
    (root / "videos").mkdir()
    (root / "videos" / "cam1.mp4").write_bytes(b"not a video")
    assert load_capture(root).source == "images"


def test_video_errors(tmp_path):
    root = tmp_path / "vid"
    (root / "videos").mkdir(parents=True)
    write_calibration(root / "calibration.toml", make_calibs())
    codec = _codec("libx264rgb")
    write_video(root / "videos" / "cam1.mp4", np.zeros((4, H, W, 3), np.uint8), codec)
    with pytest.raises(CaptureError, match=r"videos/cam2\.mp4: missing video for camera 'cam2'"):
        load_capture(root)
    (root / "videos" / "cam2.mp4").write_bytes(b"garbage" * 100)
    with pytest.raises(CaptureError, match=r"videos/cam2\.mp4: cannot read the video"):
        load_capture(root)
    write_video(root / "videos" / "cam2.mp4", np.zeros((4, 2 * H, 2 * W, 3), np.uint8), codec)
    with pytest.raises(CaptureError, match=r"videos/cam2\.mp4: video is 64x48 but calibration.toml says 32x24"):
        load_capture(root)
    write_video(root / "videos" / "cam2.mp4", np.zeros((4, H, W, 3), np.uint8), codec)
    data = (root / "videos" / "cam2.mp4").read_bytes()
    (root / "videos" / "cam2.mp4").write_bytes(data[: len(data) // 2])  # the index (moov) is at the end: cut off
    with pytest.raises(CaptureError, match=r"videos/cam2\.mp4: cannot read the video") as e:
        load_capture(root)
    assert "\n" not in str(e.value)


def _video_capture(root: Path, n: int, rate: int = 30, skip=None, lengths=None) -> np.ndarray:
    """A 2-camera video capture whose frame ``i`` of camera ``v`` is flat grey ``8 * i + 3 * v + 20``, plus a stripe."""
    codec = _codec("libx264rgb")
    frames = np.zeros((V, n, H, W, 3), np.uint8)
    for v in range(V):
        for i in range(n):
            frames[v, i] = 8 * i + 3 * v + 20
            frames[v, i, :, : W // 2] = 200  # not a blank frame
    (root / "videos").mkdir(parents=True)
    write_calibration(root / "calibration.toml", make_calibs())
    for v in range(V):
        k = (lengths or {}).get(v, n)
        write_video(root / "videos" / f"cam{v + 1}.mp4", frames[v, :k], codec, rate, (skip or {}).get(v, ()))
    return frames


def _grey(batch, v) -> int:
    return int(round(float(batch.images[v, 0, 0, -1]) * 255))


def test_video_dropped_frames_keep_step(tmp_path, caplog):
    """A video whose timestamps jump over frames 7 and 8: the rest stays in step with the other camera."""
    root = tmp_path / "vid"
    _video_capture(root, 20, skip={1: (7, 8)})
    with caplog.at_level("WARNING", logger="mocap_torch.capture"):
        cap = load_capture(root)
    assert cap.n_frames == 20
    msg = [w for w in cap.warnings if "cam2.mp4" in w]
    assert msg and "2 frames dropped" in msg[0] and "frames 7-8" in msg[0] and "'cam2' is skipped" in msg[0], cap.warnings
    assert any("2 frames dropped" in r.getMessage() for r in caplog.records)
    assert cap.available[:, 0].all() and cap.available[:, 1].tolist() == [i not in (7, 8) for i in range(20)]
    for b in cap.frames():
        assert _grey(b, 0) == 8 * b.index + 3 * 0 + 20
        if b.index in (7, 8):
            assert b.present.tolist() == [True, False] and b.dropped == (("cam2", "missing"),)
            assert float(b.images[1].abs().max()) == 0.0
        else:
            assert b.present.all() and _grey(b, 1) == 8 * b.index + 3 + 20, b.index  # in step, not shifted by 2
    for i in (15, 3, 19, 9, 6):  # random access too
        b = cap.read(i)
        assert _grey(b, 1) == 8 * i + 23 and b.present.all()
    cap.close()


def test_video_frame_that_does_not_decode(tmp_path, monkeypatch):
    """A frame the decoder fails on: that camera is absent from it, and the video reads on after it."""
    from mocap_torch.capture.video import _VideoSource

    root = tmp_path / "vid"
    _video_capture(root, 12)
    real = _VideoSource._convert

    def convert(self, frame, k):
        if self.name == "cam2" and k == 5:
            raise CaptureError(self.path, f"cannot decode frame {k} (test)")
        return real(self, frame, k)

    monkeypatch.setattr(_VideoSource, "_convert", convert)
    cap = load_capture(root)
    got = list(cap.frames())
    assert [b.dropped for b in got] == [(("cam2", "unreadable"),) if i == 5 else () for i in range(12)]
    assert all(_grey(b, 1) == 8 * b.index + 23 for b in got if b.index != 5)  # in step after the failure
    cap.close()


def test_video_shorter_camera(tmp_path):
    root = tmp_path / "vid"
    _video_capture(root, 12, lengths={0: 9})
    cap = load_capture(root)
    assert cap.n_frames == 12
    (msg,) = cap.warnings
    assert "cam1.mp4: 9 frames but cam2.mp4 has 12: camera 'cam1' is skipped for the last 3" in msg
    got = [(b.index, b.present.tolist()) for b in cap.frames()]
    assert got == [(i, [i < 9, True]) for i in range(12)]
    cap.close()


def test_video_frame_rate(tmp_path):
    root = tmp_path / "vid"
    _video_capture(root, 6, rate=25)
    assert load_capture(root).fps == pytest.approx(25.0)  # no scene.toml: the videos' rate
    (root / "scene.toml").write_text("fps = 30.0\n")
    cap = load_capture(root)
    assert cap.fps == 30.0 and any("fps = 30 but the videos run at 25" in w for w in cap.warnings)


# ----------------------------------------------------------------------------- malformed folders
@pytest.fixture
def tiny(tmp_path) -> Path:
    root = tmp_path / "cap"
    write_tiny(root)
    return root


def _png(path: Path, w: int, h: int) -> None:
    Image.fromarray(np.zeros((h, w), np.uint8)).save(path)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


MALFORMED = {
    "no folder": (lambda r: shutil.rmtree(r), r"cap: not a capture folder"),
    "no calibration": (lambda r: (r / "calibration.toml").unlink(), r"calibration\.toml: missing"),
    "bad calibration": (
        lambda r: (r / "calibration.toml").write_text((r / "calibration.toml").read_text().replace("rotation", "rotashun", 1)),
        r"calibration\.toml: camera \[cam1\]: missing key 'rotation'",
    ),
    "calibrated at another size": (  # cameras may differ (issue #15), but a camera's images must be its calibration's size
        lambda r: (r / "calibration.toml").write_text((r / "calibration.toml").read_text().replace("[32.0, 24.0]", "[64.0, 48.0]", 1)),
        r"images/cam1/000000\.png: image of camera 'cam1' is 32x24 but calibration\.toml says 64x48, more than padding could explain .*: "
        r"calibrate camera 'cam1' at 32x24 \(its size and matrix in calibration\.toml\) or resize the images to 64x48$",
    ),
    "no images": (lambda r: shutil.rmtree(r / "images"), r"cap: no images/ or videos/ folder"),
    "empty images": (
        lambda r: [shutil.rmtree(d) for d in (r / "images").iterdir()],
        r"images: empty images/ folder",
    ),
    "missing camera folder": (lambda r: shutil.rmtree(r / "images" / "cam2"), r"images/cam2: missing image folder for camera 'cam2'"),
    "empty camera folder": (
        lambda r: [f.unlink() for f in (r / "images" / "cam2").iterdir()],
        r"images/cam2: empty camera folder",
    ),
    "not from 0": (
        lambda r: [(r / "images" / c / "000000.png").rename(r / "images" / c / "000003.png") for c in ("cam1", "cam2")],
        r"images/cam1: frame numbering must start at 0, the first file is 000001\.png",
    ),
    "sparse numbering": (
        lambda r: (r / "images" / "cam2" / "000002.png").rename(r / "images" / "cam2" / "000099.png"),
        r"images/cam2: camera 'cam2' has 3 frames spread over frames 0..99: more than half are missing",
    ),
    "masks count": (
        lambda r: (r / "masks" / "cam1" / "000002.png").unlink(),
        r"masks/cam1: no mask for frame 2 \(1 missing: 2\)",
    ),
    "mask without image": (
        lambda r: (r / "images" / "cam1" / "000001.png").unlink(),
        r"masks/cam1/000001\.png: a mask for frame 1, which camera 'cam1' does not have",
    ),
    "masks camera missing": (lambda r: shutil.rmtree(r / "masks" / "cam2"), r"masks/cam2: missing mask folder for camera 'cam2'"),
    "background missing": (
        lambda r: (r / "background" / "cam2.png").unlink(),
        r"background/cam2\.png: missing background image for camera 'cam2'",
    ),
    "image size": (
        lambda r: _png(r / "images" / "cam2" / "000000.png", 16, 12),
        r"images/cam2/000000\.png: image of camera 'cam2' is 16x12 but calibration\.toml says 32x24",
    ),
    "mask size": (
        lambda r: _png(r / "masks" / "cam1" / "000000.png", 16, 12),
        r"masks/cam1/000000\.png: mask of camera 'cam1' is 16x12",
    ),
    "background size": (
        lambda r: _png(r / "background" / "cam1.png", 16, 12),
        r"background/cam1\.png: background of camera 'cam1' is 16x12",
    ),
    "truncated png": (
        lambda r: _truncate(r / "images" / "cam1" / "000000.png"),
        r"images/cam1/000000\.png: truncated PNG \(the image of camera 'cam1' ends before its IEND chunk",
    ),
    "not a png": (
        lambda r: (r / "masks" / "cam2" / "000000.png").write_bytes(b"hello"),
        r"masks/cam2/000000\.png: not a PNG file \(the mask of camera 'cam2'",
    ),
    "truncated png later": (
        lambda r: _truncate(r / "images" / "cam2" / "000002.png"),
        r"images/cam2/000002\.png: truncated PNG",
    ),
    "empty png": (
        lambda r: (r / "masks" / "cam1" / "000001.png").write_bytes(b""),
        r"masks/cam1/000001\.png: empty file",
    ),
    "scene": (lambda r: (r / "scene.toml").write_text("fps = -3.0\n"), r"scene\.toml: fps must be positive"),
    "scene occlusion": (
        lambda r: (r / "scene.toml").write_text("[[occlusions]]\nstart = 1\nend = 4\n"),
        r"scene\.toml: occlusion 1: end=4 is past the capture's 3 frames",
    ),
    "ground truth too long": (
        lambda r: __import__("mocap_torch.capture", fromlist=["write_trc"]).write_trc(
            r / "ground_truth.trc", Trc(["Pelvis"], np.zeros((4, 1, 3)), 30.0)
        ),
        r"ground_truth\.trc: has 4 frames but the capture has 3",
    ),
    "ground truth broken": (
        lambda r: (r / "ground_truth.trc").write_text("PathFileType\t4\nDataRate\nx\n"),
        r"ground_truth\.trc: line 3: header DataRate",
    ),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed(tiny, case):
    breaks, match = MALFORMED[case]
    breaks(tiny)
    with pytest.raises(CaptureError, match=match) as e:
        load_capture(tiny)
    assert str(e.value).startswith(str(e.value.path)) and "\n" not in str(e.value)


def _corrupt_pixels(path: Path) -> None:
    """Damage the compressed pixel data of a PNG, leaving its structure (signature, size, IEND) intact."""
    data = bytearray(path.read_bytes())
    i = data.index(b"IDAT") + 8
    data[i : i + 16] = bytes(16)
    path.write_bytes(bytes(data))


def test_bad_later_frame_is_a_dropped_camera(tiny, caplog):
    _corrupt_pixels(tiny / "images" / "cam2" / "000002.png")
    _corrupt_pixels(tiny / "masks" / "cam1" / "000001.png")
    cap = load_capture(tiny)  # the structure of every PNG is checked at load; the pixels when decoded
    assert cap.read(0).present.all()
    with caplog.at_level("WARNING", logger="mocap_torch.capture"):
        b1, b2 = cap.read(1), cap.read(2)
    assert b1.dropped == (("cam1", "unreadable"),) and b1.present.tolist() == [False, True]
    assert float(b1.masks[0].max()) == 0.0 and float(b1.images[0].max()) == 0.0
    assert b2.dropped == (("cam2", "unreadable"),) and float(b2.images[1].max()) == 0.0
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "images/cam2/000002.png: cannot read the image of camera 'cam2'" in text and "skipped for frame 2" in text
    assert [b.dropped for b in cap.frames()] == [(), (("cam1", "unreadable"),), (("cam2", "unreadable"),)]
    cap.close()


def test_gap_in_numbering_is_a_dropped_camera(tiny):
    images, *_ = tiny_data()
    for sub in ("images", "masks"):
        (tiny / sub / "cam2" / "000001.png").unlink()
        (tiny / sub / "cam1" / "000002.png").unlink()
    cap = load_capture(tiny)
    assert cap.n_frames == F
    assert cap.available.tolist() == [[True, True], [True, False], [False, True]]
    assert cap.image_path("cam2", 1) is None and cap.mask_path("cam1", 2) is None
    assert any("images/cam2: 1 of 3 frames missing (1): camera 'cam2' is skipped for them" in w for w in cap.warnings)
    got = list(cap.frames())
    assert [b.present.tolist() for b in got] == [[True, True], [True, False], [False, True]]
    assert got[1].dropped == (("cam2", "missing"),) and got[2].dropped == (("cam1", "missing"),)
    np.testing.assert_array_equal(to_uint8(got[1].images[0]).transpose(1, 2, 0), images[1][0])
    assert float(got[1].images[1].max()) == 0.0 and float(got[1].masks[1].max()) == 0.0
    cap.close()


def test_first_frame_missing_in_one_camera(tiny):
    for sub in ("images", "masks"):
        (tiny / sub / "cam1" / "000000.png").unlink()
    cap = load_capture(tiny)
    assert cap.available[:, 0].tolist() == [False, True, True] and cap.read(0).dropped == (("cam1", "missing"),)


def test_blank_frame_is_a_dropped_camera(tiny):
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(tiny / "images" / "cam1" / "000001.png")
    Image.fromarray(np.full((H, W), 90, np.uint8)).save(tiny / "images" / "cam2" / "000002.png")
    cap = load_capture(tiny)
    assert [b.dropped for b in cap.frames()] == [(), (("cam1", "blank"),), (("cam2", "blank"),)]


def test_validate_images_off(tiny, caplog):
    _png(tiny / "images" / "cam1" / "000000.png", 16, 12)
    cap = load_capture(tiny, validate_images=False)
    with caplog.at_level("WARNING", logger="mocap_torch.capture"):
        b = cap.read(0)
    assert b.dropped == (("cam1", "unreadable"),)
    assert any(re.search(r"images/cam1/000000\.png: .* is 16x12", r.getMessage()) for r in caplog.records)


def _decoders(monkeypatch):
    """The routes of ``png._read_image`` this machine has, each a maker of a context that makes it the one taken: the C
    library's unfilter (after libdeflate, then after zlib), libspng, Pillow."""
    import contextlib

    from mocap_torch.capture import png

    @contextlib.contextmanager
    def route(c_library: bool, libdeflate: bool, libspng: bool):
        with monkeypatch.context() as m:
            if not c_library:
                m.setattr(png, "_c_unfilter", lambda: None)
            if not libdeflate:
                m.setattr(png, "_libdeflate", None)
            if not libspng:
                m.setattr(png, "pyspng", None)
            yield

    routes = {"pillow": (False, False, False)}
    if png._c_unfilter() is not None:
        routes["c+zlib"] = (True, False, False)
        if png._libdeflate is not None:
            routes["c+libdeflate"] = (True, True, False)
    if png.pyspng is not None:
        routes["libspng"] = (False, False, True)
    return {name: (lambda flags=flags: route(*flags)) for name, flags in routes.items()}


@pytest.mark.parametrize("mode", ["RGB", "L", "RGBA", "P", "I;16"])
def test_png_decoders_agree(tmp_path, monkeypatch, mode):
    """8-bit grey and RGB PNGs decoded by the C library (after libdeflate or zlib) and by libspng (pyspng) are
    Pillow's pixels; the other kinds go to Pillow. A damaged file is the same CaptureError on every route."""
    from mocap_torch.capture import png

    g = np.random.default_rng(3)
    arr = g.integers(0, 256, (30, 40, 4 if mode == "RGBA" else 3), dtype=np.uint8)
    im = Image.fromarray(arr[..., :3]) if mode != "RGBA" else Image.fromarray(arr, "RGBA")
    if mode == "L":
        im = im.convert("L")
    elif mode == "P":
        im = im.convert("P")
    elif mode == "I;16":
        im = Image.fromarray((g.integers(0, 65536, (30, 40))).astype(np.uint16))
    path = tmp_path / "f.png"
    im.save(path)
    data = path.read_bytes()
    routes = _decoders(monkeypatch)
    with routes.pop("pillow")():
        slow = png._read_image(path, (40, 30), "image")
    for name, route in routes.items():
        path.write_bytes(data)
        with route():
            fast = png._read_image(path, (40, 30), "image")
            assert fast.dtype == slow.dtype and np.array_equal(fast, slow) and fast.flags.writeable, name
            with pytest.raises(CaptureError, match="is 40x30 but calibration.toml says 41x30"):
                png._read_image(path, (41, 30), "image")
            path.write_bytes(data[: len(data) // 2] + data[-12:])  # the IEND kept, the image data cut
            with pytest.raises(CaptureError, match="cannot read the image"):
                png._read_image(path, (40, 30), "image")
            flipped = bytearray(data)
            flipped[len(data) // 2] ^= 0xFF  # one byte inside the image data: libspng alone may decode it to other pixels
            path.write_bytes(bytes(flipped))
            with pytest.raises(CaptureError, match="cannot read the image"):
                png._read_image(path, (40, 30), "image")


def _filtered_png(img: np.ndarray, filters: list[int], idat_chunks: int = 1) -> bytes:
    """A PNG of the 8-bit image ``(H, W)`` or ``(H, W, 3)`` whose row ``y`` takes PNG filter ``filters[y]``
    (0 none, 1 sub, 2 up, 3 average, 4 Paeth; the specification's section 9, written out here per byte), its
    image data split into ``idat_chunks`` IDAT chunks."""
    import struct
    import zlib

    h, w = img.shape[:2]
    bpp = 1 if img.ndim == 2 else img.shape[2]
    rows = img.reshape(h, w * bpp).astype(np.int32)
    out = bytearray()
    for y in range(h):
        x, up = rows[y], rows[y - 1] if y else np.zeros(w * bpp, np.int32)
        left = np.concatenate([np.zeros(bpp, np.int32), x[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int32), up[:-bpp]])
        f = filters[y]
        if f == 4:
            pa, pb, pc = np.abs(up - upleft), np.abs(left - upleft), np.abs(left + up - 2 * upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, up, upleft))
        else:  # a type over 4 is no filter: the rows of a damaged file
            pred = [0 * x, left, up, (left + up) // 2][f] if f < 4 else 0 * x
        out += bytes([f]) + ((x - pred) % 256).astype(np.uint8).tobytes()
    stream = zlib.compress(bytes(out))

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    cut = np.linspace(0, len(stream), idat_chunks + 1).astype(int)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0 if bpp == 1 else 2, 0, 0, 0)
    idat = b"".join(chunk(b"IDAT", stream[a:b]) for a, b in zip(cut[:-1], cut[1:]))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + idat + chunk(b"IEND", b"")


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("size", [(1, 1), (1, 6), (5, 1), (13, 9)])
def test_png_rows_of_every_filter_decode_as_pillow_does(tmp_path, monkeypatch, channels, size):
    """Rows of each of the five PNG filters, after each other filter (the first row's filters over a zero row
    too), in full-range pixels and in a few levels that make Paeth's ties: every route's pixels are Pillow's.
    Image data in several IDAT chunks; an unknown filter type is a CaptureError naming the file."""
    from mocap_torch.capture import png

    h, w = size
    g = np.random.default_rng(h * 10 + w + channels)
    routes = _decoders(monkeypatch)
    path = tmp_path / "f.png"
    for levels in (256, 6):
        for first in range(5):
            img = g.integers(0, 256, (h, w, channels) if channels == 3 else (h, w)).astype(np.uint8)
            if levels == 6:  # a few levels, and c = 2, b = 3, a = 0 at every odd pixel of odd rows: Paeth's tie of a with c
                img = np.array([0, 1, 2, 3, 254, 255], np.uint8)[img % 6]
                img[0::2, 0::2], img[0::2, 1::2], img[1::2, 0::2] = 2, 3, 0
            filters = [(first + y * 2 + y // 5) % 5 for y in range(h)]  # every pair of filters follows in 13 rows
            path.write_bytes(_filtered_png(img, filters, idat_chunks=3))
            with routes["pillow"]():
                ref = png._read_image(path, (w, h), "image")
            assert np.array_equal(ref, img)  # the file says what it should, Pillow reads it
            for name, route in routes.items():
                np.full(img.shape, 77, np.uint8)  # freed at once: a decoder that leaves pixels unwritten would likely get it, not the last route's image
                with route():
                    assert np.array_equal(png._read_image(path, (w, h), "image"), img), (name, levels, filters)
    data = bytearray(_filtered_png(img, [5] + [0] * (h - 1)))
    path.write_bytes(bytes(data))
    for name, route in routes.items():
        with route(), pytest.raises(CaptureError, match=r"f\.png.*cannot read the image"):
            png._read_image(path, (w, h), "image")
