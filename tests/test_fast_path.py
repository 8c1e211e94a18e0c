"""The fast path must not cost accuracy: each speed-up against the slower reference it replaces.

- the torch.compile'd likelihood against the eager one (scores, then whole runs);
- the cropped distance transform against the uncropped one (exact);
- libspng PNG decoding against Pillow (exact), broken files still refused.
"""

import json

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from mocap_torch.body import load_body
from mocap_torch.capture import load_capture
from mocap_torch.capture.png import _read_image
from mocap_torch.config import register
from mocap_torch.errors import CaptureError
from mocap_torch.observe import ObservationModel
from mocap_torch.observe.distance import squared_distance_truncated
from mocap_torch.paths import config_dir
from mocap_torch.render.occluders import obstacle_depth
from mocap_torch.scores import FrameMaps, Likelihood
from mocap_torch.synth import cached_scene
from mocap_torch.track import run

FRAMES = 45


@pytest.fixture(scope="module")
def scene():
    return cached_scene(preset="home", frames=FRAMES, seed=0)


@pytest.fixture(scope="module")
def frame_maps(scene):
    cap = load_capture(scene)
    obs = ObservationModel(scale=0.5, background=cap.background())(cap.frame(20))
    cams = cap.cameras().scaled(obs.scale)
    occ = obstacle_depth(cams, cap.scene.obstacles, obs.size[1], obs.size[0])
    truth = cap.ground_truth
    return FrameMaps.from_observations(obs, cams, occluder_depth=occ), cap, truth


def test_compiled_scores_equal_eager(frame_maps):
    maps, cap, _ = frame_maps
    body = load_body("paper8", height=cap.scene.subject_height)
    eager = Likelihood(body, scores="PC", compile=False)
    fast = Likelihood(body, scores="PC", compile=True)
    g = torch.Generator().manual_seed(0)
    for n in (50, 333):  # two particle counts: one dynamic graph serves both
        q = body.zero_pose(n)
        q[:, :2] = torch.tensor([1.0, 1.0]) + 2.0 * torch.rand(n, 2, generator=g)
        q = body.clamp(q + 0.3 * torch.randn(n, body.D, generator=g))
        for parts in (None, body.factors[1].cumulative_parts):
            a = eager.scores(q, maps, parts=parts)
            b = fast.scores(q, maps, parts=parts)
            for k in a:
                assert a[k].shape == b[k].shape == (n, len(maps.cameras))
                torch.testing.assert_close(b[k], a[k], rtol=1e-4, atol=1e-4)
            torch.testing.assert_close(fast(q, maps, parts=parts), eager(q, maps, parts=parts), rtol=1e-4, atol=1e-3)
    assert fast._compiled, "the compiled likelihood fell back to eager"
    # scored in blocks (333 particles in blocks of 100): the same scores
    blocks = Likelihood(body, scores="PC", compile=False, chunk=100)
    for k, v in eager.scores(q, maps).items():
        torch.testing.assert_close(blocks.scores(q, maps)[k], v)


@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(1, 70),
    w=st.integers(1, 90),
    radius=st.integers(0, 25),
    seed=st.integers(0, 2**16),
    density=st.floats(0.0, 0.3),
)
def test_cropped_distance_is_exact(h, w, radius, seed, density):
    g = torch.Generator().manual_seed(seed)
    e = torch.zeros(3, 1, h, w, dtype=torch.bool)
    # edges in a random box per image (the crop's case) and sometimes nowhere
    for i in range(3):
        y0, x0 = int(torch.randint(0, h, (1,), generator=g)), int(torch.randint(0, w, (1,), generator=g))
        y1, x1 = y0 + int(torch.randint(1, h + 1, (1,), generator=g)), x0 + int(torch.randint(1, w + 1, (1,), generator=g))
        box = e[i, 0, y0:y1, x0:x1]
        box |= torch.rand(box.shape, generator=g) < density
    full = squared_distance_truncated(e, radius, crop=False)
    crop = squared_distance_truncated(e, radius, crop=True)
    near = full <= radius * radius
    assert torch.equal(crop[near], full[near])
    assert bool((crop[~near] > radius * radius).all())


def test_png_decoding_matches_pillow(scene, tmp_path):
    cap = load_capture(scene)
    for v in range(len(cap.camera_names)):
        path = cap.image_path(v, 3)
        ours = _read_image(path, cap.image_size, "image")
        with Image.open(path) as im:
            ref = np.asarray(im.convert("RGB"))
        assert ours.dtype == np.uint8 and np.array_equal(ours, ref)
    # one flipped byte inside the image data: Pillow refuses it, and so must the fast decoder
    data = bytearray(cap.image_path(0, 3).read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "000000.png"
    bad.write_bytes(bytes(data))
    with pytest.raises(CaptureError, match="000000.png"):
        _read_image(bad, cap.image_size, "image")


def _track(scene, out, *overrides):
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="track", overrides=[f"capture.path={scene}", "output.progress=false", "output.overlay_every=0", "output.plots=false", "body.shape=none", "filter.refine=none", *overrides])
    run(cfg, out)
    return json.loads((out / "metrics.json").read_text())["joints_cm"]


def test_fast_path_tracks_as_well_as_the_reference(scene, tmp_path):
    """Defaults (compiled likelihood, cropped distance) against eager scores on the exact scipy distance transform."""
    fast = _track(scene, tmp_path / "fast")
    ref = _track(scene, tmp_path / "reference", "likelihood.compile=false", "observe.distance_method=scipy")
    for joint in ("Pelvis", "LKnee", "LAnkle"):
        a, b = fast[joint]["mean"], ref[joint]["mean"]
        print(f"{joint}: fast {a:.2f} cm, reference {b:.2f} cm")
        assert abs(a - b) <= 0.05 * b, (joint, a, b)
