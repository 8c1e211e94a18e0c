#!/usr/bin/env python
"""Draw the observation stage of one frame: image / silhouette / edges / distance map, one row per camera.

    python scripts/draw_observations.py CAPTURE --frame 0 --out FILE.png [--scale 0.5] [--edges near_silhouette] ...

Uses the capture's masks when it has them, else its background plate, else a
temporal-median background estimated from the frames.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from mocap_torch.observe import DISTANCE_METHODS, EDGE_METHODS, EDGE_MODES, ObservationModel, estimate_background


def _load_png_folder(path: Path, i: int):
    """Fallback reader of ``images/<cam>/NNNNNN.png`` (+ ``masks/``, ``background/``) without mocap_torch.capture."""
    from PIL import Image

    cams = sorted(p.name for p in (path / "images").iterdir() if p.is_dir())

    def read(p: Path) -> torch.Tensor:
        a = np.asarray(Image.open(p))
        a = a[..., None] if a.ndim == 2 else a[..., :3]
        return torch.from_numpy(a.copy()).permute(2, 0, 1).float() / 255.0

    images = torch.stack([read(path / "images" / c / f"{i:06d}.png") for c in cams])
    mpaths = [path / "masks" / c / f"{i:06d}.png" for c in cams]
    masks = torch.stack([read(p)[:1] for p in mpaths]) if all(p.exists() for p in mpaths) else None
    bpaths = [path / "background" / f"{c}.png" for c in cams]
    background = torch.stack([read(p) for p in bpaths]) if all(p.exists() for p in bpaths) else None
    return cams, images, masks, background, None


def load(path: Path, i: int):
    try:
        from mocap_torch.capture import load_capture
    except ImportError:
        return _load_png_folder(path, i)
    cap = load_capture(path)
    return list(cap.camera_names), cap.frame(i), cap.mask(i), cap.background(), cap


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("capture", type=Path)
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--edge-method", choices=EDGE_METHODS, default="sobel")
    ap.add_argument("--edges", choices=EDGE_MODES, default="near_silhouette")
    ap.add_argument("--distance-method", choices=DISTANCE_METHODS, default="fast")
    ap.add_argument("--max-distance", type=float, default=30.0)
    ap.add_argument("--clean-masks", action="store_true", help="apply the morphological clean-up to given masks too")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, images, masks, background, cap = load(args.capture, args.frame)
    if masks is None and background is None:
        if cap is None:
            raise SystemExit(f"{args.capture} has neither masks nor a background plate")
        background = estimate_background(cap.frames())
    model = ObservationModel(
        scale=args.scale,
        edge_method=args.edge_method,
        edges=args.edges,
        distance_method=args.distance_method,
        max_distance=args.max_distance,
        background=background,
        clean_masks=args.clean_masks,
    )
    obs = model(images, masks)
    V = images.shape[0]
    fig, axes = plt.subplots(V, 4, figsize=(4 * 3.2, V * 2.5), squeeze=False)
    source = "masks" if masks is not None else "background subtraction"
    titles = ["image", f"silhouette ({source})", f"edges ({args.edge_method}, {args.edges})",
              f"distance ({args.distance_method}, max {args.max_distance:g} px)"]
    for v in range(V):
        img = images[v].permute(1, 2, 0).cpu().numpy()
        panels = [img[..., 0] if img.shape[-1] == 1 else img, obs.silhouette[v, 0].cpu().numpy(),
                  obs.edges[v, 0].cpu().numpy(), obs.distance[v, 0].cpu().numpy()]
        for c, p in enumerate(panels):
            ax = axes[v, c]
            kw = dict(cmap="viridis", vmin=0, vmax=args.max_distance) if c == 3 else dict(cmap="gray", vmin=0, vmax=1)
            im = ax.imshow(p, interpolation="nearest", **kw)
            ax.set_xticks([]), ax.set_yticks([])
            if v == 0:
                ax.set_title(titles[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(names[v] if v < len(names) else f"cam{v + 1}")
            if c == 3:
                fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02)
    w, h = obs.size
    fig.suptitle(f"{args.capture.name}, frame {args.frame}: processing {w}x{h} (scale {obs.scale:g})", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
