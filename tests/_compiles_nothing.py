"""Run by tests/test_refine.py in a child process: what a default CPU run does with the likelihood (the
particles' scores, the refinement, the shape fit) imports neither dynamo nor inductor. Importing them
costs a run about 3 s, and tracing the refinement's graph 4 s more (a minute with a cold cache)."""

import sys

import torch

sys.path.insert(0, sys.argv[1])
from _synthetic import maps_for, room_cameras, walk  # noqa: E402

from mocap_torch.body import load_body  # noqa: E402
from mocap_torch.refine import RefineSettings, fit_shape, refine_poses  # noqa: E402
from mocap_torch.scores import Likelihood, allow_recompiles  # noqa: E402

allow_recompiles()  # as mocap-track does at its start
body = load_body("paper8")
cams = room_cameras(160, 120)
q = walk(body, 12)[10:11].clone()
maps = maps_for(body, q, cams)
lik = Likelihood(body, scores="PCO", compile=True, native=True)  # the tracker's CPU default
with torch.no_grad():
    lik(body.clamp(q + 0.05 * torch.randn(50, body.D)), maps)
unit = body.max_step(30.0)
refine_poses(lik, q, maps, unit, RefineSettings("estimate", steps=2))
fit_shape(lik, q.repeat(3, 1), [maps] * 3, unit, steps=2)
loaded = sorted(m for m in ("torch._dynamo", "torch._inductor") if m in sys.modules)
if loaded:
    sys.exit(f"imported: {', '.join(loaded)}")
print("ok")
