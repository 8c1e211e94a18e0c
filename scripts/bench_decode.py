#!/usr/bin/env python
"""Benchmark the decoding of a capture's PNG frames, by decoder.

    python scripts/bench_decode.py [--capture F1-cmu131-start | PATH] [--frames 60] [--repeats 3] [--json FILE]

The decoders are the routes of ``mocap_torch.capture.png._read_image``: the C
library's unfilter after libdeflate (the default where both are there), the
same after zlib, libspng (``pyspng``) and Pillow. For each it prints

- the time of one image, wall (best over ``--repeats`` of the mean over the
  capture's first images of every camera, the files read beforehand);
- ``Capture.frames`` over ``--frames`` frames as the decoding process of
  ``mocap-track`` streams them (one torch thread; the capture's images decoded
  at 1/2, as the default ``observe.scale=0.5`` has them), in wall time and in
  the CPU time of the process, per frame of all cameras: the decoders that
  give up Python's lock decode the prefetched frames in parallel threads.
  The block means of the decoding at 1/2 are the C library's on every route.

The capture is an accuracy-suite scene by name (generated into its cache if
missing) or a capture folder. The header names the machine and its load.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark import _suite_scene, machine  # noqa: E402

from mocap_torch.capture import Capture, png  # noqa: E402


@contextlib.contextmanager
def route(c_library: bool, libdeflate: bool, libspng: bool):
    """``png._read_image`` made to take one route: the C library (after libdeflate or zlib), libspng, or Pillow."""
    saved = png._c_unfilter, png._libdeflate, png.pyspng
    try:
        if not c_library:
            png._c_unfilter = lambda: None
        if not libdeflate:
            png._libdeflate = None
        if not libspng:
            png.pyspng = None
        yield
    finally:
        png._c_unfilter, png._libdeflate, png.pyspng = saved


def routes() -> dict[str, tuple[bool, bool, bool]]:
    """The routes this machine has, the default first."""
    out = {}
    if png._c_unfilter() is not None:
        if png._libdeflate is not None:
            out["C unfilter + libdeflate (default)"] = (True, True, False)
        out["C unfilter + zlib"] = (True, False, False)
    if png.pyspng is not None:
        out["libspng"] = (False, False, True)
    out["Pillow"] = (False, False, False)
    return out


def per_image(paths: list[Path], size: tuple[int, int], repeats: int) -> float:
    """ms per image: the best over ``repeats`` of the mean over ``paths`` (read from the page cache)."""
    for p in paths:
        p.read_bytes()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for p in paths:
            png._read_image(p, size, "image")
        best = min(best, (time.perf_counter() - t0) / len(paths))
    return 1e3 * best


def per_frame(cap: Capture, frames: int, reduce: int) -> tuple[float, float]:
    """ms per frame (all cameras) of ``cap.frames``, wall and the process's CPU time."""
    t0, c0, n = time.perf_counter(), time.process_time(), 0
    for _ in cap.frames(start=0, stop=frames, masks=True, reduce=reduce):
        n += 1
    return 1e3 * (time.perf_counter() - t0) / n, 1e3 * (time.process_time() - c0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--capture", default="F1-cmu131-start", help="accuracy-suite scene or capture folder (default F1-cmu131-start)")
    ap.add_argument("--frames", type=int, default=60, help="frames streamed by Capture.frames (default 60)")
    ap.add_argument("--images", type=int, default=8, help="images of each camera timed one by one (default 8)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reduce", type=int, default=2, help="decoded at 1/k, as mocap-track's observe.scale=1/k has them (default 2)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()

    torch.set_num_threads(1)  # as the decoding process runs
    folder = Path(args.capture) if Path(args.capture).is_dir() else _suite_scene(args.capture)
    cap = Capture(folder, validate_images=False)
    paths = [p for cam in sorted((folder / "images").iterdir()) for p in sorted(cam.glob("*.png"))[: args.images]]
    if not paths:
        raise SystemExit(f"bench_decode: {folder} has no PNG frames under images/")
    size = png._png_size(paths[0], "image")
    m = machine()
    print(f"# PNG decoding, {folder.name}: {len(cap.camera_names)} cameras {size[0]}x{size[1]}; {m['cpu']}, {m['cores']} cores, load {m['load_average']:.2f}")
    print(f"{'decoder':36s} {'ms an image':>12s} {'ms a frame, wall':>17s} {'CPU':>7s}")
    rows = []
    for name, flags in routes().items():
        with route(*flags):
            image_ms = per_image(paths, size, args.repeats)
        rows.append({"decoder": name, "ms_per_image": image_ms})
    # the streams after all the single images: timed after a stream, the images of the routes that came next took
    # 1-2 ms less each (the process's memory warmed), which made them look as fast as the default
    for row, flags in zip(rows, routes().values()):
        with route(*flags):
            runs = [per_frame(cap, args.frames, args.reduce) for _ in range(args.repeats)]
        wall, cpu = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
        row.update({"ms_per_frame_wall": wall, "ms_per_frame_cpu": cpu, "runs": runs})
        print(f"{row['decoder']:36s} {row['ms_per_image']:12.2f} {wall:17.1f} {cpu:7.1f}")
    cap.close()
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": m, "capture": str(folder), "frames": args.frames, "reduce": args.reduce, "decoders": rows}, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
