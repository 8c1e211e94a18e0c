#!/usr/bin/env python
"""Benchmark the observation stage, per stage and method, per frame of 4 cameras.

    python scripts/bench_observe.py [--device cpu|cuda] [--scale 0.5] [--repeats 15] [--json FILE]

Inputs: the four grey 640x480 images and masks of ``sequenceB_1`` when the shared
data folder is there (else a synthetic scene), and the same area-downsampled to
320x240. Each stage is timed on its own input at the processing resolution
(``--scale`` of the input): the best over ``--repeats`` runs of the mean of 3 calls
(the minimum, since the 2-core machines are shared and other jobs only add time;
the JSON also has the medians). The header gives the load average at the start.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mocap_torch.observe import ObservationModel, observe
from mocap_torch.observe.background import _foreground
from mocap_torch.observe.distance import _METHODS as DIST
from mocap_torch.observe.edges import _edges
from mocap_torch.observe.morphology import _clean
from mocap_torch.observe.resize import processing_size, resize_images, resize_masks
from mocap_torch.scores import native

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "sequenceB_1"


def inputs(device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, str]:
    """images, masks (4, 1, 480, 640) float as ``Capture`` gives them, a background plate, and where they came from."""
    if (DATA / "images").is_dir():
        from PIL import Image

        cams = sorted(p.name for p in (DATA / "images").iterdir())[:4]
        rd = lambda p: torch.from_numpy(np.asarray(Image.open(p).convert("L")).copy()).float()[None] / 255  # noqa: E731
        images = torch.stack([rd(DATA / "images" / c / "000000.png") for c in cams])
        masks = (torch.stack([rd(DATA / "masks" / c / "000000.png") for c in cams]) > 0.5).float()
        src = "sequenceB_1 frame 0"
    else:
        g = torch.Generator().manual_seed(0)
        images = (0.4 + 0.05 * torch.randn(4, 1, 480, 640, generator=g)).clamp(0, 1)
        masks = torch.zeros(4, 1, 480, 640)
        masks[..., 150:400, 250:350] = 1.0
        images = (images + 0.3 * masks).clamp(0, 1)
        src = "synthetic"
    # a plate: the image with the subject region replaced by a blurred copy of its surroundings
    blur = F.avg_pool2d(images, 31, 1, 15, count_include_pad=False)
    background = torch.where(masks > 0.5, blur, images)
    return images.to(device), masks.to(device), background.to(device), src


def cpu_name() -> str:
    """platform.processor(), or the model name of /proc/cpuinfo where that is empty (Linux)."""
    name = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{name or platform.machine()} ({line.split(':', 1)[1].strip()})"
    except OSError:
        pass
    return name or platform.machine()


def best_times(fns: dict, device, repeats: int) -> dict:
    """Best and median ms of each callable, over ``repeats`` interleaved rounds of 3 calls each.

    Interleaving spreads a burst of load from other jobs on the shared cores over
    all rows instead of spoiling a few consecutive ones.
    """
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    runs = {k: [] for k in fns}
    for f in fns.values():
        f()
    for _ in range(repeats):
        for k, f in fns.items():
            sync()
            t0 = time.perf_counter()
            for _ in range(3):
                f()
            sync()
            runs[k].append((time.perf_counter() - t0) / 3 * 1e3)
    return {k: (min(v), statistics.median(v)) for k, v in runs.items()}


def bench(device, scale: float, repeats: int, slow: bool) -> tuple[list[tuple[str, list[float]]], list[str], str]:
    images0, masks0, bg0, src = inputs(device)
    rows: dict[str, list[tuple[float, float]]] = {}
    sizes = []
    for factor in (1, 2):
        images = F.avg_pool2d(images0, factor) if factor > 1 else images0
        bg = F.avg_pool2d(bg0, factor) if factor > 1 else bg0
        masks = F.avg_pool2d(masks0, factor).round() if factor > 1 else masks0
        H, W = images.shape[-2:]
        (w, h), s = processing_size(W, H, scale)
        sizes.append(f"{W}x{H} -> {w}x{h}")
        img = resize_images(images, (w, h))
        bgs = resize_images(bg, (w, h))
        sil = resize_masks(masks, (w, h))
        edges = _edges(img, sil, "sobel", "near_silhouette", 0.05, 6, use_native=False)
        fg = _foreground(img, bgs, 0.1, "difference", (0.5, 0.95), 0.05)
        fns: dict = {}
        add = fns.__setitem__

        add("resize: images (area)", lambda: resize_images(images, (w, h)))
        add("resize: masks", lambda: resize_masks(masks, (w, h)))
        add("background: difference", lambda: _foreground(img, bgs, 0.1, "difference", (0.5, 0.95), 0.05))
        add("background: shadow", lambda: _foreground(img, bgs, 0.1, "shadow", (0.5, 0.95), 0.05))
        add("clean-up 3x3: slices (ours)", lambda: _clean(fg, 3))
        if device.type == "cpu" and native.available():
            add("background: difference + clean-up 3x3, C library", lambda: native.plate_silhouette_native(img, bgs, 0.1, 3))
        fgf = fg.float()

        def pool_clean(m):
            er = lambda x: -F.max_pool2d(-x, 3, 1, 1)  # noqa: E731
            di = lambda x: F.max_pool2d(x, 3, 1, 1)  # noqa: E731
            return er(di(di(er(m))))

        add("clean-up 3x3: max_pool2d", lambda: pool_clean(fgf))
        import kornia

        kern = torch.ones(3, 3, device=device)
        add("clean-up 3x3: kornia.morphology", lambda: kornia.morphology.closing(kornia.morphology.opening(fgf, kern), kern))
        for method in ("sobel", "canny"):
            for mode in ("image", "near_silhouette"):
                add(f"edges: {method}, {mode}", lambda method=method, mode=mode: _edges(img, sil, method, mode, 0.05, 6, use_native=False))
        if device.type == "cpu" and native.available():
            add("edges: sobel, near_silhouette, C library", lambda: _edges(img, sil, "sobel", "near_silhouette", 0.05, 6))
        add("edges: silhouette boundary", lambda: _edges(img, sil, "sobel", "silhouette", 0.05, 6))
        for method in DIST:
            if method == "kornia" and not slow and factor == 1 and device.type == "cpu":
                continue
            add(f"distance: {method}", lambda method=method: DIST[method](edges, 30.0))
        add("distance: fast, max 15 px", lambda: DIST["fast"](edges, 15.0))
        model = ObservationModel(scale=scale, background=bg)
        model(images)
        add("TOTAL defaults, background plate", lambda: model(images))
        add("TOTAL defaults, given masks", lambda: model(images, masks))
        add("TOTAL canny + scipy, masks", lambda: observe(images, masks, scale=scale, edge_method="canny", distance_method="scipy"))
        for k, v in best_times(fns, device, repeats).items():
            rows.setdefault(k, [(float("nan"), float("nan"))] * (factor - 1)).append(v)
    for k, v in rows.items():
        v.extend([(float("nan"), float("nan"))] * (2 - len(v)))
    rows = {k: rows[k] for k in fns}  # the stages' order
    return list(rows.items()), sizes, src


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--slow", action="store_true", help="also time kornia's distance transform at 640x480 input on CPU")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    rows, sizes, src = bench(device, args.scale, args.repeats, args.slow)
    dev = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    header = (
        f"# observation stage, ms per frame of 4 cameras (best of {args.repeats}; load average {load:.2f} at start)\n"
        f"# machine: {cpu_name()}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, device {dev}; input {src}; scale {args.scale}"
    )
    print(header)
    w = max(len(k) for k, _ in rows)
    print(f"| {'stage: method'.ljust(w)} | " + " | ".join(s.rjust(18) for s in sizes) + " |")
    print(f"|{'-' * (w + 2)}|" + "|".join("-" * 20 for _ in sizes) + "|")
    for k, v in rows:
        print(f"| {k.ljust(w)} | " + " | ".join(("n/a" if x[0] != x[0] else f"{x[0]:.2f}").rjust(18) for x in v) + " |")
    if args.json:
        out = {
            "machine": {"processor": platform.processor(), "cpu": cpu_name(), "machine": platform.machine(), "threads": torch.get_num_threads(),
                        "torch": torch.__version__, "device": dev},
            "input": src, "scale": args.scale, "repeats": args.repeats, "sizes": sizes, "load_average": load,
            "ms_per_frame_best": {k: dict(zip(sizes, [None if x[0] != x[0] else x[0] for x in v])) for k, v in rows},
            "ms_per_frame_median": {k: dict(zip(sizes, [None if x[1] != x[1] else x[1] for x in v])) for k, v in rows},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
