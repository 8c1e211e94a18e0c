"""End to end: mocap-track on a short generated capture, as a user runs it."""

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mocap_torch.capture import read_trc
from mocap_torch.config import ConfigError, register
from mocap_torch.paths import config_dir
from mocap_torch.synth import cached_scene
from mocap_torch.track import _shape_stride, run

FRAMES = 45


@pytest.fixture(scope="module")
def scene():
    return cached_scene(preset="home", frames=FRAMES, seed=0)


def _cfg(*overrides):
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="track", overrides=list(overrides))


@pytest.fixture(scope="module")
def tracked(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = _cfg(f"capture.path={scene}", "output.progress=false", "output.overlay_every=20", "output.video=true")
    summary = run(cfg, out)
    return out, summary


def test_outputs(tracked):
    out, summary = tracked
    for name in ("trajectory.trc", "trajectory.c3d", "overlay.mp4", "states.csv", "uncertainty.csv", "metrics.json", "errors.csv", "error_over_time.png", "run.json"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in (out / "overlays").iterdir()) == ["frame_000000.png", "frame_000020.png", "frame_000040.png"]
    trc = read_trc(out / "trajectory.trc")
    assert trc.xyz.shape == (FRAMES, 9, 3) and np.isfinite(trc.xyz).all()
    assert trc.names[0] == "Pelvis" and "LAnkle" in trc.names
    m = json.loads((out / "metrics.json").read_text())
    for joint in trc.names:
        assert set(m["joints_cm"][joint]) == {"mean", "max"}
        assert set(m["pixels"][joint]) == {"mean", "max"}
    assert isinstance(m["recovery_s"], list)
    assert m["frames"] == FRAMES and m["fps"] > 0
    info = json.loads((out / "run.json").read_text())
    assert info["seed"] == 0 and info["version"] and info["complete"]
    # body.shape=auto (the default): the legs fitted to the first seconds, written beside the trajectory
    shape = json.loads((out / "body_shape.json").read_text())
    assert info["body_shape"]["fitted"] and shape["model"] == "paper8" and len(shape["frames"]) >= 3
    assert 0.8 <= shape["shape"]["thigh"] == shape["shape"]["shin"] <= 1.2 and info["stage_s"]["body_shape"] > 0
    # scene.toml's height checked against the silhouettes' (the hull's top): right, so kept
    h = shape["stature_m"]
    assert h["scaled"] == 1.0 and abs(h["measured_m"] - h["given_m"]) < 0.1 * h["given_m"], h
    assert "girth_area" not in shape  # body.shape_girth=keep, the default: the girth not measured
    states = (out / "states.csv").read_text().splitlines()
    assert len(states) == FRAMES + 1 and states[0].endswith("flag,spread_cm,spread_max_cm,spread_max_joint,trajectory")
    assert all(r.endswith(",raw") for r in states[1:])  # output.smooth=none: trajectory.trc as tracked
    assert not (out / "trajectory_raw.trc").exists() and m["smoothing"] == {"method": "none"} and "raw" not in m
    unc = (out / "uncertainty.csv").read_text().splitlines()
    assert unc[0] == "frame,time," + ",".join(f"{n}_cm" for n in trc.names) and len(unc) == FRAMES + 1


def test_c3d_and_video_open_in_the_usual_tools(tracked):
    import warnings

    import av
    import c3d

    out, _ = tracked
    trc = read_trc(out / "trajectory.trc")
    with open(out / "trajectory.c3d", "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = c3d.Reader(fh)
        assert [str(x).strip() for x in r.point_labels] == trc.names
        assert r.header.frame_rate == pytest.approx(30.0)
        frames = [p for _, p, *_ in r.read_frames(copy=True)]
    assert len(frames) == FRAMES
    assert np.allclose(frames[7][:, :3] / 1000.0, trc.xyz[7], atol=1e-3)  # mm, same world frame
    with av.open(str(out / "overlay.mp4")) as v:
        n = sum(1 for _ in v.decode(video=0))
        assert n == FRAMES and v.streams.video[0].width == 640


def test_tracks_the_walk(tracked):
    out, _ = tracked
    m = json.loads((out / "metrics.json").read_text())
    assert m["joints_cm"]["Pelvis"]["mean"] < 15.0, m["joints_cm"]


def test_bad_values_fail_before_work(scene, tmp_path):
    for override, words in [
        ("diffusion.particles=0", "diffusion.particles"),
        ("scores.name=PX", "PCO"),
        ("observe.edges=everywhere", "near_silhouette"),
        ("capture.preset=moon", "occlusion"),
        ("body.shape_spread=1.5", "shape_spread"),
        ("body.shape_groups=[thigh+-shin]", "shape_groups"),
        ("body.shape_groups=[thigh,wing]", "wing not a segment"),
        ("body.shape_trade=wing", "shape_trade: 'wing' not a segment"),
        ("body.shape_girth=wide", "shape_girth"),
        ("filter.ensemble=0", "filter.ensemble"),
        ("body.shape_rate=-30", "shape_rate"),
        ("body.shape_rate=nan", "shape_rate"),
    ]:
        with pytest.raises(ConfigError, match=words):
            run(_cfg(f"capture.path={scene}", override), tmp_path / "x")


def test_cli_unknown_group_option_lists_choices(tmp_path):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    r = subprocess.run(
        [sys.executable, "-m", "mocap_torch.track", "scores=XYZ", f"hydra.run.dir={tmp_path}"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0
    assert "PCO" in r.stderr and "XYZ" in r.stderr


def test_cli_bad_capture_exits_2(tmp_path):
    (tmp_path / "cap").mkdir()
    r = subprocess.run(
        [sys.executable, "-m", "mocap_torch.track", f"capture.path={tmp_path / 'cap'}", f"hydra.run.dir={tmp_path / 'out'}"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "calibration.toml" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- cameras that drop out
def _dropout_scene(scene, root):
    """The scene with camera cam2 missing frames 10-19 (a gap in its numbering) and cam3's frame 30 black."""
    from PIL import Image

    root.mkdir()
    for name in ("calibration.toml", "scene.toml", "ground_truth.trc", "background"):
        (root / name).symlink_to(scene / name)
    for cam in ("cam1", "cam2", "cam3", "cam4"):
        d = root / "images" / cam
        d.mkdir(parents=True)
        for p in sorted((scene / "images" / cam).iterdir()):
            i = int(p.stem)
            if cam == "cam2" and 10 <= i < 20:
                continue
            if cam == "cam3" and i == 30:
                Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(d / p.name)
                continue
            (d / p.name).symlink_to(p)
    return root


def test_camera_dropping_out_is_skipped(scene, tmp_path, capsys, monkeypatch):
    from mocap_torch.filter import FactoredFilter

    weights = {}
    real_step = FactoredFilter.step

    def step(self, maps, *a, **k):
        weights[len(weights)] = None if maps.camera_weight is None else maps.camera_weight.tolist()
        return real_step(self, maps, *a, **k)

    monkeypatch.setattr(FactoredFilter, "step", step)
    cap = _dropout_scene(scene, tmp_path / "cap")
    out = tmp_path / "run"
    summary = run(_cfg(f"capture.path={cap}", "output.progress=false", "output.overlay_every=0", "output.plots=false", "body.shape=none", "filter.refine=none"), out)
    expected = {"cam2": {"frames": 10, "missing": 10}, "cam3": {"frames": 1, "blank": 1}}
    assert summary["skipped_cameras"] == expected
    assert json.loads((out / "run.json").read_text())["skipped_cameras"] == expected
    assert all(weights[i] == [1.0, 0.0, 1.0, 1.0] for i in range(10, 20)), weights
    assert weights[30] == [1.0, 1.0, 0.0, 1.0] and weights[5] is None and weights[25] is None
    import csv

    with open(out / "states.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["cameras_skipped"] for r in rows] == ["cam2" if 10 <= i < 20 else "cam3" if i == 30 else "" for i in range(FRAMES)]
    printed = capsys.readouterr().out
    assert "cameras skipped: cam2 for 10 of 45 frames (10 missing); cam3 for 1 of 45 frames (1 blank)" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert m["joints_cm"]["Pelvis"]["mean"] < 15.0, m["joints_cm"]  # tracking went on with the other three


# ----------------------------------------------------------------------------- interrupted runs
def _interrupt(scene, out, sig, after=3):
    """mocap-track on the scene, sent ``sig`` once the progress bar shows ``after`` frames done."""
    import re
    import threading
    import time

    p = subprocess.Popen(
        ["mocap-track", f"capture.path={scene}", f"hydra.run.dir={out}", "output.overlay_every=0", "output.plots=false", "body.shape=none", "filter.refine=none"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )  # fmt: skip
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(chunk) for chunk in iter(lambda: p.stderr.read1(4096), b"")], daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None:
        done = [int(n) for n in re.findall(rb"(\d+)/%d \[" % FRAMES, bytes(err))]
        if done and max(done) >= after:
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run ended before it could be interrupted"
    p.send_signal(sig)
    stdout = p.stdout.read().decode()
    rc = p.wait(timeout=120)
    reader.join(timeout=10)
    return rc, stdout, bytes(err).decode(errors="replace")


@pytest.mark.parametrize("signame, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_interrupted_run_keeps_the_frames_done(scene, tmp_path, signame, code):
    import shlex
    import signal

    out = tmp_path / "run"
    rc, stdout, stderr = _interrupt(scene, out, getattr(signal, signame))
    assert rc == code, (rc, stdout, stderr[-3000:])
    assert "Traceback" not in stderr, stderr[-3000:]
    trc = read_trc(out / "trajectory.trc")
    assert 3 <= trc.n_frames < FRAMES and np.isfinite(trc.xyz).all()
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, trc.n_frames + 1))
    info = json.loads((out / "run.json").read_text())
    assert info["complete"] is False and info["frames"] == [0, trc.n_frames]
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]  # nothing half-written
    n = trc.n_frames
    assert f"interrupted: trajectory.trc holds frames 0..{n - 1} ({n} of {FRAMES}); to go on from frame {n}, run:" in stdout
    cmd = shlex.split(stdout.strip().splitlines()[-1])
    assert cmd[0] == "mocap-track" and f"capture.path={scene}" in cmd and f"capture.start={n}" in cmd
    assert f"hydra.run.dir={out}-from{n}" in cmd
    if signame == "SIGINT":  # the printed command goes on (two frames of it, to keep the test short)
        r = subprocess.run([*cmd, "capture.frames=2", "output.progress=false"], capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-3000:]
        nxt = read_trc(Path(f"{out}-from{n}") / "trajectory.trc")
        np.testing.assert_array_equal(nxt.frame_numbers, [n + 1, n + 2])


def _starts_near_the_truth(tracker, capture, start) -> bool:
    """After a pass with ``filter.start=start``: ``search`` leaves no start pose (False); ``backward``
    hands on a pose whose Pelvis is within 15 cm of the first frame's truth (True)."""
    import torch

    pose = tracker.filter.start_pose
    if start == "search":
        assert pose is None
        return False
    truth = capture.ground_truth
    pelvis = tracker.body.joints(pose[None].to(tracker.body.dtype))[0, 0]
    true = torch.as_tensor(truth.xyz[0, list(truth.names).index("Pelvis")], dtype=pelvis.dtype)
    assert float((pelvis - true).norm()) < 0.15
    return True


@pytest.mark.parametrize("start", ["search", "backward"])
def test_the_shape_pass_hands_the_start_on(scene, start):
    """Tracker.calibrate_shape with ``filter.start``: ``search`` leaves the first frame to a search;
    ``backward`` tracks the pass back to its first frame and hands that estimate on, near the truth."""
    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker

    capture = load_capture(scene)
    tracker = Tracker.from_config(_cfg(f"capture.path={scene}", f"filter.start={start}"), capture, background=capture.background())
    import torch

    fit = tracker.calibrate_shape(capture.frames(start=0, stop=20, masks=True), frames=4)
    assert fit is not None and tracker.filter.particles is None and tracker.frames == 0
    if not _starts_near_the_truth(tracker, capture, start):
        assert not tracker._kept  # no pass back: nothing held for the run
        return
    # the pass's maps are kept for the run's own pass over its frames, each frame's own
    assert sorted(tracker._kept) == list(range(20))
    for b in capture.frames(start=0, stop=20, masks=True):
        fresh = tracker.maps(b.images, b.masks, b.present, b.index)
        assert torch.equal(tracker._kept[b.index].silhouette, fresh.silhouette) and torch.equal(tracker._kept[b.index].distance, fresh.distance)
    batch = next(iter(capture.frames(start=0, stop=1, masks=True)))
    first = tracker.step(batch.images, batch.masks, batch.present, batch.index)
    assert first.reinitialised and tracker.filter.start_pose is None  # walked in the search's place
    assert 0 not in tracker._kept and len(tracker._kept) == 19  # used once, then let go


def test_the_run_takes_the_start_pass_estimates(scene):
    """Tracker.calibrate_shape(resume=True): the pass back's estimates of the frames but the last are the
    run's (the first is the pose a pass without resume hands on), and the filter goes on from the pass
    forward's state before the last frame, in the fitted body: the run's steps over those frames return
    the estimates as they are, and the last frame is tracked from that state."""
    import torch

    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker

    capture = load_capture(scene)
    cfg = _cfg(f"capture.path={scene}", "filter.start=backward")
    make = lambda: Tracker.from_config(cfg, capture, background=capture.background())  # noqa: E731
    frames = lambda stop: capture.frames(start=0, stop=stop, masks=True)  # noqa: E731
    plain, resumed = make(), make()
    assert plain.calibrate_shape(frames(20), frames=4) is not None
    fit = resumed.calibrate_shape(frames(20), frames=4, resume=True)
    assert fit is not None and resumed.body.shape == plain.body.shape
    assert sorted(resumed.start_frames) == list(range(19)) and not plain.start_frames
    assert torch.equal(resumed.start_frames[0].pose, plain.filter.start_pose.cpu())
    forward = make()  # the pass forward alone, over the frames before the last
    for b in frames(19):
        forward.step(b.images, b.masks, b.present, b.index)
    assert torch.equal(resumed.filter.particles, forward.filter.particles) and resumed.filter.start_pose is None
    assert sorted(resumed._kept) == [19]
    taken = dict(resumed.start_frames)
    for b in frames(20):
        f = resumed.step(None if b.index < 19 else b.images, b.masks, b.present, b.index)
        if b.index < 19:
            assert f.timings == {} and torch.equal(f.pose, taken[b.index].pose) and f.index == b.index
        else:
            assert f.timings and not f.reinitialised and not resumed.start_frames and not resumed._kept
    assert resumed.frames == 20
    with pytest.raises(ValueError, match="stride must be 1"):
        make().calibrate_shape(frames(20), resume=True, stride=2)


def test_a_run_without_the_start_frames_images_tracks_as_one_with_them(scene, tmp_path):
    """mocap-track takes the start pass's estimates; without overlay.mp4 it decodes only the overlays'
    images of those frames again, and the decoding process goes on from the pass's last frame: the
    trajectory is the same to the bit as a run that draws every frame, and so are its overlays' frames."""
    runs = {}
    for video in ("true", "false"):
        out = tmp_path / video
        run(_cfg(f"capture.path={scene}", "output.progress=false", "output.overlay_every=20", f"output.video={video}", "body.shape_seconds=1"), out)
        runs[video] = out
        info = json.loads((out / "run.json").read_text())
        assert info["start_frames_taken"] == 29 and info["steady_frames"] == FRAMES - 29 - 10, info
        assert sorted(p.name for p in (out / "overlays").iterdir()) == ["frame_000000.png", "frame_000020.png", "frame_000040.png"]
    assert (runs["true"] / "trajectory.trc").read_bytes() == (runs["false"] / "trajectory.trc").read_bytes()
    assert (runs["true"] / "states.csv").read_text() == (runs["false"] / "states.csv").read_text()
    for name in ("frame_000000.png", "frame_000020.png"):
        assert (runs["true"] / "overlays" / name).read_bytes() == (runs["false"] / "overlays" / name).read_bytes()


def test_the_ensemble_keeps_the_estimate_that_fits_best(scene):
    """``filter.ensemble=3``: three filters, each its own draws, track the same frames from the same start;
    each frame's result is the pose of the one whose estimate fits the silhouettes best, and its
    timings are all three filters'. The first filter tracks as a single one does, to the bit."""
    import torch

    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker

    capture = load_capture(scene)
    tracker = Tracker.from_config(_cfg(f"capture.path={scene}", "filter.ensemble=3"), capture, background=capture.background())
    assert len(tracker.filters) == 3 and tracker.filters[0] is tracker.filter
    seen = []
    for f in tracker.filters:
        step = f.step

        def record(maps, step=step):
            res = step(maps)
            seen.append(res)
            return res

        f.step = record
    kept = []
    for b in capture.frames(start=0, stop=12, masks=True):
        frame = tracker.step(b.images, b.masks, b.present, b.index)
        results, seen[:] = list(seen), []
        assert len(results) == 3
        best = max(range(3), key=lambda k: results[k].fit)
        kept.append(best)
        assert torch.equal(frame.pose, results[best].pose.cpu()) and frame.fit == results[best].fit
        assert frame.timings["likelihood"] == pytest.approx(sum(r.timings["likelihood"] for r in results))
    a, b_, c = (f.particles for f in tracker.filters)
    assert not torch.equal(a, b_) and not torch.equal(a, c)  # their own draws
    single = Tracker.from_config(_cfg(f"capture.path={scene}"), capture, background=capture.background())
    for b in capture.frames(start=0, stop=12, masks=True):
        single.step(b.images, b.masks, b.present, b.index)
    assert torch.equal(single.filter.particles, a) and torch.equal(single.filter.history[-1], tracker.filter.history[-1])
    assert len(set(kept)) > 1, kept  # on this walk the best is not always the same filter


def test_the_shape_pass_measures_the_subjects_height(scene):
    """The shape pass's height (``Tracker._measure_height``, on four frames' maps with the truth's place):
    a body 20 % too short is scaled to the silhouettes' height by ``measure`` and ``check``, left by
    ``keep``; the true height is left by ``check`` (within 10 %) and rescaled only slightly by ``measure``."""
    import torch

    from mocap_torch.body import load_body
    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker

    capture = load_capture(scene)
    truth = capture.ground_truth
    true = load_body("paper8", height=capture.scene.subject_height).stature()
    cases = ((0.8, "measure", True), (0.8, "check", True), (0.8, "keep", False), (1.0, "check", False), (1.0, "measure", True))
    for height, mode, scaled in cases:
        cfg = _cfg(f"capture.path={scene}", f"body.height={capture.scene.subject_height * height}", "likelihood.compile=false")
        tracker = Tracker.from_config(cfg, capture, background=capture.background())
        maps, poses = [], []
        for b in capture.frames(start=0, stop=40, step=10, masks=True):
            maps.append(tracker.maps(b.images, b.masks, b.present, b.index))
            q = tracker.body.zero_pose(1)[0]
            tx, ty, _ = tracker.body.position_dofs
            q[tx], q[ty] = (float(v) for v in truth.xyz[b.index, list(truth.names).index("Pelvis"), :2])
            poses.append(q)
        sized, h = tracker._measure_height(torch.stack(poses), maps, mode)
        assert (h["scaled"] != 1.0) == scaled, (height, mode, h)
        if mode != "keep":
            assert abs(h["measured_m"] - true) < 0.05, h  # the hull's top: the head within a few cm
        if scaled:
            assert abs(tracker.body.stature() - true) < 0.05 and abs(tracker.body.shape["trunk"] - h["scaled"]) < 1e-4, h
            assert torch.allclose(sized[:, 2], torch.stack(poses)[:, 2] * h["scaled"], rtol=1e-3)  # the pelvis height scaled with the body
        else:
            assert tracker.body.shape["trunk"] == 1.0


def test_shape_groups_reach_the_fit(tmp_path):
    """``body.shape_groups`` is what the shape fit is asked to fit (the fit itself: tests/test_shape.py)."""
    from types import SimpleNamespace

    from mocap_torch.body import load_body
    from mocap_torch.track import _body_shape

    asked = {}

    def calibrate_shape(batches, **kw):
        asked.update(kw)
        return None  # as where the subject is not seen enough: nothing written

    tracker = SimpleNamespace(body=load_body("full"), calibrate_shape=calibrate_shape)
    capture = SimpleNamespace(fps=30.0, scene=SimpleNamespace(subject_height=None), frames=lambda **kw: iter(()))
    cfg = _cfg("body=full", "body.shape_groups=[thigh+shin,trunk,upper_arm+forearm]")
    assert _body_shape(cfg, tracker, capture, 0, 90, "cpu", tmp_path) == {"fitted": False, "seconds": pytest.approx(0.0, abs=1.0)}
    assert asked["groups"] == (("thigh", "shin"), ("trunk",), ("upper_arm", "forearm"))
    _body_shape(_cfg("body=full"), tracker, capture, 0, 90, "cpu", tmp_path)
    assert asked["groups"] == (("thigh", "shin"),) and asked["trade"] is None  # the default: the legs alone
    assert asked["girth"] == "keep"  # and no girth from the silhouettes' area
    _body_shape(_cfg("body=full", "body.shape_girth=area"), tracker, capture, 0, 90, "cpu", tmp_path)
    assert asked["girth"] == "area"
    tracker.body = load_body("paper8")
    _body_shape(_cfg("body=paper8"), tracker, capture, 0, 90, "cpu", tmp_path)
    assert asked["groups"] == (("thigh", "shin"), ("girth",)) and asked["trade"] == "trunk"  # paper8's: the girth too, the trunk against the legs
    _body_shape(_cfg("body=paper8", "body.shape_groups=[thigh+shin,trunk]"), tracker, capture, 0, 90, "cpu", tmp_path)
    assert asked["groups"] == (("thigh", "shin"), ("trunk",)) and asked["trade"] is None  # the trunk asked for: fitted on its own


@pytest.mark.parametrize("start", ["search", "backward"])
def test_a_shape_from_file_starts_as_a_fitted_one(scene, tmp_path, start):
    """``body.shape=FILE`` skips the fit, not ``filter.start``: with ``backward`` the first seconds are
    tracked there and back (Tracker.start_pass) and the first frame starts from the estimate there."""
    from mocap_torch.body import write_shape
    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker
    from mocap_torch.track import _body_shape

    capture = load_capture(scene)
    cfg = _cfg(f"capture.path={scene}", f"filter.start={start}", "body.shape_seconds=0.5")
    tracker = Tracker.from_config(cfg, capture, background=capture.background())
    shape = tmp_path / "body_shape.json"
    tracker.body.set_shape({"thigh": 1.04, "shin": 1.04})
    write_shape(shape, tracker.body, [0], [0.0], 0.0)
    tracker.body.set_shape({"thigh": 1.0, "shin": 1.0})
    cfg.body.shape = str(shape)
    record = _body_shape(cfg, tracker, capture, 0, FRAMES, "cpu", tmp_path)
    assert record["file"] == str(shape) and not record["fitted"] and tracker.body.shape["thigh"] == pytest.approx(1.04)
    assert record["start_pass"] == (start == "backward") and tracker.frames == 0 and tracker.filter.particles is None
    _starts_near_the_truth(tracker, capture, start)


def test_the_start_pass_of_a_fast_capture_tracks_every_kth_frame(scene, tmp_path):
    """``body.shape_rate``: a capture faster than it has its start pass (the shape fit's tracking there and
    back) over every k-th frame, the filter stepping as at that rate; the run then tracks every frame.
    The 30 frames/s test scene with a rate of 15: every second frame, and a rate of 0: all of them."""
    import torch

    from mocap_torch.capture import load_capture
    from mocap_torch.tracker import Tracker

    out = tmp_path / "every2"
    summary = run(_cfg(f"capture.path={scene}", "output.progress=false", "output.overlay_every=0", "body.shape_rate=15"), out)
    info = json.loads((out / "run.json").read_text())
    shape = info["body_shape"]
    assert shape["fitted"] and shape["stride"] == 2 and all(f % 2 == 0 for f in shape["frames"]), shape
    m = summary["metrics"]["joints_cm"]
    assert m["Pelvis"]["mean"] < 15 and len((out / "states.csv").read_text().splitlines()) == FRAMES + 1
    capture = load_capture(scene)
    for rate, fps, stride in ((30, 60.0, 2), (30, 50.0, 2), (30, 100.0, 4), (30, 30.0, 1), (30, 25.0, 1), (0, 120.0, 1), (15, 30.0, 2)):
        assert _shape_stride(_cfg(f"capture.path={scene}", f"body.shape_rate={rate}"), SimpleNamespace(fps=fps)) == stride, (rate, fps)
    cfg = _cfg(f"capture.path={scene}", "likelihood.compile=false")
    tracker = Tracker.from_config(cfg, capture, background=capture.background())
    f = tracker.filter
    fps, step = f.fps, f.step_size.clone()
    seen = []
    real_step = f.step

    def spy(maps):
        seen.append((f.fps, f.step_size.clone()))
        return real_step(maps)

    f.step = spy
    fit = tracker.calibrate_shape(capture.frames(start=0, stop=12, step=3, masks=True), stride=3)
    assert fit is not None and all(i % 3 == 0 for i in fit.frames)
    assert all(r == fps / 3 and torch.allclose(s, step * 3) for r, s in seen) and len(seen) == 4 + 3  # there and back
    assert f.fps == fps and torch.equal(f.step_size, step)  # restored for the run
