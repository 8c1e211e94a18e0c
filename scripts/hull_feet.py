#!/usr/bin/env python
"""Where the images put the feet: the visual hull near the floor against the truth and the estimate (issue #13).

    python scripts/hull_feet.py RUN_DIR [--every 6]

``RUN_DIR`` is a ``mocap-track`` run folder with ground truth (an accuracy-suite
run: ``outputs/suite/<label>/<scene>-<body>``). For every ``--every``-th frame it
builds the frame's maps as the run did and takes the hull's points near the
floor around the estimate's pelvis, on the grid the filter's leg candidates use
(``FactoredFilter.HULL_BOX``, :func:`mocap_torch.observe.hull.hull_points`), and prints:

- ``hull``: the distance (cm) from each true ankle to the nearest hull point;
- ``est``: the estimate's ankle errors (cm);
- ``trunk``: the angle (degrees, modulo 180) between the long axis of the hull's
  horizontal section over the estimate's pelvis (5-45 cm above it) and the truth's
  hip line, and the estimate's hip line against the truth's.

The last lines give the means and medians. Small ``hull`` with large ``est``: the
images hold the feet where the filter did not look.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from truth_scores import rebuild  # noqa: E402

from mocap_torch.capture import read_trc  # noqa: E402
from mocap_torch.filter import FactoredFilter  # noqa: E402
from mocap_torch.observe.hull import hull_points  # noqa: E402


def _angle(v) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _off180(a: float, b: float) -> float:
    x = (a - b) % math.pi
    return math.degrees(min(x, math.pi - x))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--every", type=int, default=6)
    args = ap.parse_args(argv)
    cfg, capture, reduce, make_tracker = rebuild(args.run)
    tracker = make_tracker()
    body = tracker.body
    truth = read_trc(Path(cfg.capture.path) / "ground_truth.trc")
    names = list(truth.names)
    with open(args.run / "states.csv") as f:
        rows = {int(r["frame"]): r for r in csv.DictReader(f) if r.get("trajectory", "raw") == "raw"}
    dof_names = [n for n in next(iter(rows.values())) if n not in ("frame", "time")][: body.D]
    ankles = [body.joint_names.index(n) for n in ("LAnkle", "RAnkle")]
    hips = [body.joint_names.index(n) for n in ("LHip", "RHip")]
    print(f"{'frame':>5} {'hull L':>7} {'hull R':>7} {'est L':>6} {'est R':>6} {'trunk':>6} {'est hip':>7}")
    out = []
    for f in sorted(rows)[:: args.every]:
        T = torch.tensor(truth.xyz[f], dtype=body.dtype)
        true_ankles = T[[names.index(n) for n in ("LAnkle", "RAnkle")]]
        true_hip = _angle(T[names.index("LHip")] - T[names.index("RHip")])
        q = torch.tensor([[float(rows[f][n]) for n in dof_names]], dtype=body.dtype)
        J = body.joints(q)[0]
        batch = next(iter(capture.frames(start=f, stop=f + 1, masks=True, reduce=reduce)))
        maps = tracker.maps(batch.images, batch.masks, batch.present, f)
        xy = (float(J[0, 0]), float(J[0, 1]))
        feet = hull_points(maps, xy, **FactoredFilter.HULL_BOX)
        z = float(J[0, 2])
        trunk = hull_points(maps, xy, radius=0.6, step=0.02, z0=z + 0.05, z1=z + 0.45, dz=0.05)
        if feet.shape[0] == 0 or trunk.shape[0] < 20:
            print(f"{f:5d}  (no hull here)")
            continue
        near = torch.cdist(true_ankles, feet).min(1).values * 100
        est = (J[ankles] - true_ankles).norm(dim=-1) * 100
        c = trunk[:, :2] - trunk[:, :2].mean(0)
        axis = torch.linalg.eigh(c.T @ c)[1][:, 1]
        row = [*near.tolist(), *est.tolist(), _off180(_angle(axis), true_hip), _off180(_angle(J[hips[0]] - J[hips[1]]), true_hip)]
        out.append(row)
        print(f"{f:5d} {row[0]:7.1f} {row[1]:7.1f} {row[2]:6.1f} {row[3]:6.1f} {row[4]:6.0f} {row[5]:7.0f}")
    if not out:
        return 1
    a = np.array(out)
    print(f"mean: the nearest hull point to the true ankles {a[:, 0].mean():.1f} / {a[:, 1].mean():.1f} cm, the estimate's ankles {a[:, 2].mean():.1f} / {a[:, 3].mean():.1f} cm off")
    print(f"median: the trunk section's long axis {np.median(a[:, 4]):.0f} degrees off the true hip line, the estimate's hip line {np.median(a[:, 5]):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
