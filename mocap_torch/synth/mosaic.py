"""A 2x2 mosaic of four cameras' images of one frame (for a quick look at a capture)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

__all__ = ["mosaic", "save_mosaic"]


def mosaic(capture_path: str | os.PathLike, frame: int = 0, labels: bool = True) -> np.ndarray:
    """The first four cameras of ``frame`` of a capture folder as one ``(2H, 2W, 3)`` uint8 image.

    Layout: cam 1 top left, cam 2 top right, cam 4 bottom left, cam 3 bottom right
    (for the synthetic rig: the room's corners as seen from above, south at the top).
    Fewer than four cameras leave black tiles.
    """
    from ..capture import load_capture

    with load_capture(capture_path) as cap:
        if not 0 <= frame < cap.n_frames:
            raise IndexError(f"frame {frame} out of range: {capture_path} has {cap.n_frames} frames")
        imgs = cap.frame(frame)  # (V, 3, H, W) float in [0, 1]
        names = list(cap.camera_names)
    arr = (imgs.clamp(0, 1) * 255 + 0.5).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    V, H, W, _ = arr.shape
    tiles = [arr[k] if k < V else np.zeros((H, W, 3), np.uint8) for k in (0, 1, 3, 2)]
    tile_names = [names[k] if k < V else "" for k in (0, 1, 3, 2)]
    out = np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0)
    if labels:
        im = Image.fromarray(out)
        draw = ImageDraw.Draw(im)
        for (r, c), name in zip([(0, 0), (0, 1), (1, 0), (1, 1)], tile_names):
            if name:
                x, y = c * W + 6, r * H + 4
                draw.rectangle([x - 3, y - 1, x + 7 * len(name) + 3, y + 12], fill=(0, 0, 0))
                draw.text((x, y), name, fill=(255, 255, 255))
        out = np.asarray(im).copy()
    return out


def save_mosaic(capture_path: str | os.PathLike, frame: int, out: str | os.PathLike) -> Path:
    """Write :func:`mosaic` as a PNG; returns its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(mosaic(capture_path, frame)).save(out, format="PNG", optimize=True)
    return out
