"""Ray-primitive intersections in torch, batched over rays ``N`` and primitives ``M``.

Rays share one origin ``o (3,)`` (a camera centre) and have unit directions
``d (N, 3)``; ``t`` is the distance along the ray, ``inf`` for a miss. The
round cone (a tapered capsule: two spheres joined by their tangent cone) is
Inigo Quilez's analytic intersection.
"""

from __future__ import annotations

import torch

__all__ = ["round_cones_t", "round_cone_normals", "spheres_t", "boxes_t", "room_exit_t", "hash2", "value_noise"]

INF = float("inf")


def round_cones_t(o: torch.Tensor, d: torch.Tensor, a: torch.Tensor, b: torch.Tensor, ra: torch.Tensor, rb: torch.Tensor) -> torch.Tensor:
    """Distances ``(N, M)`` from ``o (3,)`` along ``d (N, 3)`` to round cones ``a, b (M, 3)``, ``ra, rb (M,)``."""
    ba = b - a
    oa = o - a  # (M, 3)
    ob = o - b
    rr = ra - rb
    m0 = (ba * ba).sum(-1)
    m1 = (ba * oa).sum(-1)
    m5 = (oa * oa).sum(-1)
    m7 = (ob * ob).sum(-1)
    m2 = d @ ba.T  # (N, M)
    m3 = d @ oa.T
    m6 = d @ ob.T
    d2 = m0 - rr * rr
    k2 = d2 - m2 * m2
    k1 = d2 * m3 - m1 * m2 + m2 * (rr * ra)
    k0 = d2 * m5 - m1 * m1 + m1 * (2 * rr * ra) - m0 * ra * ra
    h = k1 * k1 - k0 * k2
    k2s = torch.where(k2.abs() < 1e-12, torch.full_like(k2, 1e-12), k2)
    tb = (-h.clamp_min(0).sqrt() - k1) / k2s
    y = m1 - ra * rr + tb * m2
    body = (h >= 0) & (y > 0) & (y < d2) & (tb > 0)
    h1 = m3 * m3 - m5 + ra * ra
    h2 = m6 * m6 - m7 + rb * rb
    t1 = torch.where(h1 > 0, -m3 - h1.clamp_min(0).sqrt(), INF)
    t2 = torch.where(h2 > 0, -m6 - h2.clamp_min(0).sqrt(), INF)
    tc = torch.minimum(t1, t2)
    t = torch.where(body, tb, tc)
    return torch.where(t > 0, t, INF)


def round_cone_normals(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor, ra: torch.Tensor, rb: torch.Tensor) -> torch.Tensor:
    """Outward unit normals ``(N, 3)`` at surface points ``p (N, 3)`` of round cones ``a, b (N, 3)``, ``ra, rb (N,)``."""
    ba = b - a
    rr = ra - rb
    d2 = (ba * ba).sum(-1) - rr * rr
    pa = p - a
    y = (ba * pa).sum(-1) - ra * rr
    body = (y > 0) & (y < d2)
    n_body = d2[:, None] * pa - ba * y[:, None]
    n = torch.where(body[:, None], n_body, torch.where((y <= 0)[:, None], pa, p - b))
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def spheres_t(o: torch.Tensor, d: torch.Tensor, c: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Distances ``(N, S)`` to spheres ``c (S, 3)``, ``r (S,)``."""
    oc = o - c
    bq = d @ oc.T  # (N, S)
    cq = (oc * oc).sum(-1) - r * r
    disc = bq * bq - cq
    t = -bq - disc.clamp_min(0).sqrt()
    return torch.where((disc > 0) & (t > 0), t, INF)


def boxes_t(o: torch.Tensor, d: torch.Tensor, centre: torch.Tensor, half: torch.Tensor, yaw: torch.Tensor):
    """Ray entry into yawed boxes: distances ``(N, B)``, the box-local normal axis ``(N, B)`` (0, 1, 2) and its sign.

    Boxes: ``centre (B, 3)``, half extents ``half (B, 3)`` along their own axes,
    ``yaw (B,)`` about +z. Rays starting inside a box get ``inf``.
    """
    c, s = torch.cos(yaw), torch.sin(yaw)
    # world -> box: rotate by -yaw
    ox, oy, oz = (o - centre).unbind(-1)  # (B,)
    lo = torch.stack([c * ox + s * oy, -s * ox + c * oy, oz], -1)  # (B, 3)
    dx, dy, dz = d[:, None, 0], d[:, None, 1], d[:, None, 2]
    ld = torch.stack([c * dx + s * dy, -s * dx + c * dy, dz.expand(-1, centre.shape[0])], -1)  # (N, B, 3)
    ld = torch.where(ld.abs() < 1e-12, torch.full_like(ld, 1e-12), ld)
    inv = 1.0 / ld
    t1 = (-half - lo) * inv
    t2 = (half - lo) * inv
    tmin3 = torch.minimum(t1, t2)
    tmax3 = torch.maximum(t1, t2)
    tmin, axis = tmin3.max(-1)
    tmax = tmax3.min(-1).values
    hit = (tmax >= tmin) & (tmin > 0)
    sign = -torch.sign(torch.gather(ld, -1, axis[..., None])[..., 0])
    return torch.where(hit, tmin, INF), axis, sign


def room_exit_t(o: torch.Tensor, d: torch.Tensor, size: torch.Tensor):
    """Where rays from inside the room box ``[0, size]`` leave it: distances ``(N,)`` and surface ids ``(N,)``.

    Surface ids: 0 floor, 1 ceiling, 2 wall x = 0, 3 wall x = size_x, 4 wall y = 0, 5 wall y = size_y.
    """
    dd = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    bound = torch.where(dd > 0, size, torch.zeros_like(size))
    t3 = (bound - o) / dd  # (N, 3)
    t, axis = t3.min(-1)
    pos = torch.gather(dd, -1, axis[:, None])[:, 0] > 0
    # axis 0 -> walls 2/3, axis 1 -> walls 4/5, axis 2 -> floor 0 / ceiling 1
    sid = torch.where(axis == 2, pos.long(), torch.where(axis == 0, 2 + pos.long(), 4 + pos.long()))
    return t, sid


# ----------------------------------------------------------------------------- procedural noise
def hash2(ix: torch.Tensor, iy: torch.Tensor, seed: int = 0) -> torch.Tensor:
    """A deterministic hash of integer lattice points to floats in [0, 1)."""
    h = ix.long() * 374761393 + iy.long() * 668265263 + (seed * 1442695041 + 12345)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).float() / 16777216.0


def value_noise(x: torch.Tensor, y: torch.Tensor, seed: int = 0, octaves: int = 1) -> torch.Tensor:
    """Smooth value noise in [0, 1) (fractal with ``octaves`` > 1)."""
    total = torch.zeros_like(x)
    amp, norm = 1.0, 0.0
    for k in range(octaves):
        ix, iy = torch.floor(x), torch.floor(y)
        fx, fy = x - ix, y - iy
        fx = fx * fx * (3 - 2 * fx)
        fy = fy * fy * (3 - 2 * fy)
        s = seed + 101 * k
        v00, v10 = hash2(ix, iy, s), hash2(ix + 1, iy, s)
        v01, v11 = hash2(ix, iy + 1, s), hash2(ix + 1, iy + 1, s)
        v = (v00 * (1 - fx) + v10 * fx) * (1 - fy) + (v01 * (1 - fx) + v11 * fx) * fy
        total = total + amp * v
        norm += amp
        amp *= 0.5
        x, y = x * 2.03, y * 2.03
    return total / norm
