"""Frames decoded in a child process: the same stream as Capture.frames, errors brought back."""

import json
import shutil

import pytest
import torch

from mocap_torch import _warm
from mocap_torch.capture import load_capture
from mocap_torch.capture.prefetch import ProcessFrames, process_frames, shared_empty, slot_count
from mocap_torch.errors import CaptureError
from mocap_torch.synth import cached_scene


@pytest.fixture(scope="module")
def scene():
    return cached_scene(preset="home", frames=12, seed=0)


def test_same_frames_as_the_threads(scene):
    cap = load_capture(scene)
    ref = list(cap.frames(start=2, stop=9))
    got = list(process_frames(cap, 2, 9))
    assert [b.index for b in got] == [b.index for b in ref] == list(range(2, 9))
    for a, b in zip(ref, got):
        assert b.images.dtype == torch.float32 and torch.equal(a.images, b.images)
        assert torch.equal(a.present, b.present) and a.dropped == b.dropped
        assert (a.masks is None) == (b.masks is None)


@pytest.mark.parametrize("made_in_place", [True, False])
def test_the_slots_are_shared_memory_of_the_asked_shape(scene, monkeypatch, made_in_place):
    """The slots made in shared memory (or, where torch lacks its maker, copied there): shape, dtype, shared, and
    the frames through them those of the threads."""
    if not made_in_place:
        monkeypatch.setattr(torch.UntypedStorage, "_new_shared", None, raising=False)  # the maker is a base class's: shadowed
    x = shared_empty((3, 2, 3, 5, 7), torch.uint8)
    assert x.shape == (3, 2, 3, 5, 7) and x.dtype == torch.uint8 and x.is_shared() and x.is_contiguous()
    cap = load_capture(scene)
    ref, got = list(cap.frames(start=1, stop=4)), list(process_frames(cap, 1, 4))
    assert all(torch.equal(a.images, b.images) for a, b in zip(ref, got)) and len(got) == 3


def test_frames_decoded_at_half_are_the_resized_full_frames(scene):
    """``reduce=2`` on image files, in the child and in threads: float32 block means equal to the bit to
    the tracker's own resize of the full frames (8-bit rounding of them moved the accuracy suite)."""
    from mocap_torch.observe.resize import resize_images

    cap = load_capture(scene)
    full = list(cap.frames(start=0, stop=3))
    threads = list(cap.frames(start=0, stop=3, reduce=2))
    child = list(process_frames(cap, 0, 3, reduce=2))
    for f, t, c in zip(full, threads, child):
        want = resize_images(f.images, (f.images.shape[-1] // 2, f.images.shape[-2] // 2))
        assert torch.equal(t.images, want) and torch.equal(c.images, want)


def test_a_dropped_camera_comes_through(scene, tmp_path):
    root = tmp_path / "cap"
    shutil.copytree(scene, root)
    (root / "images" / "cam2" / "000004.png").unlink()  # cam2 dropped frame 4
    cap = load_capture(root)
    got = {b.index: b for b in process_frames(cap, 0, 8)}
    assert got[4].present.tolist() == [True, False, True, True]
    assert got[4].dropped == (("cam2", "missing"),)
    assert bool(got[3].present.all())


def test_an_error_in_the_child_is_the_same_error(scene, tmp_path):
    root = tmp_path / "cap"
    shutil.copytree(scene, root)
    cap = load_capture(root)
    (root / "calibration.toml").write_text("not [toml")  # broken after the parent checked it
    with pytest.raises(CaptureError, match="calibration.toml"):
        list(process_frames(cap, 0, 4))


def test_started_early_and_closed_unread(scene):
    """ProcessFrames starts its child at once (so its start-up overlaps other work); closed unread, the child ends."""
    cap = load_capture(scene)
    with ProcessFrames(cap, 0, 6) as early:
        assert early.proc.is_alive()
        got = [b.index for b in early]
    assert got == list(range(6)) and not early.proc.is_alive()
    unread = ProcessFrames(cap, 0, 6)
    unread.close()
    unread.close()  # idempotent
    assert not unread.proc.is_alive()


def test_a_child_started_before_the_imports_is_the_one_that_decodes(scene):
    """``mocap-track``'s entry point starts the decoding process before torch is imported
    (:mod:`mocap_torch._warm`): the first ProcessFrames takes that process, which decodes the same
    frames; the next one starts its own."""
    cap = load_capture(scene)
    try:
        assert _warm.start()
        assert not _warm.start()  # one at a time
        early = _warm._held[0]
        with ProcessFrames(cap, 2, 9) as taken:
            assert taken.proc is early
            got = list(taken)
        assert not early.is_alive()
        ref = list(cap.frames(start=2, stop=9))
        assert [b.index for b in got] == list(range(2, 9))
        for a, b in zip(ref, got):
            assert torch.equal(a.images, b.images) and torch.equal(a.present, b.present) and (a.masks is None) == (b.masks is None)
        with ProcessFrames(cap, 0, 2) as fresh:
            assert fresh.proc is not early
            assert [b.index for b in fresh] == [0, 1]
    finally:
        _warm.dismiss()


def test_a_child_started_early_and_not_taken_is_ended(scene):
    """A command that decodes nothing in a child (one frame, threads) ends the waiting process, also at exit."""
    assert _warm.start()
    early = _warm._held[0]
    _warm.dismiss()
    assert not early.is_alive() and _warm.take() is None
    _warm.dismiss()  # idempotent


def test_the_command_ends_a_child_it_did_not_take(scene, tmp_path):
    """``mocap-track`` on one frame (no decoding process needed) leaves no process behind, and bad input
    exits with its code at once, the started child ended."""
    import os
    import subprocess
    import sys
    import time

    code = (
        "import sys, mocap_torch._warm as w; w.start(); p = w._held[0]; sys.argv = ['mocap-track', *sys.argv[1:]]\n"
        "import atexit; atexit.register(lambda: print('PID', p.pid, flush=True))\n"
        "from mocap_torch.track import main; main()\n"
    )
    for args, rc in (([f"capture.path={scene}", "capture.frames=1", "body.shape=none"], 0), (["capture.path=/no/such/capture"], 2)):
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", code, *args, f"hydra.run.dir={tmp_path / str(rc)}", "output.progress=false"],
                             capture_output=True, text=True, timeout=120)  # fmt: skip
        assert res.returncode == rc, res.stderr[-2000:]
        pid = int(res.stdout.split("PID")[-1].split()[0])
        assert time.perf_counter() - t0 < 60
        with pytest.raises(ProcessLookupError):  # gone (killed and reaped by its parent)
            os.kill(pid, 0)


@pytest.mark.parametrize("shape", ["none", "auto"])
def test_a_run_decoded_in_the_child_is_the_threads_run(scene, tmp_path, shape):
    """``capture.decode=process`` reads the first frame in the tracker's own process and the rest in the
    child (started at the second; with ``body.shape=auto`` the shape pass's first frames before them): the
    same frames, in order, so the same trajectory as ``thread``."""
    import numpy as np
    from hydra import compose, initialize_config_dir

    from mocap_torch.capture import read_trc
    from mocap_torch.config import register
    from mocap_torch.paths import config_dir
    from mocap_torch.track import run

    register()
    common = [f"capture.path={scene}", "capture.start=2", "capture.frames=6", f"body.shape={shape}", "body.shape_seconds=0.2", "output.progress=false",
              "output.overlay_every=0", "output.plots=false"]  # fmt: skip
    out = {}
    for mode in ("process", "thread"):
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            cfg = compose(config_name="track", overrides=[*common, f"capture.decode={mode}"])
        info = run(cfg, tmp_path / mode)
        assert info["frames"] == 6
        record = json.loads((tmp_path / mode / "run.json").read_text())["body_shape"]
        assert (record is None) == (shape == "none") and (shape == "none" or record["fitted"])
        out[mode] = read_trc(tmp_path / mode / "trajectory.trc")
    assert list(out["process"].frame_numbers) == list(out["thread"].frame_numbers) == [3, 4, 5, 6, 7, 8]
    assert np.array_equal(out["process"].xyz, out["thread"].xyz)


def test_several_ranges_from_one_child(scene):
    """``ranges``: the body-shape pass's first frames, then the run's, from one child; a stretch left
    unread is skipped, and the child ends after the last one."""
    cap = load_capture(scene)
    want = {b.index: b.images for b in cap.frames(0, 8)}
    with ProcessFrames(cap, ranges=[(0, 4), (1, 8)]) as frames:
        first = [b for b in frames]
        assert [b.index for b in first] == [0, 1, 2, 3] and frames.proc.is_alive()
        second = list(frames)
        assert [b.index for b in second] == list(range(1, 8))
        assert all(torch.equal(b.images, want[b.index]) for b in first + second)
        assert not frames.proc.is_alive()
        with pytest.raises(RuntimeError, match="all of them iterated"):
            list(frames)
    with ProcessFrames(cap, ranges=[(0, 6), (2, 5)]) as frames:
        for b in frames:  # the first stretch left after one frame
            break
        assert [b.index for b in frames] == [2, 3, 4]


def test_the_child_decodes_as_far_ahead_as_memory_allows(scene, tmp_path):
    """slot_count: the budget's slots, half of a small shared-memory folder's free space, never fewer than 3
    nor more than 64 or the frames to decode; ProcessFrames takes it by default (and still streams every frame)."""
    mb = 2**20
    assert slot_count(4 * mb, 1000, budget=256 * mb, shm=str(tmp_path / "none")) == 64  # no such folder: the budget alone
    assert slot_count(5 * mb, 1000, budget=100 * mb, shm=str(tmp_path / "none")) == 20
    assert slot_count(5 * mb, 12, budget=256 * mb, shm=str(tmp_path / "none")) == 12
    assert slot_count(100 * mb, 1000, budget=256 * mb, shm=str(tmp_path / "none")) == 3
    assert slot_count(1, 1000, budget=0, shm=str(tmp_path)) == 3  # a folder that exists: its free space counts too
    cap = load_capture(scene)
    with ProcessFrames(cap, 0, 12) as frames:
        assert frames.slots == 12  # a small frame: the whole stretch fits
        assert [b.index for b in frames] == list(range(12))
    with ProcessFrames(cap, 0, 12, slots=3) as frames:
        assert frames.slots == 3 and [b.index for b in frames] == list(range(12))
