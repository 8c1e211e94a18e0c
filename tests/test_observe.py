"""Tests of mocap_torch.observe: silhouettes, edges, distance maps."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.ndimage import distance_transform_edt

from mocap_torch.cameras import Cameras
from mocap_torch.capture import load_capture
from mocap_torch.observe import (
    DISTANCE_METHODS,
    BackgroundSubtraction,
    CleanMask,
    DistanceMap,
    EdgeMap,
    ObservationModel,
    Observations,
    clean_mask,
    dilate,
    distance_map,
    edge_map,
    erode,
    estimate_background,
    mask_boundary,
    observe,
    processing_size,
    resize_images,
    resize_masks,
    subtract_background,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SEQ_B = DATA / "sequenceB_1"


def scene(V=2, H=48, W=64, seed=0, colour=False):
    """A noisy plate, and images with a bright square on it: (images, plate, true mask)."""
    g = torch.Generator().manual_seed(seed)
    C = 3 if colour else 1
    plate = (0.35 + 0.1 * torch.rand(V, C, H, W, generator=g)).clamp(0, 1)
    truth = torch.zeros(V, 1, H, W, dtype=torch.bool)
    truth[..., H // 4 : 3 * H // 4, W // 3 : 2 * W // 3] = True
    images = torch.where(truth, torch.full_like(plate, 0.9), plate) + 0.02 * torch.randn(V, C, H, W, generator=g)
    return images.clamp(0, 1), plate, truth


def iou(a, b):
    a, b = a.bool(), b.bool()
    return (a & b).sum().item() / max((a | b).sum().item(), 1)


def random_edges(V, H, W, p, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(V, 1, H, W, generator=g) < p


def scipy_reference(e, T):
    out = np.full(e.shape, T, dtype=np.float64)
    for i, x in enumerate(e.numpy()):
        if x.any():
            out[i, 0] = np.minimum(distance_transform_edt(~x[0]), T)
    return torch.from_numpy(out).float()


# ----------------------------------------------------------------------------- shapes, modules
def test_observe_shapes_and_dtypes():
    images, plate, truth = scene(V=3, H=48, W=64)
    before = images.clone(), plate.clone()
    obs = ObservationModel(scale=0.5, background=plate)(images)
    assert torch.equal(images, before[0]) and torch.equal(plate, before[1])  # inputs untouched
    assert isinstance(obs, Observations)
    assert obs.size == (32, 24) and obs.scale == 0.5 and len(obs) == 3
    for x in (obs.silhouette, obs.edges, obs.distance):
        assert x.shape == (3, 1, 24, 32) and x.dtype == torch.float32
    assert set(obs.silhouette.unique().tolist()) <= {0.0, 1.0} and set(obs.edges.unique().tolist()) <= {0.0, 1.0}
    assert obs.silhouette_area.shape == (3,)
    assert torch.equal(obs.silhouette_area, obs.silhouette.sum((1, 2, 3)))
    assert 0 <= obs.distance.min() and obs.distance.max() <= 30.0
    with pytest.raises(Exception):
        obs.scale = 1.0  # frozen
    moved = obs.to("cpu")
    assert torch.equal(moved.distance, obs.distance) and moved.size == obs.size


def test_size_instead_of_scale():
    images, plate, _ = scene(H=48, W=64)
    obs = ObservationModel(size=(48, 36), background=plate)(images)
    assert obs.size == (48, 36) and obs.scale == pytest.approx(0.75)
    assert obs.distance.shape == (2, 1, 36, 48)


@pytest.mark.parametrize("edge_method", ["sobel", "canny"])
@pytest.mark.parametrize("edges", ["image", "silhouette", "near_silhouette"])
@pytest.mark.parametrize("distance_method", ["fast", "coarse", "scipy"])
def test_function_equals_module(edge_method, edges, distance_method):
    images, plate, truth = scene(H=48, W=64, colour=True)
    kw = dict(threshold=0.15, morph_kernel=3, edge_method=edge_method, edges=edges,
              distance_method=distance_method, max_distance=12.0)
    model = ObservationModel(scale=0.5, background=plate, **kw)
    a, b = model(images), observe(images, background=plate, scale=0.5, **kw)
    for name in ("silhouette", "edges", "distance", "silhouette_area"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    a, b = model(images, truth), observe(images, truth, scale=0.5, **kw)
    assert torch.equal(a.distance, b.distance) and torch.equal(a.silhouette, b.silhouette)


def test_stage_modules_equal_functions():
    images, plate, truth = scene()
    m = truth.float()
    assert torch.equal(BackgroundSubtraction(0.2, "shadow")(images, plate), subtract_background(images, plate, 0.2, "shadow"))
    assert torch.equal(CleanMask(5)(m), clean_mask(m, 5))
    assert torch.equal(EdgeMap("sobel", "near_silhouette", 0.04, 3)(images, m), edge_map(images, m, "sobel", "near_silhouette", 0.04, 3))
    e = edge_map(images)
    assert torch.equal(DistanceMap("fast", 7.5)(e), distance_map(e, "fast", 7.5))


BAD = [
    (lambda: subtract_background(torch.rand(2, 1, 8, 8), torch.rand(2, 1, 8, 9)), "background"),
    (lambda: subtract_background(torch.rand(2, 2, 8, 8), torch.rand(2, 2, 8, 8)), "images"),
    (lambda: clean_mask(torch.rand(2, 3, 8, 8)), "mask"),
    (lambda: clean_mask(torch.rand(8, 8)), "mask"),
    (lambda: edge_map(torch.rand(1, 8, 8)), "images"),
    (lambda: edge_map(torch.rand(2, 1, 8, 8), torch.rand(3, 1, 8, 8), edges="near_silhouette"), "silhouette"),
    (lambda: edge_map(torch.rand(2, 1, 8, 8), None, edges="silhouette"), "silhouette"),
    (lambda: distance_map(torch.rand(2, 2, 8, 8)), "edges"),
    (lambda: distance_map(torch.zeros(2, 1, 8, 8), "nope"), "distance method"),
    (lambda: distance_map(torch.zeros(2, 1, 8, 8), "fast", float("inf")), "max_distance"),
    (lambda: estimate_background(torch.rand(3, 2, 2, 8, 8)), "frames"),
    (lambda: observe(torch.rand(2, 1, 8, 8)), "masks or a background"),
    (lambda: observe(torch.rand(2, 1, 8, 8), torch.rand(3, 1, 8, 8)), "masks"),
    (lambda: observe(torch.rand(2, 1, 8, 8), background=torch.rand(2, 1, 6, 6)), "background"),
    (lambda: ObservationModel(edge_method="laplace"), "edge_method"),
    (lambda: ObservationModel(edges="all"), "edges"),
    (lambda: ObservationModel(morph_kernel=4), "morph_kernel"),
    (lambda: ObservationModel(scale=0.5, background=torch.rand(2, 8, 8)), "background"),
    (lambda: processing_size(640, 480, scale=0.33), "scale"),
    (lambda: processing_size(640, 480, size=(320, 200)), "aspect"),
    (lambda: Observations(torch.zeros(2, 1, 4, 4), torch.zeros(2, 1, 4, 4), torch.zeros(2, 1, 4, 5), 1.0, (4, 4), torch.zeros(2)), "distance"),
]


@pytest.mark.parametrize("fn,word", BAD)
def test_bad_inputs_raise_with_got(fn, word):
    with pytest.raises(ValueError, match="got") as err:
        fn()
    assert word in str(err.value)


# ----------------------------------------------------------------------------- distance maps
@pytest.mark.parametrize("H,W,p,T", [(48, 64, 0.003, 30.0), (61, 47, 0.02, 10.0), (40, 50, 0.001, 7.5), (5, 200, 0.01, 30.0)])
def test_fast_distance_is_exact_below_truncation(H, W, p, T):
    e = random_edges(3, H, W, p, seed=H)
    e[0, 0, H // 2, W // 2] = True  # never empty
    ref = scipy_reference(e, T)
    assert torch.allclose(distance_map(e, "fast", T), ref, atol=1e-4)
    assert torch.allclose(distance_map(e, "scipy", T), ref, atol=1e-4)


@pytest.mark.parametrize("seed", range(3))
def test_coarse_distance_error_is_bounded(seed):
    e = random_edges(2, 97, 130, 0.004, seed)
    T = 30.0
    ref = scipy_reference(e, T)
    err = (distance_map(e, "coarse", T) - ref).abs()
    below = ref < T - 2
    assert err[below].max() <= 1.75 and err[below].mean() <= 0.6


def test_kornia_and_opencv_distance_match_scipy():
    e = random_edges(2, 30, 40, 0.01, 7)
    ref = scipy_reference(e, 9.0)
    assert torch.allclose(distance_map(e, "kornia", 9.0), ref, atol=1e-3)
    pytest.importorskip("cv2")
    assert torch.allclose(distance_map(e, "opencv", 9.0), ref, atol=1e-3)


@pytest.mark.parametrize("method", DISTANCE_METHODS)
def test_empty_edges_give_constant_truncation(method):
    if method == "opencv":
        pytest.importorskip("cv2")
    e = torch.zeros(2, 1, 20, 30)
    e[1, 0, 3, 4] = 1  # one image with an edge, one without
    d = distance_map(e, method, 12.5)
    assert torch.isfinite(d).all()
    assert torch.equal(d[0], torch.full_like(d[0], 12.5))
    assert d[1, 0, 3, 4] == 0 and d[1].max() == 12.5


def test_fast_distance_large_truncation_uses_int32():
    e = torch.zeros(1, 1, 10, 400, dtype=torch.bool)
    e[0, 0, 0, 0] = True
    d = distance_map(e, "fast", 250.0)
    ref = scipy_reference(e, 250.0)
    assert torch.allclose(d, ref, atol=1e-3)


# ----------------------------------------------------------------------------- silhouettes
@pytest.mark.parametrize("colour", [False, True])
@pytest.mark.parametrize("method", ["difference", "shadow"])
def test_background_subtraction_recovers_square(colour, method):
    images, plate, truth = scene(V=2, H=60, W=80, colour=colour)
    fg = subtract_background(images, plate, threshold=0.2, method=method)
    assert fg.shape == (2, 1, 60, 80) and fg.dtype == torch.float32
    sil = clean_mask(fg, 3)
    for v in range(2):
        assert iou(sil[v], truth[v]) > 0.9


def test_shadow_variant_drops_shadows_keeps_subject():
    images, plate, truth = scene(V=1, H=60, W=80, colour=True)
    shadow = torch.zeros_like(truth)
    shadow[..., 45:58, 5:25] = True
    images = torch.where(shadow, plate * 0.7, images)  # the plate darkened, same chromaticity
    plain = subtract_background(images, plate, 0.1, "difference").bool()
    tolerant = subtract_background(images, plate, 0.1, "shadow").bool()
    assert plain[shadow].float().mean() > 0.9
    assert tolerant[shadow].float().mean() < 0.05
    assert iou(clean_mask(tolerant), truth) > 0.9


def test_clean_mask_removes_specks_and_fills_holes():
    m = torch.zeros(1, 1, 40, 40)
    m[..., 10:30, 10:30] = 1
    m[..., 20, 20] = 0  # a pinhole
    m[..., 3, 3] = 1  # a speck
    out = clean_mask(m, 3)
    assert out[0, 0, 20, 20] == 1 and out[0, 0, 3, 3] == 0
    assert out[..., 10:30, 10:30].all() and out.sum() == 400


@pytest.mark.parametrize("k", [3, 5, 9, 17])
def test_morphology_matches_max_pool(k):
    g = torch.Generator().manual_seed(k)
    m = torch.rand(2, 1, 33, 41, generator=g) < 0.3
    ref_d = F.max_pool2d(m.float(), k, 1, k // 2) > 0.5
    ref_e = -F.max_pool2d(-m.float(), k, 1, k // 2) > 0.5  # implicit padding is neutral
    assert torch.equal(dilate(m, k), ref_d)
    assert torch.equal(erode(m, k), ref_e)
    er = lambda x: -F.max_pool2d(-x, k, 1, k // 2)  # noqa: E731
    di = lambda x: F.max_pool2d(x, k, 1, k // 2)  # noqa: E731
    assert torch.equal(clean_mask(m, k), er(di(di(er(m.float())))))


def test_mask_boundary_is_one_pixel_inner_outline():
    m = torch.zeros(1, 1, 12, 12, dtype=torch.bool)
    m[..., 3:9, 2:10] = True
    b = mask_boundary(m)
    assert b.sum() == 2 * 6 + 2 * 8 - 4 and not (b & ~m).any()
    full = torch.ones(1, 1, 5, 5)
    assert mask_boundary(full).sum() == 0  # the image border is not a boundary


def test_edge_modes():
    images, plate, truth = scene(H=60, W=80)
    m = truth.float()
    img_e = edge_map(images, m, edges="image", threshold=0.1).bool()
    sil_e = edge_map(images, m, edges="silhouette").bool()
    near = edge_map(images, m, edges="near_silhouette", threshold=0.1, band=2).bool()
    assert torch.equal(sil_e, mask_boundary(truth))
    assert not (near & ~(img_e | sil_e)).any() and (sil_e & ~near).sum() == 0
    assert iou(dilate(img_e, 3), dilate(sil_e, 3)) > 0.5  # the square's edges are found
    canny = edge_map(images, m, method="canny", threshold=0.05).bool()
    assert iou(dilate(canny, 3), dilate(sil_e, 3)) > 0.5


def test_estimate_background_median():
    V, H, W = 2, 20, 30
    plate = torch.rand(V, 1, H, W)
    frames = plate.expand(12, V, 1, H, W).clone()
    for f in range(12):
        frames[f, :, :, 5:10, 2 * f : 2 * f + 5] = 1.0  # a subject walking across
    assert torch.equal(estimate_background(frames, samples=12), plate)
    assert torch.equal(estimate_background(list(frames), samples=12), plate)
    assert torch.equal(estimate_background(iter(frames), samples=5), plate)
    out = estimate_background(frames, samples=6)
    assert out.shape == (V, 1, H, W)
    from collections import namedtuple

    Batch = namedtuple("Batch", "index images masks")  # as Capture.frames() yields
    assert torch.equal(estimate_background(Batch(i, f, None) for i, f in enumerate(frames)), plate)
    u8 = (frames * 255).round().to(torch.uint8)
    assert torch.allclose(estimate_background(u8, samples=12), (plate * 255).round() / 255)


# ----------------------------------------------------------------------------- resizing convention
@pytest.mark.parametrize("scale", [0.5, 0.25, 0.75, 1.5])
def test_resize_follows_camera_scaled_convention(scale):
    """A horizontal ramp I = u resized: processing pixel j holds the u that Cameras.scaled maps to j."""
    H, W = 32, 64
    u = torch.arange(W, dtype=torch.float32).expand(1, 1, H, W) / W  # in [0, 1)
    (w, h), s = processing_size(W, H, scale)
    out = resize_images(u, (w, h)) * W
    cams = Cameras.create([[[100.0, 0, 31.5], [0, 100.0, 15.5], [0, 0, 1]]], [[0, 0, 0, 0]], [[0, 0, 0]], [[0, 0, 1]], [[W, H]])
    K2 = cams.scaled(s).K[0]
    j = torch.arange(w, dtype=torch.float32)
    expect = (j - K2[0, 2]) / K2[0, 0] * 100.0 + 31.5  # the input u of processing pixel j
    inner = slice(int(2 / s) + 1, w - int(2 / s) - 1)
    # exact for area and plain bilinear; antialiased bilinear (shrinking by a non-integer factor) within 0.02 px
    assert torch.allclose(out[0, 0, h // 2, inner], expect[inner], atol=1e-3 if scale in (0.5, 0.25, 1.5) else 0.02)


def test_resize_masks_thresholds_area():
    m = torch.zeros(1, 1, 8, 8, dtype=torch.uint8)
    m[..., :4, :4] = 255
    m[..., 0, 7] = 255  # one pixel in a 2x2 block: a quarter, dropped
    r = resize_masks(m, (4, 4))
    assert r.dtype == torch.bool and r[..., :2, :2].all() and r.sum() == 4


# ----------------------------------------------------------------------------- real data
@functools.lru_cache(maxsize=1)
def _load_sequence_b(i=0):
    cap = load_capture(SEQ_B)
    return cap.frame(i, mode="grey"), cap.mask(i)


@pytest.mark.skipif(not SEQ_B.is_dir(), reason="shared data folder absent")
@pytest.mark.parametrize("clean_masks", [False, True])
def test_sequence_b_masks_as_silhouettes(clean_masks):
    images, masks = _load_sequence_b(0)
    V = images.shape[0]
    obs = ObservationModel(scale=0.5, clean_masks=clean_masks)(images, masks)
    assert obs.silhouette.shape == (V, 1, 240, 320) and obs.distance.shape == (V, 1, 240, 320)
    assert torch.isfinite(obs.distance).all()
    from scipy.ndimage import find_objects, label

    h, w = 240, 320
    for v in range(V):
        # the subject: the mask's largest connected blob, at processing resolution
        lab, n = label(obs.silhouette[v, 0].numpy() > 0.5 if clean_masks else resize_masks(masks, obs.size)[v, 0].numpy())
        biggest = np.bincount(lab.ravel())[1:].argmax() + 1
        ys, xs = find_objects((lab == biggest).astype(int))[0]
        y0, y1, x0, x1 = ys.start, ys.stop, xs.start, xs.stop
        bw, bh = x1 - x0, y1 - y0

        def clipped(dy, dx):  # the part of the box whose shifted copy stays inside the image
            return max(y0, -dy), min(y1, h - dy), max(x0, -dx), min(x1, w - dx)

        # beside it: the box shifted sideways by its width (or, for a subject as wide as half the
        # image, up or down by its height), whichever keeps most of it inside the image
        shifts = [(0, bw), (0, -bw), (bh, 0), (-bh, 0)]
        area = lambda c: max(c[1] - c[0], 0) * max(c[3] - c[2], 0)  # noqa: E731
        dy, dx = max(shifts, key=lambda d: area(clipped(*d)))
        b0, b1, a0, a1 = clipped(dy, dx)
        assert area((b0, b1, a0, a1)) >= bw * bh // 3, (v, y0, y1, x0, x1)
        inside = lambda t: t[v, 0, b0:b1, a0:a1].mean()  # noqa: E731
        beside = lambda t: t[v, 0, b0 + dy : b1 + dy, a0 + dx : a1 + dx].mean()  # noqa: E731
        assert inside(obs.silhouette) > beside(obs.silhouette) + 0.2, v
        assert inside(obs.distance) < beside(obs.distance), v


# ----------------------------------------------------------------------------- CUDA
@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    images, plate, truth = scene(V=4, H=96, W=128, colour=True)
    for kw in (dict(distance_method="fast"), dict(distance_method="coarse"), dict(distance_method="scipy", edge_method="canny")):
        model = ObservationModel(scale=0.5, background=plate, **kw)
        a = model(images)
        b = model.to("cuda")(images.cuda())
        assert b.distance.device.type == "cuda"
        assert torch.equal(a.silhouette, b.silhouette.cpu())
        if kw.get("edge_method") != "canny":
            assert torch.equal(a.edges, b.edges.cpu())
            assert torch.allclose(a.distance, b.distance.cpu(), atol=1e-4)
        model.to("cpu")


@pytest.mark.parametrize("band", [0, 3, 6])
def test_near_silhouette_edges_on_the_box_are_the_whole_images(band):
    """Sobel edges near the silhouette are computed on the box around it: the same edges as on the whole
    images, with silhouettes at different places in each camera, one cut by the image border."""
    from mocap_torch.observe.edges import _edges, _sobel_edges, to_grey
    from mocap_torch.observe.morphology import _morph, box_around, mask_boundary

    g = torch.Generator().manual_seed(band)
    images = torch.rand(3, 3, 60, 80, generator=g)
    images[:, :, 20:40] += 0.5 * torch.linspace(0, 1, 80)  # some structure besides the noise
    sil = torch.zeros(3, 1, 60, 80, dtype=torch.bool)
    sil[0, 0, 10:30, 5:20] = True  # near the left border
    sil[1, 0, 40:60, 50:70] = True  # cut by the bottom border
    sil[2, 0, 25:35, 60:80] = True  # cut by the right border
    assert box_around(sil[:, 0], band + 2, 0.6) is not None  # the box path is taken
    want = (_sobel_edges(to_grey(images), 0.05) & _morph(sil, 2 * band + 1, True)) | mask_boundary(sil)
    assert torch.equal(_edges(images, sil.float(), "sobel", "near_silhouette", 0.05, band), want)
    assert box_around(torch.zeros_like(sil[:, 0]), 2, 0.6) is None and box_around(torch.ones_like(sil[:, 0]), 2, 0.6) is None
