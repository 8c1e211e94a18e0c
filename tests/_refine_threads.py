"""Run by tests/test_refine.py in a child process: the compiled refinement on two threads against the eager one.

A crash here (inductor's multi-threaded backward kernels corrupted the heap before
the refinement compiled them single-threaded) ends the child, not the test run.
"""

import sys

import torch

sys.path.insert(0, sys.argv[1])
from _synthetic import maps_for, room_cameras, walk  # noqa: E402

from mocap_torch.body import load_body  # noqa: E402
from mocap_torch.refine import RefineSettings, refine_poses  # noqa: E402
from mocap_torch.scores import Likelihood  # noqa: E402

torch.set_num_threads(2)
body = load_body("full")
cams = room_cameras(320, 240)
q = walk(body, 12)[10:11].clone()
maps = maps_for(body, q, cams)
q0 = q.repeat(2, 1)
q0[:, body.dof_names.index("lknee")] += torch.tensor([0.25, -0.1])
q0[:, 0] += 0.04
unit = body.max_step(30.0)
s = RefineSettings("estimate", steps=5)
eager = Likelihood(body, scores="PCO", lookup="bilinear", compile=False)
compiled = Likelihood(body, scores="PCO", lookup="bilinear", compile=True)
for k in (1, 2, 1, 2):
    a, _ = refine_poses(eager, q0[:k], maps, unit, s)
    b, _ = refine_poses(compiled, q0[:k], maps, unit, s)
    err = float((a - b).abs().max())
    if not err < 1e-3:
        sys.exit(f"compiled and eager refinements differ by {err}")
print("ok")
