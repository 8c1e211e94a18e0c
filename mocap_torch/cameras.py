"""Calibrated pinhole cameras with OpenCV distortion, batched over cameras.

Conventions (used everywhere in the package)
--------------------------------------------
- **World**: right-handed, Z up, floor at z = 0, metres.
- **Camera**: OpenCV: x right, y down, z forward (the optical axis). A world
  point ``X`` (column vector) maps to camera coordinates ``R @ X + t`` where
  ``R`` is the Rodrigues vector ``rotation`` of ``calibration.toml`` turned
  into a matrix and ``t`` its ``translation``: world -> camera.
- **Pixel**: ``(u, v)``, u to the right, v down, pixel (0, 0) is the *centre*
  of the top-left pixel, so pixel (i, j) of an image tensor ``img[..., j, i]``
  is at ``(u, v) = (i, j)``.
- **Distortion**: OpenCV radial-tangential ``(k1, k2, p1, p2[, k3])`` applied
  to normalised coordinates ``(x/z, y/z)`` before the camera matrix.

Shape letters (one table for the package)
-----------------------------------------
``P`` particles, ``D`` degrees of freedom, ``V`` cameras (views), ``L`` body
parts, ``J`` joints, ``S`` sample points, ``N`` points, ``H, W`` image height
and width, ``C`` channels, ``F`` frames, ``K`` static-diffusion points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

__all__ = ["Cameras", "rodrigues", "rotation_to_rodrigues", "distort", "undistort", "floor_bounds"]


def _check_last(x: torch.Tensor, n: int, name: str) -> None:
    if x.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}), got {tuple(x.shape)}")


def rodrigues(rvec: torch.Tensor) -> torch.Tensor:
    """Rotation vectors ``(..., 3)`` to rotation matrices ``(..., 3, 3)``.

    Differentiable, exact at zero (Taylor series below 1e-6 rad).
    """
    _check_last(rvec, 3, "rvec")
    theta2 = (rvec * rvec).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    theta = theta2.clamp_min(1e-24).sqrt()
    small = theta2 < 1e-12
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    x, y, z = rvec.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*rvec.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=rvec.dtype, device=rvec.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def rotation_to_rodrigues(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` to rotation vectors ``(..., 3)``.

    Robust near 0 and near pi (uses the symmetric part there).
    """
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {tuple(R.shape)}")
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    w = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    # the angle from atan2(sin, cos): acos alone loses precision near 0 and pi
    sin = 0.5 * (w * w).sum(-1).clamp_min(1e-30).sqrt()  # |w| = 2 sin(theta)
    cos = (tr - 1.0) / 2.0
    theta = torch.atan2(sin, cos)
    generic = w * (theta / (2.0 * sin))[..., None]
    small = w * (0.5 + theta**2 / 12.0)[..., None]
    # near pi: (R + R^T) / 2 = cos I + (1 - cos) a a^T, so a a^T = (S - cos I) / (1 - cos)
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    S = (R + R.transpose(-1, -2)) / 2.0
    B = (S - cos[..., None, None] * eye) / (1.0 - cos).clamp_min(1e-12)[..., None, None]
    diag = torch.diagonal(B, dim1=-2, dim2=-1)
    idx = diag.argmax(-1)
    col = torch.gather(B, -1, idx[..., None, None].expand(*B.shape[:-1], 1))[..., 0]
    axis = col / col.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    # fix the sign with the antisymmetric part when it is informative
    sign = torch.where((axis * w).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    near_pi = axis * sign * theta[..., None]
    out = torch.where((theta < 1e-4)[..., None], small, generic)
    # the direction of w is noisy once sin(theta) is small: use the symmetric part from 3 rad on
    return torch.where((theta > 3.0)[..., None], near_pi, out)


def distort(xy: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """Apply OpenCV radial-tangential distortion to normalised points.

    Args:
        xy: normalised coordinates ``(..., V, 2)``.
        dist: ``(V, 5)`` as ``(k1, k2, p1, p2, k3)``.
    """
    x, y = xy[..., 0], xy[..., 1]
    k1, k2, p1, p2, k3 = dist.unbind(-1)
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return torch.stack([xd, yd], -1)


def undistort(xyd: torch.Tensor, dist: torch.Tensor, iterations: int = 20) -> torch.Tensor:
    """Invert :func:`distort` by fixed-point iteration (as OpenCV's ``undistortPoints``).

    Args:
        xyd: distorted normalised coordinates ``(..., V, 2)``.
        dist: ``(V, 5)``.
    """
    k1, k2, p1, p2, k3 = dist.unbind(-1)
    xy = xyd
    for _ in range(iterations):
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        xy = torch.stack([(xyd[..., 0] - dx) / radial, (xyd[..., 1] - dy) / radial], -1)
    return xy


@dataclass(frozen=True)
class Cameras:
    """``V`` calibrated cameras as tensors (see the module docstring for conventions).

    Attributes:
        K: camera matrices ``(V, 3, 3)`` (fx, skew, cx; fy, cy).
        dist: distortion ``(V, 5)``: k1, k2, p1, p2, k3.
        R: world -> camera rotations ``(V, 3, 3)``.
        t: world -> camera translations ``(V, 3)``, metres.
        size: image sizes ``(V, 2)`` as (width, height), pixels.
        names: the ``V`` camera names.
    """

    K: torch.Tensor
    dist: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    size: torch.Tensor
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        V = self.K.shape[0]
        for name, x, shape in (
            ("K", self.K, (V, 3, 3)),
            ("dist", self.dist, (V, 5)),
            ("R", self.R, (V, 3, 3)),
            ("t", self.t, (V, 3)),
            ("size", self.size, (V, 2)),
        ):
            if tuple(x.shape) != shape:
                raise ValueError(f"Cameras.{name} must have shape {shape}, got {tuple(x.shape)}")
        if len(self.names) != V:
            raise ValueError(f"Cameras needs {V} names, got {len(self.names)}")

    # ------------------------------------------------------------------ build
    @classmethod
    def create(
        cls,
        K,
        dist,
        rvec,
        t,
        size,
        names: Sequence[str] | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> "Cameras":
        """Build from array-likes: ``K (V,3,3)``, ``dist (V,4|5)``, ``rvec (V,3)``, ``t (V,3)``, ``size (V,2)``."""

        def T(x):
            return torch.as_tensor(x, dtype=dtype, device=device).clone()

        K, dist, rvec, t, size = T(K), T(dist), T(rvec), T(t), T(size)
        if dist.ndim != 2 or dist.shape[-1] not in (4, 5):
            raise ValueError(f"dist must have shape (V, 4) or (V, 5), got {tuple(dist.shape)}")
        if dist.shape[-1] == 4:
            dist = torch.cat([dist, torch.zeros_like(dist[:, :1])], -1)
        _check_last(rvec, 3, "rvec")
        V = K.shape[0]
        names = tuple(names) if names is not None else tuple(f"cam{i + 1}" for i in range(V))
        return cls(K=K, dist=dist, R=rodrigues(rvec), t=t, size=size, names=names)

    @classmethod
    def from_calibration(cls, calibs, dtype=torch.float32, device=None) -> "Cameras":
        """From a sequence of objects with ``name, matrix, distortions, rotation, translation, size``."""
        return cls.create(
            [c.matrix for c in calibs],
            [list(c.distortions) + [0.0] * (5 - len(c.distortions)) for c in calibs],
            [c.rotation for c in calibs],
            [c.translation for c in calibs],
            [c.size for c in calibs],
            names=[c.name for c in calibs],
            dtype=dtype,
            device=device,
        )

    # -------------------------------------------------------------- utilities
    def __len__(self) -> int:
        return self.K.shape[0]

    @property
    def device(self) -> torch.device:
        return self.K.device

    @property
    def dtype(self) -> torch.dtype:
        return self.K.dtype

    @property
    def rvec(self) -> torch.Tensor:
        """Rodrigues vectors ``(V, 3)``."""
        return rotation_to_rodrigues(self.R)

    @property
    def centres(self) -> torch.Tensor:
        """Camera centres in the world ``(V, 3)``: ``-R^T t``."""
        return -(self.R.transpose(-1, -2) @ self.t[..., None])[..., 0]

    def to(self, device=None, dtype=None) -> "Cameras":
        f = lambda x: x.to(device=device, dtype=dtype)  # noqa: E731
        return Cameras(f(self.K), f(self.dist), f(self.R), f(self.t), f(self.size), self.names)

    def select(self, index: Sequence[int]) -> "Cameras":
        """The cameras at ``index``, in that order."""
        i = torch.as_tensor(list(index), dtype=torch.long, device=self.device)
        return Cameras(self.K[i], self.dist[i], self.R[i], self.t[i], self.size[i], tuple(self.names[j] for j in i.tolist()))

    def scaled(self, factor: float) -> "Cameras":
        """The same cameras for images resized by ``factor`` (pixel-centre convention kept)."""
        K = self.K.clone()
        K[:, 0, 0] *= factor
        K[:, 0, 1] *= factor
        K[:, 1, 1] *= factor
        K[:, 0, 2] = (K[:, 0, 2] + 0.5) * factor - 0.5
        K[:, 1, 2] = (K[:, 1, 2] + 0.5) * factor - 0.5
        return Cameras(K, self.dist, self.R, self.t, torch.round(self.size * factor), self.names)

    # ------------------------------------------------------------- projection
    def world_to_camera(self, X: torch.Tensor) -> torch.Tensor:
        """World points ``(..., 3)`` to camera coordinates ``(..., V, 3)``."""
        _check_last(X, 3, "X")
        return torch.einsum("vij,...j->...vi", self.R, X) + self.t

    def camera_to_pixels(self, Xc: torch.Tensor, min_depth: float = 1e-3) -> torch.Tensor:
        """Camera coordinates ``(..., V, 3)`` to pixels ``(..., V, 2)``; depth clamped at ``min_depth``."""
        z = Xc[..., 2:3].clamp_min(min_depth)
        xy = distort(Xc[..., :2] / z, self.dist)
        K = self.K
        u = K[:, 0, 0] * xy[..., 0] + K[:, 0, 1] * xy[..., 1] + K[:, 0, 2]
        v = K[:, 1, 1] * xy[..., 1] + K[:, 1, 2]
        return torch.stack([u, v], -1)

    def project(self, X: torch.Tensor, min_depth: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
        """Project world points into every camera.

        Args:
            X: world points ``(..., 3)``.

        Returns:
            ``(uv, depth)``: pixels ``(..., V, 2)`` and camera-frame depth
            ``(..., V)``. Points with depth below ``min_depth`` (behind the
            camera) are projected as if at ``min_depth``; mask them with depth.
        """
        Xc = self.world_to_camera(X)
        return self.camera_to_pixels(Xc, min_depth), Xc[..., 2]

    def pixels_to_normalised(self, uv: torch.Tensor) -> torch.Tensor:
        """Pixels ``(..., V, 2)`` to undistorted normalised coordinates ``(..., V, 2)``."""
        _check_last(uv, 2, "uv")
        K = self.K
        y = (uv[..., 1] - K[:, 1, 2]) / K[:, 1, 1]
        x = (uv[..., 0] - K[:, 0, 2] - K[:, 0, 1] * y) / K[:, 0, 0]
        return undistort(torch.stack([x, y], -1), self.dist)

    def rays(self, uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pixels ``(..., V, 2)`` to world rays: origins ``(V, 3)`` and unit directions ``(..., V, 3)``."""
        xy = self.pixels_to_normalised(uv)
        d_cam = torch.cat([xy, torch.ones_like(xy[..., :1])], -1)
        d = torch.einsum("vji,...vj->...vi", self.R, d_cam)  # R^T d
        return self.centres, d / d.norm(dim=-1, keepdim=True)


def floor_bounds(cameras: Cameras, margin: float = 0.3) -> tuple[float, float, float, float]:
    """The floor area the cameras watch, ``(x0, x1, y0, y1)``: the box of their ground positions, shrunk by ``margin``.

    Falls back to 3 m around the cameras' centroid when the box is degenerate
    (narrower than 0.5 m: cameras in a row, or one camera).
    """
    c = cameras.centres[:, :2].double()
    lo, hi = c.min(0).values + margin, c.max(0).values - margin
    if bool(((hi - lo) < 0.5).any()):
        mid = c.mean(0)
        lo, hi = mid - 3.0, mid + 3.0
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])
