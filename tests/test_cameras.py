"""Cameras: projection against OpenCV and an independent formula, rays, gradients, Rodrigues, scaling."""

import math

import cv2
import numpy as np
import pytest
import torch

from mocap_torch.cameras import Cameras, rodrigues, rotation_to_rodrigues
from mocap_torch.capture import read_calibration

D = torch.float64


def random_cameras(rng: np.random.Generator, V: int = 5, skew: bool = False) -> Cameras:
    f = rng.uniform(300, 1000, (V, 2))
    K = np.zeros((V, 3, 3))
    K[:, 0, 0], K[:, 1, 1] = f[:, 0], f[:, 1]
    K[:, 0, 2], K[:, 1, 2] = rng.uniform(300, 340, V), rng.uniform(220, 260, V)
    K[:, 0, 1] = rng.uniform(-2, 2, V) if skew else 0.0
    K[:, 2, 2] = 1.0
    dist = np.stack(
        [rng.uniform(-0.3, 0.1, V), rng.uniform(-0.05, 0.15, V), rng.uniform(-1e-3, 1e-3, V),
         rng.uniform(-1e-3, 1e-3, V), rng.uniform(-0.02, 0.02, V)], -1
    )
    rvec = rng.normal(size=(V, 3))
    t = rng.uniform(-1, 1, (V, 3)) + np.array([0, 0, 4.0])
    return Cameras.create(K, dist, rvec, t, np.tile([640.0, 480.0], (V, 1)), dtype=D)


def points_in_view(cams: Cameras, rng: np.random.Generator, n: int, v: int = 0, margin: float = 0.9) -> torch.Tensor:
    """World points in front of camera ``v`` whose ideal projection is in the image."""
    K = cams.K[v].numpy()
    W, H = cams.size[v].tolist()
    u = rng.uniform((1 - margin) * W / 2, (1 + margin) * W / 2, n)
    w = rng.uniform((1 - margin) * H / 2, (1 + margin) * H / 2, n)
    z = rng.uniform(1.0, 6.0, n)
    y = (w - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    Xc = np.stack([x * z, y * z, z], -1)
    R, t = cams.R[v].numpy(), cams.t[v].numpy()
    return torch.as_tensor((Xc - t) @ R, dtype=D)  # R^T (Xc - t)


def numpy_project(K, dist, rvec, t, X):
    """An independent pinhole + OpenCV radial-tangential projection of ``X (N, 3)`` for one camera."""
    theta = np.linalg.norm(rvec)
    if theta < 1e-12:
        R = np.eye(3)
    else:
        k = rvec / theta
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * Kx @ Kx
    Xc = X @ R.T + t
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    k1, k2, p1, p2, k3 = (list(dist) + [0.0])[:5]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
    v = K[1, 1] * yd + K[1, 2]
    return np.stack([u, v], -1), Xc[:, 2]


def sequence_b_cameras(shared_data) -> tuple[Cameras, list]:
    calibs = read_calibration(shared_data / "sequenceB_1" / "calibration.toml")
    return Cameras.from_calibration(calibs, dtype=D), calibs


def subject_points(rng, n=200) -> torch.Tensor:
    return torch.as_tensor(rng.uniform([-0.6, 0.3, 0.0], [0.8, 1.6, 1.9], (n, 3)), dtype=D)


def check_against_cv2(cams: Cameras, X: torch.Tensor) -> None:
    uv, depth = cams.project(X)
    assert uv.shape == (X.shape[0], len(cams), 2) and depth.shape == (X.shape[0], len(cams))
    for v in range(len(cams)):
        ok = depth[:, v] > 0.1
        assert ok.sum() > 0
        ref, _ = cv2.projectPoints(
            X[ok].numpy(), cams.rvec[v].numpy(), cams.t[v].numpy(), cams.K[v].numpy(), cams.dist[v].numpy()
        )
        np.testing.assert_allclose(uv[ok, v].numpy(), ref[:, 0], atol=1e-3, rtol=0)


def test_project_matches_cv2_random():
    rng = np.random.default_rng(0)
    cams = random_cameras(rng)
    X = torch.cat([points_in_view(cams, rng, 100, v) for v in range(len(cams))])
    check_against_cv2(cams, X)


def test_project_matches_cv2_sequence_b(shared_data):
    cams, _ = sequence_b_cameras(shared_data)
    check_against_cv2(cams, subject_points(np.random.default_rng(1)))


def test_project_matches_numpy_formula(shared_data):
    rng = np.random.default_rng(2)
    seq, calibs = sequence_b_cameras(shared_data)
    for cams, X in ((random_cameras(rng, skew=True), None), (seq, subject_points(rng))):
        if X is None:
            X = torch.cat([points_in_view(cams, rng, 50, v) for v in range(len(cams))])
        uv, depth = cams.project(X)
        for v in range(len(cams)):
            ok = depth[:, v] > 0.1
            ref, z = numpy_project(
                cams.K[v].numpy(), cams.dist[v].numpy(), cams.rvec[v].numpy(), cams.t[v].numpy(), X[ok].numpy()
            )
            np.testing.assert_allclose(uv[ok, v].numpy(), ref, atol=1e-6, rtol=0)
            np.testing.assert_allclose(depth[ok, v].numpy(), z, atol=1e-9)
    # the calibration's own numbers, not only the Cameras round trip
    uv, _ = seq.project(X)
    for v, c in enumerate(calibs):
        ref, _ = numpy_project(np.array(c.matrix), c.distortions, np.array(c.rotation), np.array(c.translation), X.numpy())
        np.testing.assert_allclose(uv[:, v].numpy(), ref, atol=1e-6)


def test_rays_invert_project(shared_data):
    rng = np.random.default_rng(3)
    seq, _ = sequence_b_cameras(shared_data)
    for cams in (random_cameras(rng), seq):
        for v in range(len(cams)):
            X = points_in_view(cams, rng, 200, v, margin=0.95) if cams is not seq else subject_points(rng)
            uv, depth = cams.project(X)
            W, H = cams.size[v].tolist()
            inside = (depth[:, v] > 0.1) & (uv[:, v, 0] >= 0) & (uv[:, v, 0] <= W - 1) & (uv[:, v, 1] >= 0) & (uv[:, v, 1] <= H - 1)
            assert inside.sum() > 10
            o, d = cams.rays(uv[inside])
            assert torch.allclose(d.norm(dim=-1), torch.ones((), dtype=D), atol=1e-12)
            rel = X[inside] - o[v]
            along = (rel * d[:, v]).sum(-1, keepdim=True)
            assert (along > 0).all()
            dist = (rel - along * d[:, v]).norm(dim=-1)
            assert dist.max() < 1e-5, dist.max()


def test_project_gradients_finite(shared_data):
    cams, _ = sequence_b_cameras(shared_data)
    for dtype in (torch.float32, torch.float64):
        c = cams.to(dtype=dtype)
        X = subject_points(np.random.default_rng(4), 50).to(dtype)
        X = torch.cat([X, c.centres, c.centres + 0.0005, c.centres - 3.0])  # on, near and far from the centres
        X.requires_grad_(True)
        uv, depth = c.project(X)
        (uv.sum() + depth.sum()).backward()
        assert torch.isfinite(uv).all()
        assert torch.isfinite(X.grad).all()


def _rotations_near(angle: float, n: int, rng) -> torch.Tensor:
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return torch.as_tensor(axis * angle, dtype=D)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-6, 1e-4, 1e-2, 0.5, 2.0, math.pi - 1e-2, math.pi - 1e-4, math.pi - 1e-6, math.pi])
def test_rodrigues_round_trip(angle):
    rng = np.random.default_rng(5)
    rvec = _rotations_near(angle, 64, rng)
    R = rodrigues(rvec)
    # orthonormal, det 1, and equal to OpenCV's
    eye = torch.eye(3, dtype=D).expand_as(R)
    assert torch.allclose(R @ R.transpose(-1, -2), eye, atol=1e-12)
    for i in range(0, 64, 8):
        ref, _ = cv2.Rodrigues(rvec[i].numpy())
        np.testing.assert_allclose(R[i].numpy(), ref, atol=1e-10)
    back = rotation_to_rodrigues(R)
    assert torch.allclose(rodrigues(back), R, atol=1e-9), (rodrigues(back) - R).abs().max()
    if angle < math.pi - 1e-3:
        assert torch.allclose(back, rvec, atol=1e-9), (back - rvec).abs().max()
    else:  # near pi, r and -r (2 pi - |r|) describe close rotations; the angle is what must match
        assert torch.allclose(back.norm(dim=-1), rvec.norm(dim=-1), atol=1e-8)


def test_rodrigues_random_float32():
    rng = np.random.default_rng(6)
    rvec = torch.as_tensor(rng.normal(size=(1000, 3)), dtype=torch.float32)
    rvec = rvec * (torch.rand(1000, 1) * math.pi / rvec.norm(dim=-1, keepdim=True))
    R = rodrigues(rvec)
    assert torch.allclose(rodrigues(rotation_to_rodrigues(R)), R, atol=1e-5)


def test_scaled(shared_data):
    cams, _ = sequence_b_cameras(shared_data)
    half = cams.scaled(0.5)
    assert half.size.tolist() == [[320.0, 240.0]] * 4
    X = subject_points(np.random.default_rng(7))
    uv, d = cams.project(X)
    uv2, d2 = half.project(X)
    # pixel centres: pixel (0, 0) of the half image covers pixels (0..1, 0..1) of the full one
    assert torch.allclose(uv2, (uv + 0.5) * 0.5 - 0.5, atol=1e-9)
    assert torch.allclose(d, d2)
    assert torch.allclose(half.scaled(2.0).K, cams.K, atol=1e-12)
