"""Gradient refinement (mocap_torch.refine): the objective's gradient, and a perturbed pose refined back."""

import dataclasses

import pytest
import torch

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body
from mocap_torch.refine import RefineSettings, refine_poses, smooth_silhouette
from mocap_torch.scores import Likelihood


@pytest.fixture(scope="module")
def frame():
    torch.set_num_threads(1)
    body = load_body("paper8", dtype=torch.float64)
    cams = room_cameras(160, 120, dtype=torch.float64)
    q = walk(body, 12)[10:11].clone()
    m = maps_for(body, q, cams)
    maps = dataclasses.replace(m, silhouette=m.silhouette.double(), distance=m.distance.double(), silhouette_area=m.silhouette_area.double())
    return body, maps, q


def test_objective_gradient_matches_finite_differences(frame):
    """The fused negative log score's autograd gradient against central differences, per degree of freedom.

    The lattice's bilinear lookups are smooth within a pixel; the silhouette the
    gradients read is smoothed (as the refinement does), so a step of 1e-4 rad or m
    moves every point well within one cell of the interpolation.
    """
    body, maps, q_true = frame
    lik = Likelihood(body, scores="PC", lookup="bilinear", compile=False)
    sil = smooth_silhouette(maps.silhouette, 1.5)
    q = q_true.clone()
    q[0, body.dof_names.index("lknee")] += 0.3  # off the optimum, where the gradient is not ~0
    q[0, body.dof_names.index("rhip_flex")] -= 0.2
    q[0, 0] += 0.04
    x = q.clone().requires_grad_(True)
    lik.objective(x, maps, silhouette=sil).sum().backward()
    grad = x.grad[0]
    eps = 1e-4
    fd = torch.zeros_like(grad)
    with torch.no_grad():
        for d in range(body.D):
            e = torch.zeros_like(q)
            e[0, d] = eps
            fd[d] = (lik.objective(q + e, maps, silhouette=sil) - lik.objective(q - e, maps, silhouette=sil)).sum() / (2 * eps)
    assert grad.abs().max() > 0
    torch.testing.assert_close(grad, fd, rtol=2e-2, atol=2e-2 * float(fd.abs().max()))


def test_a_perturbed_pose_is_refined_back(frame):
    """Knees and hips bent 0.25 rad off, the pelvis 4 cm aside: a few Adam steps bring the joints back toward the truth."""
    body, maps, q_true = frame
    lik = Likelihood(body, scores="PC", lookup="bilinear", compile=False)
    q0 = q_true.clone()
    for name, dv in (("lknee", 0.25), ("rknee", -0.2), ("lhip_flex", -0.25), ("rhip_flex", 0.2)):
        q0[0, body.dof_names.index(name)] += dv
    q0[0, 0] += 0.04
    q0 = body.clamp(q0)
    unit = body.max_step(30.0)
    q, loss = refine_poses(lik, q0, maps, unit, RefineSettings(mode="estimate", steps=30, step_size=0.3))

    def joint_error(x):
        return float((body.joints(x) - body.joints(q_true)).norm(dim=-1).mean())

    before, after = joint_error(q0), joint_error(q)
    assert after < 0.6 * before, (before, after)
    assert float(loss[0]) < float(lik.objective(q0, maps).detach()[0])
    # the joint limits hold
    lo, hi = body.lower, body.upper
    assert bool(((q >= lo - 1e-9) & (q <= hi + 1e-9)).all())


def test_settings_are_checked():
    with pytest.raises(ValueError, match="mode"):
        RefineSettings(mode="gradient")
    with pytest.raises(ValueError, match="steps"):
        RefineSettings(steps=0)


def test_the_compiled_refinement_runs_on_several_threads():
    """The compiled refinement on two threads gives the eager one's poses, and does not crash.

    Compiled for several threads, inductor's backward kernels of this objective
    corrupted the heap (torch 2.13 CPU; "corrupted double-linked list" and an abort
    on the first step): the refinement compiles them single-threaded. In a child process,
    so that a crash fails this test and not the run.
    """
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).parent
    r = subprocess.run([sys.executable, str(here / "_refine_threads.py"), str(here)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"exit {r.returncode}: {r.stderr[-2000:]}"
    assert r.stdout.strip().endswith("ok")
