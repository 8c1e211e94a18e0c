"""The static room: walls, floor, ceiling and furniture boxes, ray cast once per camera.

Procedural textures (no image files): oak floor planks, painted walls with a
skirting board, a tiled splashback, a window, a door and pictures; furniture
drawn by style (wardrobe, bookcase, table, sofa, box). Everything is a
deterministic function of the hit point, so the room is the same whatever the
scene's seed. Colours are 0-255 floats, shaded with an ambient plus one
directional light.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

from .config import ObstacleConfig, RenderConfig
from .raycast import INF, boxes_t, hash2, room_exit_t, value_noise

__all__ = ["StaticView", "render_static", "STYLES"]

STYLES = ("wardrobe", "bookcase", "table", "sofa", "box")
FLOOR, CEILING = 0, 1
OBSTACLE0 = 10  # surface id of obstacle k is OBSTACLE0 + k


@dataclass(frozen=True)
class StaticView:
    """One camera's empty room: ``colour (H, W, 3)``, ray ``depth (H, W)`` to the first surface,
    ``obstacle_depth (H, W)`` to the first obstacle (``inf`` where none), ``surface (H, W)`` ids."""

    colour: torch.Tensor
    depth: torch.Tensor
    obstacle_depth: torch.Tensor
    surface: torch.Tensor


def _c(rgb) -> torch.Tensor:
    return torch.tensor(rgb, dtype=torch.float32)


def _frac(x: torch.Tensor) -> torch.Tensor:
    return x - torch.floor(x)


def _rect(u, w, u0, u1, w0, w1):
    return (u >= u0) & (u <= u1) & (w >= w0) & (w <= w1)


def _floor_albedo(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    pw, pl = 0.16, 1.3  # plank width and length
    row = torch.floor(y / pw)
    xx = x + hash2(row, row * 0 + 7, 1) * pl
    col = torch.floor(xx / pl)
    tone = 0.82 + 0.3 * hash2(row, col, 3)
    grain = 0.86 + 0.2 * value_noise(xx * 1.7, _frac(y / pw) * 9 + row * 13.0, 5, 3)
    seam = (_frac(y / pw) < 0.035) | (_frac(xx / pl) < 0.004)
    k = tone * grain * torch.where(seam, 0.5, 1.0)
    return _c([152.0, 110.0, 72.0]) * k[:, None]


def _wall_albedo(sid: int, u: torch.Tensor, w: torch.Tensor, size: Sequence[float]) -> torch.Tensor:
    """Wall ``sid`` at horizontal coordinate ``u`` (along the wall) and height ``w``."""
    paint = {2: [205.0, 198.0, 184.0], 3: [188.0, 198.0, 182.0], 4: [203.0, 196.0, 178.0], 5: [182.0, 192.0, 202.0]}[sid]
    n = 0.95 + 0.07 * value_noise(u * 3.0, w * 3.0, 10 + sid, 3)
    col = _c(paint) * n[:, None]
    X, Y, _ = size
    if sid == 4:  # south wall: tiled splashback
        tile = _rect(u, w, 1.2, X - 1.2, 0.1, 1.2)
        tu, tw = _frac(u / 0.2), _frac(w / 0.2)
        grout = (tu < 0.04) | (tw < 0.04)
        ttone = 0.93 + 0.1 * hash2(torch.floor(u / 0.2), torch.floor(w / 0.2), 21)
        tcol = torch.where(grout[:, None], _c([150.0, 150.0, 144.0]), _c([226.0, 232.0, 230.0]) * ttone[:, None])
        col = torch.where(tile[:, None], tcol, col)
    if sid == 5:  # north wall: a door and a poster
        d0, d1 = X - 2.3, X - 1.4
        frame = _rect(u, w, d0 - 0.06, d1 + 0.06, 0.0, 2.11)
        door = _rect(u, w, d0, d1, 0.0, 2.05)
        dn = 0.88 + 0.18 * value_noise(u * 30.0, w * 1.5, 31, 2)
        panel = _rect(u, w, d0 + 0.1, d1 - 0.1, 0.15, 0.95) | _rect(u, w, d0 + 0.1, d1 - 0.1, 1.1, 1.9)
        edge = panel & ~(_rect(u, w, d0 + 0.12, d1 - 0.12, 0.17, 0.93) | _rect(u, w, d0 + 0.12, d1 - 0.12, 1.12, 1.88))
        dcol = _c([132.0, 94.0, 60.0]) * (dn * torch.where(edge, 0.7, 1.0))[:, None]
        knob = _rect(u, w, d0 + 0.06, d0 + 0.1, 0.98, 1.04)
        dcol = torch.where(knob[:, None], _c([210.0, 200.0, 170.0]), dcol)
        col = torch.where(frame[:, None], _c([236.0, 234.0, 228.0]), col)
        col = torch.where(door[:, None], dcol, col)
        poster = _rect(u, w, 1.5, 2.4, 1.25, 1.95)
        pframe = _rect(u, w, 1.47, 2.43, 1.22, 1.98)
        cell = hash2(torch.floor(u / 0.15), torch.floor(w / 0.12), 41)
        pal = torch.stack([_c([220.0, 80.0, 60.0]), _c([240.0, 200.0, 80.0]), _c([60.0, 110.0, 170.0]), _c([235.0, 235.0, 225.0])])
        pcol = pal[(cell * 4).long().clamp(0, 3)]
        col = torch.where(pframe[:, None], _c([40.0, 40.0, 40.0]), col)
        col = torch.where(poster[:, None], pcol, col)
    if sid == 2:  # west wall: a window
        y0, y1 = Y / 2 - 0.7, Y / 2 + 0.7
        outer = _rect(u, w, y0 - 0.06, y1 + 0.06, 0.89, 2.11)
        glass = _rect(u, w, y0, y1, 0.95, 2.05) & ((u - Y / 2).abs() > 0.03)
        sky = _c([200.0, 220.0, 242.0]) * (0.93 + 0.07 * (w - 0.95))[:, None]
        trees = (w < 1.2 + 0.25 * value_noise(u * 4.0, u * 0.0, 51, 2)) & glass
        gcol = torch.where(trees[:, None], _c([90.0, 130.0, 80.0]) * (0.8 + 0.3 * value_noise(u * 20, w * 20, 52))[:, None], sky)
        col = torch.where(outer[:, None], _c([240.0, 240.0, 236.0]), col)
        col = torch.where(glass[:, None], gcol, col)
    if sid == 3:  # east wall: a framed picture and a light switch
        pic = _rect(u, w, Y / 2 - 0.4, Y / 2 + 0.4, 1.3, 1.85)
        pframe = _rect(u, w, Y / 2 - 0.45, Y / 2 + 0.45, 1.25, 1.9)
        land = torch.where(
            (w < 1.5 + 0.08 * torch.sin(u * 9.0))[:, None], _c([100.0, 140.0, 70.0]), _c([120.0, 170.0, 220.0])
        )
        col = torch.where(pframe[:, None], _c([95.0, 70.0, 45.0]), col)
        col = torch.where(pic[:, None], land, col)
        switch = _rect(u, w, 1.0, 1.08, 1.05, 1.15)
        col = torch.where(switch[:, None], _c([245.0, 245.0, 240.0]), col)
    skirting = w < 0.09
    line = (w >= 0.09) & (w < 0.1)
    col = torch.where(skirting[:, None], _c([236.0, 233.0, 226.0]), col)
    col = torch.where(line[:, None], _c([120.0, 115.0, 105.0]), col)
    return col


def _obstacle_albedo(style: str, lp: torch.Tensor, axis: torch.Tensor, sign: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Albedo at box-local hit points ``lp (N, 3)`` on faces ``axis, sign (N,)`` of a box of half extents ``half (3,)``."""
    hx, hy, hz = half.tolist()
    lx, ly, lz = lp.unbind(-1)
    w = lz + hz  # height above the floor
    u = torch.where(axis == 0, ly, lx)  # horizontal coordinate on side faces
    front = (axis == 1) & (sign < 0)  # the -y face is the front
    top = (axis == 2) & (sign > 0)
    n = lp.shape[0]
    if style == "wardrobe":
        grain = 0.85 + 0.22 * value_noise(u * 45.0, w * 1.2, 61, 3)
        col = _c([128.0, 86.0, 54.0]) * grain[:, None]
        seam = front & ((lx.abs() < 0.006) | (lx.abs() > hx - 0.015) | (w > 2 * hz - 0.015) | ((w - 0.1).abs() < 0.006))
        handle = front & (lx.abs() > 0.03) & (lx.abs() < 0.05) & (w > 0.95) & (w < 1.2)
        col = torch.where(seam[:, None], col * 0.45, col)
        col = torch.where(handle[:, None], _c([205.0, 205.0, 200.0]), col)
        col = torch.where((w < 0.1)[:, None] & ~top[:, None], col * 0.7, col)
        return col
    if style == "bookcase":
        wood = _c([110.0, 76.0, 48.0]) * (0.88 + 0.2 * value_noise(u * 40.0, w * 1.5, 71, 2))[:, None]
        pitch = 0.4
        shelf_i = torch.floor(w / pitch)
        sw = _frac(w / pitch) * pitch  # height above the shelf board
        board = (sw < 0.025) | (w > 2 * hz - 0.03) | (lx.abs() > hx - 0.025)
        k = torch.floor(lx / 0.034 + hash2(shelf_i, shelf_i, 72) * 7)
        hb = hash2(k, shelf_i, 73)
        book_h = 0.2 + 0.13 * hash2(k, shelf_i, 74)
        pal = torch.stack(
            [_c(c) for c in ([170.0, 40.0, 40.0], [40.0, 80.0, 150.0], [220.0, 190.0, 90.0], [50.0, 120.0, 70.0], [230.0, 225.0, 210.0], [90.0, 50.0, 100.0])]
        )
        book = pal[(hb * 6).long().clamp(0, 5)] * (0.85 + 0.15 * hash2(k, k, 75))[:, None]
        inner = torch.where((sw < book_h)[:, None] & (hb > 0.08)[:, None], book, _c([55.0, 40.0, 30.0]))
        col = torch.where((front & ~board)[:, None], inner, wood)
        return col
    if style == "table":
        grain = 0.88 + 0.18 * value_noise(lx * 1.5, ly * 40.0, 81, 3)
        col = torch.where(top[:, None], _c([184.0, 144.0, 98.0]) * grain[:, None], _c([162.0, 122.0, 82.0]) * grain[:, None])
        drawer = ~top & ((w - (2 * hz - 0.14)).abs() < 0.005)
        col = torch.where(drawer[:, None], col * 0.5, col)
        return col
    if style == "sofa":
        fabric = 0.9 + 0.12 * hash2(torch.floor(u / 0.006), torch.floor(w / 0.006), 91) + 0.05 * value_noise(u * 6, w * 6, 92)
        col = _c([92.0, 108.0, 140.0]) * fabric[:, None]
        seat = (~top) & ((w - 0.42).abs() < 0.008)
        cushions = front & (_frac((lx + hx) / (2 * hx / 3) + 1e-3) < 0.008) & (w > 0.42)
        col = torch.where((seat | cushions)[:, None], col * 0.55, col)
        col = torch.where((w < 0.08)[:, None], _c([50.0, 40.0, 35.0]), col)
        return col
    if style == "box":
        return _c([182.0, 150.0, 108.0]) * (0.92 + 0.12 * value_noise(u * 8, w * 8, 95))[:, None].expand(n, 3)
    raise ValueError(f"unknown obstacle style {style!r}; known: {', '.join(STYLES)}")


def _shade(normal: torch.Tensor, render: RenderConfig) -> torch.Tensor:
    L = torch.tensor(render.light, dtype=torch.float32)
    L = L / L.norm()
    return render.ambient + render.diffuse * (normal @ L).clamp_min(0)


def render_static(
    origin: torch.Tensor,
    dirs: torch.Tensor,
    room_size: Sequence[float],
    obstacles: Sequence[ObstacleConfig],
    render: RenderConfig,
    chunk: int = 1 << 16,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ray cast the empty room for rays from ``origin (3,)`` along ``dirs (N, 3)``.

    Returns ``colour (N, 3)``, ``depth (N,)``, ``obstacle_depth (N,)``, ``surface (N,)``.
    """
    outs = [_render_chunk(origin, dirs[i : i + chunk], room_size, obstacles, render) for i in range(0, dirs.shape[0], chunk)]
    return tuple(torch.cat(x) for x in zip(*outs))  # type: ignore[return-value]


def _render_chunk(origin, d, room_size, obstacles, render):
    size = torch.tensor(room_size, dtype=torch.float32)
    t, sid = room_exit_t(origin, d, size)
    n = d.shape[0]
    normal = torch.zeros(n, 3)
    t_obst = torch.full((n,), INF)
    b_axis = torch.zeros(n, dtype=torch.long)
    b_sign = torch.zeros(n)
    if obstacles:
        centre = torch.tensor([o.center for o in obstacles], dtype=torch.float32)
        half = torch.tensor([o.size for o in obstacles], dtype=torch.float32) / 2
        yaw = torch.tensor([o.yaw for o in obstacles], dtype=torch.float32)
        tb, axis, sign = boxes_t(origin, d, centre, half, yaw)
        t_obst, k = tb.min(-1)
        b_axis = torch.gather(axis, 1, k[:, None])[:, 0]
        b_sign = torch.gather(sign, 1, k[:, None])[:, 0]
        use = t_obst < t
        t = torch.where(use, t_obst, t)
        sid = torch.where(use, OBSTACLE0 + k, sid)
    p = origin + t[:, None] * d
    col = torch.zeros(n, 3)
    # floor and ceiling
    m = sid == FLOOR
    if m.any():
        col[m] = _floor_albedo(p[m, 0], p[m, 1])
        normal[m] = torch.tensor([0.0, 0.0, 1.0])
    m = sid == CEILING
    if m.any():
        col[m] = _c([236.0, 236.0, 230.0]) * (0.96 + 0.05 * value_noise(p[m, 0] * 2, p[m, 1] * 2, 3))[:, None]
        normal[m] = torch.tensor([0.0, 0.0, -1.0])
    X, Y = float(room_size[0]), float(room_size[1])
    for s, (uidx, nrm) in {2: (1, [1.0, 0, 0]), 3: (1, [-1.0, 0, 0]), 4: (0, [0, 1.0, 0]), 5: (0, [0, -1.0, 0])}.items():
        m = sid == s
        if m.any():
            u = p[m, uidx]
            if s == 3:
                u = Y - u  # measured left to right when facing the wall
            if s == 5:
                u = X - u
            col[m] = _wall_albedo(s, u, p[m, 2], room_size)
            normal[m] = torch.tensor(nrm)
    for k, ob in enumerate(obstacles):
        m = sid == OBSTACLE0 + k
        if not m.any():
            continue
        c, s = torch.cos(torch.tensor(ob.yaw)), torch.sin(torch.tensor(ob.yaw))
        q = p[m] - torch.tensor(ob.center, dtype=torch.float32)
        lp = torch.stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]], -1)
        half = torch.tensor(ob.size, dtype=torch.float32) / 2
        col[m] = _obstacle_albedo(ob.style, lp, b_axis[m], b_sign[m], half)
        ln = torch.zeros(int(m.sum()), 3)
        ln.scatter_(1, b_axis[m][:, None], b_sign[m][:, None])
        normal[m] = torch.stack([c * ln[:, 0] - s * ln[:, 1], s * ln[:, 0] + c * ln[:, 1], ln[:, 2]], -1)
    col = col * _shade(normal, render)[:, None]
    return col, t, t_obst, sid
