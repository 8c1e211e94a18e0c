"""Cached synthetic scenes: generated on first use under ``cache_dir() / "scenes"``.

A scene's folder name carries a hash of its whole config and of the generator
version, so a changed config or generator never reuses a stale scene. The
folder is written under a temporary name and renamed into place; a lock file
makes concurrent processes asking for the same scene wait for the first one
instead of generating it twice.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Any

from ..paths import cache_dir
from .config import to_config
from .generate import config_hash, generate_with_summary
from .presets import get_preset

__all__ = ["DEFAULT_PRESET", "scene_name", "cached_scene", "default_scene", "clear_cache"]

DEFAULT_PRESET = "home"


def scene_name(cfg) -> str:
    """``<preset>-<frames>f-s<seed>[-<bvh stem>]-<hash>``: the cache folder name of a config."""
    bvh = f"-{re.sub(r'[^A-Za-z0-9_]+', '_', Path(cfg.motion.bvh).stem)}" if cfg.motion.bvh else ""
    frames = f"{cfg.frames}f" if cfg.frames is not None else "all"
    return f"{cfg.preset}-{frames}-s{cfg.seed}{bvh}-{config_hash(cfg)[:12]}"


class _Lock:
    """An exclusive ``flock`` on a file (a no-op where fcntl is missing)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None

    def __enter__(self) -> "_Lock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_EX)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            try:
                import fcntl

                fcntl.flock(self.fd, fcntl.LOCK_UN)
            except ImportError:  # pragma: no cover
                pass
            os.close(self.fd)
            self.fd = None


def cached_scene(preset: str = DEFAULT_PRESET, frames: int | None = None, seed: int = 0, cfg: Any = None, progress: bool = False, **overrides) -> Path:
    """The capture folder of a synthetic scene, generated on first use and cached.

    Args:
        preset: ``home``, ``occlusion`` or ``open``.
        frames: length (None: the preset's, 300 at 30 fps; for a BVH the whole file).
        seed: the noise / flicker / gait-variation seed.
        cfg: an optional base config (SynthConfig, mapping, DictConfig).
        overrides: any other config fields, nested or dotted (``width=320, height=240``,
            ``masks=True``, ``body={"girth": 1.2}``, ``**{"walk.speed": 1.3}``).

    Returns:
        ``cache_dir() / "scenes" / <preset>-<frames>-s<seed>-<hash>``.
    """
    c = to_config(cfg, preset=preset, frames=frames, seed=seed, **overrides)
    c = to_config(c, out=None, overwrite=False)
    if c.frames is None and not c.motion.bvh:  # the same scene as asking for the preset's length
        c = to_config(c, frames=int(round(get_preset(c.preset).frames * c.fps / 30.0)))
    root = cache_dir() / "scenes"
    path = root / scene_name(c)
    if path.is_dir():
        return path
    with _Lock(root / f".{path.name}.lock"):
        if path.is_dir():  # made by another process while we waited
            return path
        generate_with_summary(c, path, progress=progress)
    try:
        (root / f".{path.name}.lock").unlink()
    except OSError:
        pass
    return path


def default_scene(frames: int | None = None) -> Path:
    """The embedded default scene: preset ``home``, a 10 s walk (300 frames at 30 fps) among
    furniture with at least one occlusion interval, 4 cameras at 640x480; ``frames`` shortens it."""
    return cached_scene(preset=DEFAULT_PRESET, frames=frames, seed=0)


def clear_cache() -> None:
    """Remove every cached scene."""
    shutil.rmtree(cache_dir() / "scenes", ignore_errors=True)
