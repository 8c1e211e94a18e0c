"""The calibration check before tracking (issue 8, item 3): :mod:`mocap_torch.calibcheck`.

Two scenes, the synthetic ``home`` room (four corner cameras, furniture that
hides the subject from some of them; the first second, 4 frames) and the real
frame of ``sequenceB_1`` (four cameras, given masks). Every camera in turn is
made wrong, the same way on both scenes:

- rotated by 10 degrees about its centre: a tilt (about the camera's x axis),
  a pan (its y axis) and about an oblique axis;
- moved by 0.5 m along the world x or y axis;
- two cameras' calibrations exchanged (a neighbour and the diagonal one).

The check's threshold is its default, 0.7 (a camera's score: ``max(precision,
recall)`` of the others' hull in it, median over the frames). Measured when this
was written: the true calibrations score 0.89-0.98 (home) and 0.82-0.91
(sequenceB_1). With one camera wrong as below, the rig's worst leave-one-out
score falls to 0.63 or less, and the other three agree at 0.84 or more without
it (the wrong camera's own score against their hull is 0.00-0.77: it can pass,
a hull carved by three cameras of which two face each other is fat). Not tested,
because the check does not see them reliably: a 10 degree roll about the
optical axis (the subject near the image centre barely moves: missed on 4 of
the 8 cameras, rig scores 0.43-0.80) and a 0.5 m move in height (missed on 1 of
8, 0.47-0.72); nor, with only three cameras seeing the subject, which of them
is wrong.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import pytest
import torch

from mocap_torch.calibcheck import CalibrationCheck, check_calibration, check_capture, frame_indices
from mocap_torch.cameras import Cameras, rodrigues
from mocap_torch.capture import load_capture
from mocap_torch.observe import ObservationModel
from mocap_torch.synth import cached_scene

THRESHOLD = 0.7  # the default; the margins are in the module docstring


# ----------------------------------------------------------------- scenes
def _silhouettes(path, frames):
    capture = load_capture(path)
    model = ObservationModel(scale=0.5, background=capture.background())
    sils, scale = [], None
    for i in frames:
        obs = model(capture.frame(i), capture.mask(i))
        sils.append(obs.silhouette)
        scale = obs.scale
    return capture, capture.cameras().scaled(scale), sils


@pytest.fixture(scope="module")
def home():
    capture = load_capture(cached_scene(preset="home", frames=45, seed=0))
    frames = frame_indices(capture.n_frames, capture.fps)  # the first second
    capture, cams, sils = _silhouettes(capture.root, frames)
    return {"cams": cams, "sils": sils, "frames": frames, "obstacles": capture.scene.obstacles, "root": capture.root}


_SEQ_B: dict = {}


@pytest.fixture
def sequence_b(shared_data):
    if not _SEQ_B:
        capture, cams, sils = _silhouettes(shared_data / "sequenceB_1", [0])
        _SEQ_B.update(cams=cams, sils=sils, frames=[0], obstacles=None, root=capture.root)
    return _SEQ_B


@pytest.fixture(params=["home", "sequenceB_1"])
def scene(request):
    return request.getfixturevalue("home" if request.param == "home" else "sequence_b")


def check(scene, cams=None, **kw) -> CalibrationCheck:
    return check_calibration(cams or scene["cams"], scene["sils"], frames=scene["frames"], obstacles=scene["obstacles"], **kw)


# ----------------------------------------------------------------- wrong calibrations
def _with(cams, K=None, dist=None, R=None, t=None):
    return Cameras(cams.K if K is None else K, cams.dist if dist is None else dist, cams.R if R is None else R,
                   cams.t if t is None else t, cams.size, cams.names)  # fmt: skip


def swapped(cams, a, b):
    """Cameras ``a`` and ``b`` given each other's calibration (their images and names stay)."""
    i = list(range(len(cams)))
    i[a], i[b] = b, a
    return _with(cams, cams.K[i], cams.dist[i], cams.R[i], cams.t[i])


def rotated(cams, v, axis, degrees=10.0):
    """Camera ``v`` turned about its centre by ``degrees`` about ``axis`` (camera frame)."""
    a = torch.tensor(axis, dtype=cams.dtype)
    Rd = rodrigues(a / a.norm() * math.radians(degrees))
    R, t = cams.R.clone(), cams.t.clone()
    R[v], t[v] = Rd @ R[v], Rd @ t[v]
    return _with(cams, R=R, t=t)


def moved(cams, v, offset):
    """Camera ``v``'s centre moved by ``offset`` (world, metres), its orientation kept."""
    C = cams.centres.clone()
    C[v] += torch.tensor(offset, dtype=cams.dtype)
    t = cams.t.clone()
    t[v] = -(cams.R[v] @ C[v])
    return _with(cams, t=t)


# ----------------------------------------------------------------- the check
def test_true_calibration_agrees(scene):
    r = check(scene)
    assert r.judged and r.ok, r.message
    assert r.suspects == () and r.swapped is None
    assert all(s is not None and s >= THRESHOLD for s in r.scores.values()), r.scores
    assert r.message.startswith("calibration check: the 4 cameras agree")
    assert set(r.to_dict()) >= {"ok", "suspects", "scores", "precision", "recall", "message"}


@pytest.mark.parametrize("pair", [(0, 1), (0, 2), (1, 3)], ids=["neighbours", "diagonal-13", "diagonal-24"])
def test_swapped_calibrations_are_named(scene, pair):
    cams = scene["cams"]
    r = check(scene, swapped(cams, *pair))
    want = {cams.names[i] for i in pair}
    assert not r.ok and r.judged
    assert set(r.suspects) == want and set(r.swapped or ()) == want, r.message
    assert "look swapped" in r.message


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (1, 1, 1)], ids=["tilt", "pan", "oblique"])
@pytest.mark.parametrize("v", range(4))
def test_rotated_camera_is_named(scene, v, axis):
    cams = scene["cams"]
    r = check(scene, rotated(cams, v, axis))
    assert not r.ok and r.suspects == (cams.names[v],) and r.swapped is None, r.message
    assert r.message.startswith(f"calibration check: camera '{cams.names[v]}' disagrees with the others (")
    # the rig does not agree with it, the others do without it (its own score against their hull can pass:
    # a hull carved by three cameras, two of them facing each other, may be fat enough to cover it)
    others = [s for n, s in r.scores.items() if n != cams.names[v]]
    assert r.rig_score < THRESHOLD <= min(others), (r.rig_score, r.scores)


@pytest.mark.parametrize("offset", [(0.5, 0, 0), (0, 0.5, 0)], ids=["x", "y"])
@pytest.mark.parametrize("v", range(4))
def test_moved_camera_is_named(scene, v, offset):
    cams = scene["cams"]
    r = check(scene, moved(cams, v, offset))
    assert not r.ok and r.suspects == (cams.names[v],) and r.swapped is None, r.message


def test_another_rigs_calibration_disagrees_as_a_whole(home, sequence_b):
    """The wrong calibration file (the other scene's, same camera names and image size): no camera to blame."""
    for images, calib in ((home, sequence_b), (sequence_b, home)):
        r = check(images, calib["cams"])
        assert r.judged and not r.ok and r.suspects == () and r.swapped is None, r.message
        assert "disagree with each other" in r.message and r.rig_score < THRESHOLD


def test_three_cameras_detect_but_cannot_name(home):
    """At the start of ``home`` the wardrobe hides the subject from cam4: three cameras judge."""
    first = {"cams": home["cams"], "obstacles": home["obstacles"]}
    capture, cams, sils = _silhouettes(home["root"], [0, 4])
    first.update(sils=sils, frames=[0, 4])
    r = check(first)
    assert r.ok and r.judged and r.scores["cam4"] is None, r.message
    assert "the 3 cameras agree" in r.message and "not judged: 'cam4'" in r.message
    bad = check(first, rotated(cams, 1, (1, 0, 0)))
    assert not bad.ok and bad.suspects == () and "cannot tell which" in bad.message, bad.message


def test_not_judged(home):
    cams, sils = home["cams"], home["sils"]
    two = check_calibration(cams.select([0, 1]), [s[:2] for s in sils])
    assert not two.judged and two.ok and "needs 3" in two.message
    empty = check_calibration(cams, [torch.zeros_like(s) for s in sils])
    assert not empty.judged and empty.ok and all(v is None for v in empty.scores.values())
    full = check_calibration(cams, [torch.ones_like(s) for s in sils])  # background subtraction failed everywhere
    assert not full.judged
    mm = check_calibration(_with(cams, t=cams.t * 1000.0), sils)  # translations in millimetres read as metres
    assert not mm.judged and not mm.ok and "in metres?" in mm.message


def test_bad_arguments(home):
    cams, sils = home["cams"], home["sils"]
    with pytest.raises(ValueError, match="scaled"):
        check_calibration(cams.scaled(0.5), sils)
    with pytest.raises(ValueError, match=r"\(V, 1, H, W\)"):
        check_calibration(cams, [sils[0][:, 0]])
    with pytest.raises(ValueError, match="threshold"):
        check_calibration(cams, sils, threshold=1.0)


def test_frame_indices():
    assert frame_indices(45, 30.0) == [0, 9, 18, 27]
    assert frame_indices(1, 30.0) == [0]
    assert frame_indices(100, 30.0, start=98) == [98, 99]
    assert frame_indices(10, 30.0, start=10) == []


def test_check_capture_logs_and_never_raises(home, caplog):
    capture = load_capture(home["root"])
    model = ObservationModel(scale=0.5, background=capture.background())
    with caplog.at_level(logging.INFO):
        r = check_capture(capture, model)
    assert r.ok and r.judged and r.frames == (0, 9, 18, 27)
    assert r.seconds > 0  # its cost is measured, not asserted: a loaded machine makes any bound flaky
    assert any(rec.message == r.message for rec in caplog.records)
    broken = check_capture(capture, lambda *a: 1 / 0)
    assert not broken.judged and broken.ok and broken.message.startswith("calibration check: skipped (ZeroDivisionError")


# ----------------------------------------------------------------- mocap-track records it
def _swapped_copy(root: Path, out: Path, a: str, b: str) -> Path:
    """A capture folder that is ``root`` with the calibrations of cameras ``a`` and ``b`` exchanged (the rest linked)."""
    import dataclasses

    from mocap_torch.capture.calibration import read_calibration, write_calibration

    out.mkdir()
    for p in root.iterdir():
        if p.name != "calibration.toml":
            (out / p.name).symlink_to(p.resolve())
    cals = {c.name: c for c in read_calibration(root / "calibration.toml")}
    swap = {a: b, b: a}
    write_calibration(out / "calibration.toml", [dataclasses.replace(cals[swap.get(n, n)], name=n) for n in cals])
    return out


def _cfg(*overrides):
    from hydra import compose, initialize_config_dir

    from mocap_torch.config import register
    from mocap_torch.paths import config_dir

    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="track", overrides=["body.shape=none", "filter.refine=none", *overrides])  # the shape fit and the refinement have tests of their own (test_shape, test_refine, test_motions)


def test_mocap_track_records_the_check_in_run_json(home, tmp_path, caplog):
    from mocap_torch.track import run

    short = ("capture.frames=1", "output.progress=false", "output.overlay_every=0", "output.plots=false")
    out = tmp_path / "good"
    run(_cfg(f"capture.path={home['root']}", *short), out)
    info = json.loads((out / "run.json").read_text())["calibration_check"]
    assert info["ok"] and info["judged"] and info["suspects"] == [] and set(info["scores"]) == {"cam1", "cam2", "cam3", "cam4"}
    assert info["message"].startswith("calibration check: the 4 cameras agree")

    bad = _swapped_copy(Path(home["root"]), tmp_path / "swapped", "cam1", "cam3")
    out = tmp_path / "bad"
    with caplog.at_level(logging.WARNING):
        run(_cfg(f"capture.path={bad}", *short), out)  # a warning, never a failure
    info = json.loads((out / "run.json").read_text())["calibration_check"]
    assert not info["ok"] and sorted(info["swapped"]) == ["cam1", "cam3"]
    assert any(r.levelno == logging.WARNING and r.message.startswith("calibration check: cameras 'cam1', 'cam3'") for r in caplog.records)
    assert (out / "trajectory.trc").is_file()

    out = tmp_path / "off"
    run(_cfg(f"capture.path={home['root']}", "check.calibration=false", *short), out)
    assert json.loads((out / "run.json").read_text())["calibration_check"] is None


# ----------------------------------------------------------------- poor silhouettes (issue #15, item 5)
def _fragmented(sils, cams=None, seed=0, keep=0.5, k=6):
    """The silhouettes of cameras ``cams`` (all: None) cut into pieces: 6 px tiles kept at random, specks added."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for s in sils:
        s = s.clone()
        V, _, H, W = s.shape
        idx = list(range(V)) if cams is None else list(cams)
        tiles = (torch.rand(len(idx), 1, H // k + 1, W // k + 1, generator=g) < keep).float()
        specks = (torch.rand(len(idx), 1, H // k + 1, W // k + 1, generator=g) < 0.02).float()
        up = lambda x: torch.nn.functional.interpolate(x, scale_factor=k, mode="nearest")[..., :H, :W]  # noqa: E731
        s[idx] = ((s[idx] * up(tiles) + up(specks)) > 0).float()
        out.append(s)
    return out


@pytest.mark.parametrize("v", range(4))
def test_poor_silhouettes_of_one_camera_name_no_camera(home, v):
    """The issue's case: a good camera whose silhouettes are poor disagreed as a wrong one does (named at 0.47-0.56
    before); now the check says that its silhouettes look poor and names none."""
    name = home["cams"].names[v]
    r = check(dict(home, sils=_fragmented(home["sils"], [v], seed=v)))
    assert r.suspects == () and r.swapped is None and not r.judged and r.ok, r.message
    assert r.poor == (name,) and r.coherence[name] < 0.5
    assert r.message.startswith(f"calibration check: not judged: the silhouettes look poor ('{name}' is in pieces"), r.message
    assert "disagrees" not in r.message and "background plate" in r.message
    d = r.to_dict()
    assert d["poor_silhouettes"] == [name] and d["suspects"] == []


def test_poor_silhouettes_everywhere_are_not_a_wrong_world_frame(scene):
    r = check(dict(scene, sils=_fragmented(scene["sils"])))
    assert r.suspects == () and not r.judged and len(r.poor) == 4, r.message
    assert "the silhouettes look poor" in r.message and "units" not in r.message


def test_huge_silhouettes_are_poor(home):
    sils = [s.clone() for s in home["sils"]]
    for s in sils:
        s[1:] = 1.0  # three cameras' background subtraction failed
    r = check(dict(home, sils=sils))
    assert not r.judged and r.suspects == () and set(r.poor) == set(home["cams"].names[1:]), r.message
    assert "covers most of the image" in r.message and "saw the subject" not in r.message


def test_ghost_in_the_estimated_plate_is_said(home):
    """A plate estimated from a few frames holds the subject: its ghost comes out as a second blob."""
    from mocap_torch.observe import estimate_background

    capture = load_capture(home["root"])
    ghost = estimate_background(torch.stack([capture.frame(i) for i in range(8)]), samples=8)
    model = ObservationModel(scale=0.5, background=ghost)
    sils = [model(capture.frame(i)).silhouette for i in home["frames"]]
    r = check(dict(home, sils=sils))
    assert r.suspects == () and r.poor, r.message
    assert "the silhouettes look poor" in r.message


def test_good_silhouettes_are_not_poor(scene):
    r = check(scene)
    assert r.poor == () and all(c is not None and c > 0.85 for c in r.coherence.values()), r.coherence
