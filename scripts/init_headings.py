#!/usr/bin/env python
"""Which of the search's headings was right? Each tracked on its own from the first frame (issue #13).

    python scripts/init_headings.py RUN_DIR [--frames 20]

``RUN_DIR`` is a ``mocap-track`` run folder with ground truth (an accuracy-suite run:
``outputs/suite/<label>/<scene>-<body>``). The run's config and fitted body
(``body_shape.json``) are rebuilt; then, for each of the four poses the search offers at
the first frame (``filter.init_turns``: its best, and its best a quarter turn left, a half
turn and a quarter turn right of it), a filter starts from that pose alone and tracks
``--frames`` frames. Per heading it prints:

- ``obj0``: the refined estimate's objective on the first frame (lower is better: what
  the tracker compares to pick one);
- ``obj5``, ``obj10``, ``objN``: the objective summed over the first 5, 10 and all frames;
- ``away0``: the first frame's heading error against the truth (degrees, the hip line
  seen from above), and a row of it every third frame, with ``T`` where the filter turned
  around in that frame or the next two.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

sys.path.insert(0, str(REPO / "scripts"))

import mocap_torch.filter.factored as factored  # noqa: E402
from mocap_torch.capture import read_trc  # noqa: E402
from truth_scores import rebuild  # noqa: E402  the run folder rebuilt as it ran


def hip_heading(xyz: np.ndarray, names: list[str]) -> float:
    v = xyz[names.index("LHip"), :2] - xyz[names.index("RHip"), :2]
    return math.atan2(v[1], v[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args(argv)
    cfg, capture, reduce, make_tracker = rebuild(args.run)
    truth = read_trc(Path(cfg.capture.path) / "ground_truth.trc")
    batches = list(capture.frames(start=0, stop=args.frames, masks=True, reduce=reduce))
    search = factored.initial_poses
    print(f"{'heading':>7} {'obj0':>8} {'obj5':>8} {'obj10':>8} {'objN':>8} {'away0':>6}  away every 3rd frame")
    try:
        for k in range(4):
            tracker = make_tracker()
            factored.initial_poses = lambda *a, k=k, **kw: search(*a, **kw)[k : k + 1]  # this heading alone
            objs, away = [], []
            for b in batches:
                maps = tracker.maps(b.images, b.masks, b.present, b.index)
                disp = tracker.filter.displacement()
                fr = tracker.step(b.images, b.masks, b.present, b.index)
                with torch.no_grad():
                    objs.append(float(tracker.likelihood.objective(fr.pose[None].to(tracker.body.dtype), maps, displacement=disp)[0]))
                d = hip_heading(fr.joints.numpy(), tracker.body.joint_names) - hip_heading(truth.xyz[b.index], list(truth.names))
                away.append((abs(math.remainder(d, 2 * math.pi)) * 180 / math.pi, fr.turned))
            o = np.array(objs)
            row = " ".join(f"{away[i][0]:.0f}{'T' if any(t for _, t in away[i : i + 3]) else ''}" for i in range(0, len(away), 3))
            print(f"{k:7d} {o[0]:8.2f} {o[:5].sum():8.1f} {o[:10].sum():8.1f} {o.sum():8.1f} {away[0][0]:6.0f}  {row}")
    finally:
        factored.initial_poses = search
    return 0


if __name__ == "__main__":
    sys.exit(main())
