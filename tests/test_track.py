"""End to end: mocap-track on a short generated capture, as a user runs it."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from mocap_torch.capture import read_trc
from mocap_torch.config import ConfigError, register
from mocap_torch.paths import config_dir
from mocap_torch.synth import cached_scene
from mocap_torch.track import run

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
    for name in ("trajectory.trc", "trajectory.c3d", "overlay.mp4", "states.csv", "metrics.json", "errors.csv", "error_over_time.png", "run.json"):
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
    states = (out / "states.csv").read_text().splitlines()
    assert len(states) == FRAMES + 1 and states[0].endswith("flag")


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
