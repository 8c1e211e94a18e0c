"""The one P and C kernel against a naive loop over particles, cameras, parts and lattice points."""

import json
import math

import pytest
import torch

from _synthetic import maps_for, other_body, room_cameras
from mocap_torch.body import load_body
from mocap_torch.capture import Obstacle
from mocap_torch.render.occluders import obstacle_depth
from mocap_torch.scores import FrameMaps, Likelihood, chamfer_score, isa, lattice_overlap, native, pixel_score
from mocap_torch.refine import smooth_silhouette


def _lattice(ax, ay, bx, by, r0, r1, n_along, across):
    """The documented lattice of one capsule, in plain Python: [(x, y, area, frac)] per point."""
    ex, ey = bx - ax, by - ay
    length = max(math.hypot(ex, ey), 1e-6)
    ux, uy = ex / length, ey / length
    total = r0 + length + r1
    out = []
    for i in range(n_along):
        ell = (i + 0.5) / n_along * total - r0
        frac = min(max(ell / length, 0.0), 1.0)
        if ell < 0:
            w = math.sqrt(max(r0 * r0 - ell * ell, 0.0))
        elif ell > length:
            w = math.sqrt(max(r1 * r1 - (ell - length) ** 2, 0.0))
        else:
            w = r0 + frac * (r1 - r0)
        for c in across:
            off = c * w
            out.append((ax + ell * ux - off * uy, ay + ell * uy + off * ux, total / n_along * 2.0 / len(across) * w, frac))
    return out


def _inside(x, y, cap, margin):
    ax, ay, bx, by, r0, r1 = cap
    ex, ey = bx - ax, by - ay
    t = min(max(((x - ax) * ex + (y - ay) * ey) / max(ex * ex + ey * ey, 1e-9), 0.0), 1.0)
    r = r0 + t * (r1 - r0) - margin
    return r > 0 and (x - ax - t * ex) ** 2 + (y - ay - t * ey) ** 2 < r * r


def _read(img, x, y, outside):
    H, W = img.shape
    u, v = round(x), round(y)  # round half to even, as torch.round
    return float(img[v, u]) if 0 <= u <= W - 1 and 0 <= v <= H - 1 else outside


def _naive(caps, valid, weight, sil, dist, maxd, n_along, n_across, n_outline, union, occ):
    """I, A, distance sum and count ``(V, P)`` by loops."""
    V, L, P = valid.shape
    out = torch.zeros(4, V, P, dtype=torch.float64)
    across = [-1.0 + (2 * j + 1) / n_across for j in range(n_across)]
    for p in range(P):
        for v in range(V):
            c = [[float(caps[k][v, l, p]) for k in range(8)] for l in range(L)]
            present = [bool(valid[v, l, p]) and float(weight[l]) > 0 for l in range(L)]
            for l in range(L):
                if not present[l]:
                    continue
                ax, ay, bx, by, r0, r1, z0, z1 = c[l]

                def seen(x, y, frac):
                    if occ is None:
                        return True
                    d = _read(occ[v, 0], x, y, float("inf"))
                    return d > z0 + frac * (z1 - z0) - 0.15

                for x, y, a, frac in _lattice(ax, ay, bx, by, r0, r1, n_along, across):
                    if not seen(x, y, frac):
                        continue
                    k = sum(_inside(x, y, c[j][:6], 0.0) for j in range(L) if j != l and present[j]) if union else 0
                    out[0, v, p] += _read(sil[v, 0], x, y, 0.0) * a / (1 + k)
                    out[1, v, p] += a / (1 + k)
                for x, y, _, frac in _lattice(ax, ay, bx, by, r0, r1, n_outline, [1.0, -1.0]):
                    if not seen(x, y, frac):
                        continue
                    if union and any(_inside(x, y, c[j][:6], 1.0) for j in range(L) if j != l and present[j]):
                        continue
                    out[2, v, p] += _read(dist[v, 0], x, y, maxd)
                    out[3, v, p] += 1.0
    return out


@pytest.fixture(scope="module")
def frame():
    truth = other_body("full")
    cams = room_cameras(160, 120)
    g = torch.Generator().manual_seed(3)
    q = truth.zero_pose(1)
    q[0, :2] = torch.tensor([3.4, 2.9])
    maps = maps_for(truth, q, cams)
    model = load_body("full", height=1.8)
    qs = model.clamp(model.zero_pose(6) + 0.3 * torch.randn(6, model.D, generator=g))
    qs[:, :2] = torch.tensor([3.4, 2.9]) + 0.2 * torch.randn(6, 2, generator=g)
    dist = torch.rand(maps.distance.shape, generator=g) * 20  # not a real distance map: any values test the lookups
    box = Obstacle(center=(2.6, 2.2, 0.5), size=(0.6, 0.6, 1.0), yaw=0.3)
    occ = obstacle_depth(cams, [box], 120, 160)
    return model, cams, maps, qs, dist, occ


@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("occluded", [False, True])
@pytest.mark.parametrize("partial", [False, True])
def test_kernel_equals_naive_loop(frame, union, occluded, partial):
    model, cams, maps, qs, dist, occ = frame
    lik = Likelihood(model)
    caps, valid = lik._project(qs, cams)
    parts = model.factors[1].cumulative_parts if partial else None
    w = lik.part_weight(parts)
    o = lattice_overlap(caps, valid, w, maps.silhouette, dist, 30.0, 6, 3, 6, True, True, union, occ if occluded else None)
    ref = _naive(caps, valid, w, maps.silhouette, dist, 30.0, 6, 3, 6, union, occ if occluded else None)
    for got, want in zip(o, ref):
        assert torch.allclose(got.double(), want, rtol=1e-4, atol=1e-3), (got, want)
    assert ref[0].sum() > 0 and ref[3].sum() > 0  # the test sees the subject


def test_likelihood_scores_are_the_kernels(frame):
    """P and C of the weights, the fit's IoU and the search's P all come from the kernel's sums."""
    model, cams, maps, qs, dist, occ = frame
    fm = FrameMaps(cams, maps.silhouette, dist, maps.silhouette_area, 30.0, occluder_depth=occ)
    lik = Likelihood(model, scores="PC")
    caps, valid = lik._project(qs, cams)
    ref = _naive(caps, valid, lik.part_weight(None), maps.silhouette, dist, 30.0, 6, 3, 6, True, occ)
    S = maps.silhouette_area.double()[:, None]
    s = lik.scores(qs, fm)
    assert torch.allclose(s["P"].double(), pixel_score(ref[0], ref[1], S).t(), rtol=1e-4, atol=1e-6)
    assert torch.allclose(s["C"].double(), chamfer_score(ref[2], ref[3]).t(), rtol=1e-4, atol=1e-4)
    iou = lik.pixel(qs, fm, iou=True)
    assert torch.allclose(iou.double(), pixel_score(ref[0], ref[1], S, iou=True).t(), rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------ the C kernel (mocap_torch.scores.native)

needs_native = pytest.mark.skipif(not native.available(), reason="no C compiler: the native kernel cannot be built")


@needs_native
@pytest.mark.parametrize("lookup", ["nearest", "bilinear"])
@pytest.mark.parametrize("union", [False, True])
@pytest.mark.parametrize("occluded", [False, True])
@pytest.mark.parametrize("partial", [False, True])
def test_native_kernel_equals_the_tensor_path(frame, union, occluded, partial, lookup):
    """Within 1e-5 of lattice_overlap's sums, on 37 particles (two tiles of 16 and a partial one), parts absent;
    both lookups (bilinear on a smoothed silhouette, whose values between pixels differ from the nearest's)."""
    model, cams, maps, _, dist, occ = frame
    g = torch.Generator().manual_seed(5)
    qs = model.clamp(model.zero_pose(37) + 0.4 * torch.randn(37, model.D, generator=g))
    qs[:, :2] = torch.tensor([3.4, 2.9]) + 0.3 * torch.randn(37, 2, generator=g)
    lik = Likelihood(model)
    caps, valid = lik._project(qs, cams)
    valid = valid & (torch.rand(valid.shape, generator=g) > 0.1)  # some parts behind the camera
    w = lik.part_weight(model.factors[1].cumulative_parts if partial else None)
    sil = maps.silhouette if lookup == "nearest" else smooth_silhouette(maps.silhouette, 1.5)
    args = (caps, valid, w, sil, dist, 30.0, 6, 3, 6, True, True, union, occ if occluded else None)
    want = lattice_overlap(*args, lookup=lookup)
    got = native.lattice_overlap_native(*args, lookup=lookup)
    for g_, w_ in zip(got, want):
        torch.testing.assert_close(g_, w_, rtol=1e-5, atol=1e-5)
    assert want.area.sum() > 0 and want.count.sum() > 0
    if lookup == "bilinear":  # the lookups do differ: the test would see a kernel that read the nearest pixel
        nearest = lattice_overlap(*args, lookup="nearest")
        assert (nearest.inter - want.inter).abs().max() > 1e-2 and (nearest.distance_sum - want.distance_sum).abs().max() > 1e-2
    for pixel, chamfer in ((True, False), (False, True)):  # one sum alone: the other is None
        o = native.lattice_overlap_native(caps, valid, w, maps.silhouette, dist, 30.0, 6, 3, 6, pixel, chamfer, union, None)
        assert (o.inter is None) != pixel and (o.count is None) != chamfer


@needs_native
def test_likelihood_native_equals_tensor_path(frame):
    """The weights' scores, the fit's IoU and the search's P: native or not, the same to 1e-5."""
    model, cams, maps, qs, dist, occ = frame
    fm = FrameMaps(cams, maps.silhouette, dist, maps.silhouette_area, 30.0, occluder_depth=occ)
    ref, fast = Likelihood(model, scores="PCO"), Likelihood(model, scores="PCO", native=True)
    with torch.no_grad():
        for parts in (None, model.factors[1].cumulative_parts):
            a, b = ref.scores(qs, fm, parts=parts), fast.scores(qs, fm, parts=parts)
            for k in a:
                torch.testing.assert_close(b[k], a[k], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(fast.pixel(qs, fm, iou=True), ref.pixel(qs, fm, iou=True), rtol=1e-5, atol=1e-6)
        # the refinement's objective (bilinear lookups), on the frame's silhouette and a smoothed one
        for sil in (None, smooth_silhouette(fm.silhouette, 1.5)):
            torch.testing.assert_close(fast.objective(qs, fm, silhouette=sil), ref.objective(qs, fm, silhouette=sil), rtol=1e-5, atol=1e-5)
    # with gradients asked for, the tensor path runs (the C kernel has none)
    q = qs.clone().requires_grad_(True)
    fast.objective(q, fm).sum().backward()
    assert q.grad is not None and torch.isfinite(q.grad).all()


@needs_native
@pytest.mark.parametrize("name", ["paper8", "full"])
def test_native_poses_are_the_tensor_paths_capsules(name):
    """The C library's forward kinematics and projection against ``body(q).axes`` through ``project_parts``, and its joints:
    37 particles (two tiles of 16 and a partial one; and 32, whole tiles, whose poses went unpadded and were once
    read transposed), another shape, distorted cameras, a camera the body is behind."""
    from mocap_torch.cameras import Cameras
    from mocap_torch.render.raster import project_parts
    from mocap_torch.scores.kernel import Capsules

    g = torch.Generator().manual_seed(11)
    model = load_body(name, height=1.7)
    model.set_shape({model.shape_names[0]: 1.1, "girth": 0.9})
    cams = room_cameras(160, 120)
    dist = torch.tensor([[0.12, -0.05, 0.002, -0.001, 0.01]]).repeat(4, 1)
    cams = Cameras(K=cams.K, dist=dist, R=cams.R, t=cams.t, size=cams.size, names=cams.names)
    qs = model.clamp(model.zero_pose(37) + 0.4 * torch.randn(37, model.D, generator=g))
    qs[:, :2] = torch.tensor([3.4, 2.9]) + 0.3 * torch.randn(37, 2, generator=g)
    qs[-3:, :2] = torch.tensor([-0.3, -0.3])  # standing behind the first camera: parts behind it
    proj = project_parts(model(qs).axes, model.radii, cams)
    want, want_valid = Capsules.from_projection(proj), proj.valid.permute(1, 2, 0)
    got, valid = native.pose_capsules_native(model, qs, cams)
    assert not want_valid.all() and want_valid.any()
    assert torch.equal(valid, want_valid)
    for field, a, b in zip(Capsules._fields, got, want):
        tol = 2e-4 if field in ("ax", "ay", "bx", "by") else 1e-5  # pixels (hundreds; near a camera millions), radii, metres
        torch.testing.assert_close(a[want_valid], b[want_valid], rtol=1e-5, atol=tol, msg=lambda m, f=field: f"{f}: {m}")
    torch.testing.assert_close(native.pose_joints_native(model, qs), model.joints(qs), rtol=1e-6, atol=1e-6)
    whole, _ = native.pose_capsules_native(model, qs[:32], cams)
    for field, a, b in zip(Capsules._fields, whole, got):
        assert torch.equal(a, b[..., :32]), field
    assert torch.equal(native.pose_joints_native(model, qs[:32]), native.pose_joints_native(model, qs)[:32])
    # the likelihood takes them where no gradient flows
    lik = Likelihood(model, native=True)
    with torch.no_grad():
        caps, v = lik._project(qs, cams)
    assert torch.equal(torch.stack(list(caps)), torch.stack(list(got))) and torch.equal(v, valid)
    q = qs.clone().requires_grad_(True)
    caps, _ = lik._project(q, cams)
    assert caps.ax.requires_grad


def test_native_off_falls_back_to_the_tensor_path(frame, monkeypatch):
    """MOCAP_TORCH_NATIVE=0 turns the kernel off; unavailable (no compiler), a likelihood asked for it scores by tensors."""
    import os
    import subprocess
    import sys

    code = "from mocap_torch.scores import native; assert not native.available(); print('off')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "MOCAP_TORCH_NATIVE": "0"}, timeout=120)
    assert r.returncode == 0 and "off" in r.stdout, r.stderr[-2000:]
    model, cams, maps, qs, dist, occ = frame
    fm = FrameMaps(cams, maps.silhouette, dist, maps.silhouette_area, 30.0, occluder_depth=occ)
    monkeypatch.setattr(native, "_tried", True)
    monkeypatch.setattr(native, "_lib", None)
    assert not native.available()
    with torch.no_grad():
        a, b = Likelihood(model, scores="PC").scores(qs, fm), Likelihood(model, scores="PC", native=True).scores(qs, fm)
    for k in a:
        torch.testing.assert_close(b[k], a[k])


# ------------------------------------------------------------------ the C library's image helpers
@needs_native
@pytest.mark.parametrize("N,H,W,T,p", [(4, 120, 160, 30, 0.004), (3, 41, 67, 10, 0.05), (2, 30, 25, 45, 0.01), (1, 5, 7, 3, 0.3), (2, 64, 64, 12, 0.0)])
def test_native_distance_is_the_tensor_paths(N, H, W, T, p):
    """The C truncated EDT gives the tensor path's integers where the distance is at most T, and the
    same map once truncated (``distance_map(..., "fast")``), with edges near one corner (its box) or none."""
    from mocap_torch.observe.distance import _fast, squared_distance_truncated

    g = torch.Generator().manual_seed(H * W)
    e = torch.rand(N, 1, H, W, generator=g) < p
    if N > 1:
        e[1] = False
        e[1, 0, : H // 4, : W // 5] = torch.rand(H // 4, W // 5, generator=g) < 0.05  # edges in one corner only
    ref = squared_distance_truncated(e, T)
    got = native.squared_distance_native(e, T)
    near = ref <= T * T
    assert torch.equal(got <= T * T, near) and torch.equal(got[near], ref[near].to(got.dtype))
    for md in (float(T), T + 0.5):
        d = _fast(e, md)
        assert torch.equal(d, ref.float().sqrt().clamp_max(md))


@needs_native
@pytest.mark.parametrize("sigma", [0.6, 1.5, 3.0])
def test_native_blur_is_the_convolutions(sigma):
    """The refinement's smoothed silhouette: the C blur equals the two conv2d to float32 rounding, borders included."""
    from mocap_torch.refine import _blur_conv, smooth_silhouette

    s = (torch.rand(3, 1, 37, 53, generator=torch.Generator().manual_seed(1)) > 0.6).float()
    r = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-r, r + 1, dtype=s.dtype)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    torch.testing.assert_close(smooth_silhouette(s, sigma), _blur_conv(s, k, r), atol=1e-6, rtol=0)
    assert smooth_silhouette(s, 0.0) is s


def test_without_the_c_library_distance_and_blur_take_torch(monkeypatch):
    """Native off: the distance map and the blur are computed by torch, to the same values."""
    from mocap_torch.observe.distance import distance_map
    from mocap_torch.refine import smooth_silhouette

    e = torch.rand(2, 1, 40, 50, generator=torch.Generator().manual_seed(3)) < 0.01
    s = torch.rand(2, 1, 40, 50, generator=torch.Generator().manual_seed(4))
    d0, b0 = distance_map(e, "fast", 12.0), smooth_silhouette(s, 1.5)
    monkeypatch.setattr(native, "_tried", True)
    monkeypatch.setattr(native, "_lib", None)
    assert not native.available()
    torch.testing.assert_close(distance_map(e, "fast", 12.0), d0, atol=0, rtol=0)
    torch.testing.assert_close(smooth_silhouette(s, 1.5), b0, atol=1e-6, rtol=0)


@needs_native
@pytest.mark.parametrize("shape,k", [((48, 64, 3), 2), ((64, 36, 3), 4), ((30, 42), 3)])
def test_native_block_mean_is_the_numpy_one(shape, k, monkeypatch):
    """Image files decoded at 1/k: the C block means equal the numpy ones to the bit (8-bit in, float32 out)."""
    import numpy as np

    from mocap_torch.capture.png import _shrink

    arr = np.random.default_rng(k).integers(0, 256, shape, dtype=np.uint8)
    got = _shrink(arr, (shape[1], shape[0]), k)
    monkeypatch.setattr(native, "_tried", True)
    monkeypatch.setattr(native, "_lib", None)
    ref = _shrink(arr, (shape[1], shape[0]), k)
    assert got.dtype == ref.dtype == np.float32 and got.shape == ref.shape == (shape[0] // k, shape[1] // k, *shape[2:])
    assert np.array_equal(got, ref)


def _plate_frame(C: int, case: str, seed: int = 0, H: int = 61, W: int = 83):
    """A textured plate and a frame of two cameras with a textured subject on it and a noise speck: ``case``
    "middle" (the tensor path's box around the silhouette; camera 1's subject two ramps), "border" (the subject cut by
    the left and top borders), "large" (most of the image: no box) or "empty" (nobody)."""
    g = torch.Generator().manual_seed(seed)
    smooth = lambda x: torch.nn.functional.avg_pool2d(x, 5, 1, 2, count_include_pad=False)  # noqa: E731
    bg = smooth(torch.rand(2, C, H, W, generator=g)).clamp(0, 1)
    yy, xx = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    body = {
        "middle": ((yy - 30) / 18.0) ** 2 + ((xx - 40) / 9.0) ** 2 < 1,
        "border": (((yy - 5) / 20.0) ** 2 + ((xx - 3) / 12.0) ** 2 < 1) | ((yy > 40) & (xx < 6)),
        "large": (yy > 2) & (yy < H - 2) & (xx > 3) & (xx < W - 1),
        "empty": torch.zeros(H, W, dtype=torch.bool),
    }[case]
    subject = (0.35 + 0.6 * torch.rand(2, C, H, W, generator=g)).clamp(0, 1)
    if case == "middle":  # camera 1's subject ramps along x, then along y: plateaus of equal magnitude, whose first pixel is a ridge
        subject[1] = torch.where(yy < 30, 0.25 + (xx % 8) / 16, 0.25 + (yy % 8) / 16).to(subject.dtype)  # exact in float32: exact ties
    images = torch.where(body, subject, bg + 0.04 * torch.randn(2, C, H, W, generator=g)).clamp(0, 1)
    images[0, :, 7, 70] = 1.0 - bg[0, :, 7, 70]  # a speck the clean-up removes
    return images.contiguous(), bg.contiguous()


def _no_native(monkeypatch):
    monkeypatch.setattr(native, "_tried", True)
    monkeypatch.setattr(native, "_lib", None)


@needs_native
@pytest.mark.parametrize("C", [1, 3])
@pytest.mark.parametrize("case", ["middle", "border", "large", "empty"])
def test_native_observations_are_the_tensor_paths(C, case, monkeypatch):
    """The silhouettes from a plate (difference, clean-up) and the Sobel edges near them, in C: the same
    booleans as the tensor path, and so the same observations, whether or not that path crops a box."""
    from mocap_torch.observe import observe

    images, bg = _plate_frame(C, case, seed=C)
    settings = [
        dict(scale=1.0), dict(scale=1.0, morph_kernel=5, band=3, threshold=0.15, edge_threshold=0.03), dict(scale=1.0, morph_kernel=1, band=0),
        dict(scale=1.0, background_method="difference"), dict(scale=1.0, background_method="difference", morph_kernel=5, band=3),
    ]  # the default's plate method (auto: the shadow's) and the plain difference
    got = [observe(images, background=bg, **kw) for kw in settings]
    _no_native(monkeypatch)
    for kw, o in zip(settings, got):
        ref = observe(images, background=bg, **kw)
        for name in ("silhouette", "edges", "distance", "silhouette_area"):
            assert torch.equal(getattr(o, name), getattr(ref, name)), (kw, name)
    if case == "empty":
        assert not got[0].silhouette.any()
    else:  # the case holds what it says: a subject, edges inside it, and its boundary
        assert got[0].silhouette.sum() > 50 and got[0].edges.sum() > 20


@needs_native
@pytest.mark.parametrize("C", [1, 3])
def test_native_shadows_are_the_tensor_paths(C, monkeypatch):
    """The plate's shadows (``background_method="shadow"``) in C: the same booleans as the tensor path, on a frame
    whose lower third is the plate darkened by 0.4-1.0 with a colour cast around the chroma threshold, so
    that the brightness and the colour tests each fall on both sides for thousands of pixels, and every third
    column of it the plate halved: brightness ratios exactly at the range's end, whose rounding decides."""
    from mocap_torch.observe import observe
    from mocap_torch.observe.background import _foreground

    images, bg = _plate_frame(C, "middle", seed=7 + C, H=90, W=120)
    g = torch.Generator().manual_seed(11)
    band = (slice(None), slice(None), slice(60, None), slice(None))
    dark = 0.4 + 0.6 * torch.rand(2, 1, 30, 120, generator=g)
    cast = 0.07 * torch.randn(2, C, 30, 120, generator=g) * bg[band] if C == 3 else 0.0
    images[band] = (bg[band] * dark + cast * dark).clamp(0, 1)
    images[:, :, 60:, ::3] = bg[:, :, 60:, ::3] / 2  # alpha exactly 0.5, the range's end: a tie every third column
    settings = [
        dict(scale=1.0, background_method="shadow"),
        dict(scale=1.0, background_method="shadow", shadow_range=(0.6, 0.9), chroma_threshold=0.1, morph_kernel=1),
    ]
    got = [observe(images, background=bg, **kw) for kw in settings]
    plain = _foreground(images, bg, 0.1, "difference", (0.5, 0.95), 0.05)[band]
    shadow = _foreground(images, bg, 0.1, "shadow", (0.5, 0.95), 0.05)[band]
    assert int((plain & ~shadow).sum()) > 1000 and int((plain & shadow).sum()) > 500  # both kinds in the band
    _no_native(monkeypatch)
    for kw, o in zip(settings, got):
        ref = observe(images, background=bg, **kw)
        for name in ("silhouette", "edges", "distance", "silhouette_area"):
            assert torch.equal(getattr(o, name), getattr(ref, name)), (kw, name)


@needs_native
@pytest.mark.parametrize("C", [1, 3])
def test_native_sobel_edges_take_any_silhouette(C, monkeypatch):
    """Edges near given masks (not from a plate): soft masks read as the tensor path reads them, and the
    other silhouettes' edges left to it."""
    from mocap_torch.observe.edges import _edges

    images, _ = _plate_frame(C, "middle", seed=5)
    masks = torch.nn.functional.avg_pool2d(_plate_frame(1, "border", seed=6)[0], 3, 1, 1)  # soft values around 0.5
    got = _edges(images, masks, "sobel", "near_silhouette", 0.04, 5)
    _no_native(monkeypatch)
    assert torch.equal(got, _edges(images, masks, "sobel", "near_silhouette", 0.04, 5))


@needs_native
@pytest.mark.parametrize("H,W", [(1, 6), (6, 1), (2, 2), (3, 7), (9, 4)])
def test_native_observations_of_tiny_images(H, W):
    """Images of a row, a column or a few pixels: the borders are all there is, and the C paths still give the tensor path's booleans."""
    from mocap_torch.observe.background import _foreground
    from mocap_torch.observe.edges import _edges
    from mocap_torch.observe.morphology import _clean

    g = torch.Generator().manual_seed(H * 10 + W)
    for C in (1, 3):
        images, bg = torch.rand(3, C, H, W, generator=g), torch.rand(3, C, H, W, generator=g)
        sil = torch.rand(3, 1, H, W, generator=g) > 0.4
        for kernel in (1, 3):
            for method in ("difference", "shadow"):
                ref = _clean(_foreground(images, bg, 0.2, method, (0.3, 0.95), 0.3), kernel)
                assert torch.equal(native.plate_silhouette_native(images, bg, 0.2, kernel, method, (0.3, 0.95), 0.3), ref)
        for band in (0, 2):
            ref = _edges(images, sil, "sobel", "near_silhouette", 0.02, band, use_native=False)
            assert torch.equal(_edges(images, sil, "sobel", "near_silhouette", 0.02, band), ref)


# ------------------------------------------------------------------ inductor's instruction-set check, remembered (mocap_torch.scores.isa)


@pytest.mark.skipif(isa._key() is None, reason="inductor checks the vector instruction sets on x86-64 Linux only")
def test_inductors_isa_check_is_remembered(tmp_path, monkeypatch):
    """The first call checks (inductor's own functions) and writes the answer; a later process
    (``_done`` reset) reads it and tells inductor; an answer with a failed set, or a value the
    user set, is left to inductor."""
    import torch._inductor.config as inductor_config

    saved = inductor_config.cpp.vec_isa_ok  # restored by hand: monkeypatch's undo deletes (hides) a torch config
    try:
        inductor_config.cpp.vec_isa_ok = None
        monkeypatch.setattr(isa, "_done", False)
        assert isa.remember_vec_isa(tmp_path) is False  # checked now
        files = list((tmp_path / "inductor").glob("vec_isa-*.json"))
        assert len(files) == 1 and inductor_config.cpp.vec_isa_ok is None
        answer = json.loads(files[0].read_text())
        assert answer["all_valid"] == (sorted(answer["reported"]) == sorted(answer["valid"]) and bool(answer["reported"]))
        assert isa.remember_vec_isa(tmp_path) is None  # once per process
        monkeypatch.setattr(isa, "_done", False)
        files[0].write_text(json.dumps({**answer, "all_valid": True}))
        assert isa.remember_vec_isa(tmp_path) is True and inductor_config.cpp.vec_isa_ok is True
        for failed, user in ((True, None), (False, False)):  # a set failed; the user's own value
            monkeypatch.setattr(isa, "_done", False)
            inductor_config.cpp.vec_isa_ok = user
            files[0].write_text(json.dumps({**answer, "all_valid": not failed}))
            isa.remember_vec_isa(tmp_path)
            assert inductor_config.cpp.vec_isa_ok is user
    finally:
        inductor_config.cpp.vec_isa_ok = saved


def test_bilinear_reads_shift_each_image_once():
    """The bilinear lookups' ``image - outside`` is kept on the image for its version: the same values as
    computing it anew, recomputed after the image changes in place, and never kept for an image with a gradient."""
    from mocap_torch.scores.kernel import _minus

    img = torch.rand(2, 1, 6, 8)
    a = _minus(img, 30.0)
    assert torch.equal(a, img - 30.0) and _minus(img, 30.0) is a
    assert _minus(img, 0.0) is img
    assert torch.equal(_minus(img, 5.0), img - 5.0)  # another shift: computed for it
    img.mul_(2.0)
    assert torch.equal(_minus(img, 30.0), img - 30.0)
    g = torch.rand(2, 1, 6, 8, requires_grad=True)
    assert _minus(g, 1.0).requires_grad and not hasattr(g, "_mocap_minus")


def test_the_library_builds_wherever_there_is_a_compiler():
    """A C compiler on the machine and no ``MOCAP_TORCH_NATIVE=0``: the library is built and loaded. (Without this a
    source that does not compile would only turn the native path off, and its tests would skip.)"""
    import os
    import shutil

    if os.environ.get("MOCAP_TORCH_NATIVE", "1") == "0" or not (os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")):
        pytest.skip("no C compiler, or the native path turned off")
    assert native.available()


@needs_native
@pytest.mark.parametrize("name", ["paper8", "full"])
def test_native_reach_is_the_tensor_paths(name):
    """``reach_native`` takes the steps of :meth:`BodyModel.reach` in C, in double: the poses of the tensor path in
    double to 2e-5 rad (the float32 tensor path's own rounding is 1e-4), the other degrees of freedom untouched,
    on a shape other than the table's; poses it cannot take (float64) go to the tensor path."""
    shape = {"thigh": 1.1, "shin": 0.9, "hip_width": 1.1}
    body, exact = load_body(name, shape=shape), load_body(name, shape=shape, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    tz = body.position_dofs[2]
    for joint, dofs in body.legs().values():
        q = body.zero_pose(40)
        q[:, tz] = body.standing_height
        q[:, 6:] += 0.3 * torch.randn(40, q.shape[1] - 6, generator=g)
        q[:, :2] += torch.randn(40, 2, generator=g)
        q[:, 3:6] += 0.3 * torch.randn(40, 3, generator=g)
        q = body.clamp(q)
        target = body.joints(q)[:, joint] + 0.2 * torch.randn(40, 3, generator=g)
        want = exact.reach(q.double(), joint, dofs, target.double())
        got = native.reach_native(body, q, joint, dofs, target)
        assert got.dtype == torch.float32 and (got.double() - want).abs().max() < 2e-5
        rest = torch.ones(q.shape[1], dtype=torch.bool)
        rest[list(dofs)] = False
        assert torch.equal(got[:, rest], body.clamp(q)[:, rest])
        assert bool(((got >= body.lower) & (got <= body.upper)).all())
        assert torch.equal(native.reach_native(body, q.double(), joint, dofs, target.double()), body.reach(q.double(), joint, dofs, target.double()))
