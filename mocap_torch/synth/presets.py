"""Named scenes: furniture and the procedural walk's path, chosen by ``preset=<name>``.

- ``home``: a living room (wardrobe, table, sofa, bookcase); a walk with turns and one
  stop that passes behind the wardrobe for the two south cameras.
- ``occlusion``: the paper's occlusion experiment: the subject walks south past three
  tall cabinets and turns east; around the turn each cabinet hides it from one camera,
  so that three of the four cameras lose it for about 0.8 s (frames ~80-106 at 30
  fps), after which it walks on in the open for about 4 s and stands.
- ``open``: the same room empty, a walk with turns.

Room 7 x 6 m, cameras in the corners: cam1 (0, 0), cam2 (7, 0), cam3 (7, 6), cam4 (0, 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import ObstacleConfig

__all__ = ["Preset", "PRESETS", "get_preset"]


@dataclass(frozen=True)
class Preset:
    """A named scene: ``obstacles``, the walk's ``path`` waypoints ``[[x, y], ...]``, its ``stops``
    ``[[waypoint index, seconds], ...]`` and the default length in frames (at 30 fps)."""

    name: str
    description: str
    obstacles: tuple[ObstacleConfig, ...]
    path: tuple[tuple[float, float], ...]
    stops: tuple[tuple[int, float], ...] = ()
    frames: int = 300
    probe_path: tuple[tuple[float, float], ...] = ()  # a short walk through the hiding place (tests)
    probe_frames: int = 0


def _ob(center, size, yaw=0.0, style="box") -> ObstacleConfig:
    cx, cy = center
    return ObstacleConfig(center=[float(cx), float(cy), size[2] / 2], size=[float(s) for s in size], yaw=float(yaw), style=style)


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            name="home",
            description="living room: wardrobe, table, sofa, bookcase; a walk with turns and one stop, behind the wardrobe",
            obstacles=(
                _ob((3.4, 3.95), (1.4, 0.55, 2.05), 0.0, "wardrobe"),
                _ob((4.7, 2.3), (1.1, 0.75, 0.75), 0.1, "table"),
                _ob((3.0, 1.0), (2.0, 0.9, 0.85), math.pi, "sofa"),
                _ob((6.78, 3.0), (1.0, 0.4, 1.8), -math.pi / 2, "bookcase"),
            ),
            path=((5.2, 3.4), (4.8, 4.6), (2.1, 4.6), (1.7, 2.7), (3.6, 2.2)),
            stops=((3, 1.0),),
        ),
        Preset(
            name="occlusion",
            description="a turn among three tall cabinets: hidden from 3 of the 4 cameras for ~0.8 s, then 4 s in the open",
            obstacles=(
                _ob((1.69, 1.99), (0.32, 0.45, 2.2), -0.7, "bookcase"),
                _ob((1.66, 3.88), (0.37, 0.45, 2.2), 3.81, "bookcase"),
                _ob((3.81, 3.81), (0.47, 0.45, 2.2), 2.16, "wardrobe"),
            ),
            path=((3.6, 5.0), (2.4, 4.4), (2.45, 2.59), (5.4, 2.0), (4.6, 1.4)),
            stops=(),
            probe_path=((2.42, 3.75), (2.45, 2.59), (3.8, 2.33)),
            probe_frames=45,
        ),
        Preset(
            name="open",
            description="empty room, a walk with turns and one stop",
            obstacles=(),
            path=((2.2, 2.0), (4.8, 1.9), (4.7, 4.1), (2.6, 4.2), (2.7, 3.0)),
            stops=((2, 1.0),),
        ),
    )
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; an unknown name raises ``ValueError`` listing the allowed ones."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown preset {name!r}; allowed: {', '.join(PRESETS)}") from None
