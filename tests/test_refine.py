"""Gradient refinement (mocap_torch.refine): the objective's gradient, and a perturbed pose refined back."""

import dataclasses

import pytest
import torch

from _synthetic import maps_for, room_cameras, walk
from mocap_torch.body import load_body
from mocap_torch import refine
from mocap_torch.refine import Adam, RefineSettings, refine_poses, smooth_silhouette
from mocap_torch.scores import Likelihood, native

needs_native = pytest.mark.skipif(not native.available(), reason="no C compiler: the native kernel cannot be built")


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


@needs_native
@pytest.mark.parametrize("name", ["paper8", "full"])
def test_the_refinement_by_differences_brings_a_perturbed_pose_back(name):
    """On the CPU with the C library (float32, ``native``) the refinement takes central differences of the C
    objective, not autograd: the same perturbation as above is brought back as far, within the limits."""
    body = load_body(name)
    cams = room_cameras(160, 120)
    q_true = walk(body, 12)[10:11].clone()
    maps = maps_for(body, q_true, cams)
    lik = Likelihood(body, scores="PC", native=True)
    q0 = q_true.clone()
    for dof, dv in (("lknee", 0.25), ("rknee", -0.2), ("lhip_flex", -0.25), ("rhip_flex", 0.2)):
        q0[0, body.dof_names.index(dof)] += dv
    q0[0, 0] += 0.04
    q0 = body.clamp(q0)
    assert refine._differences(lik, q0) and not refine._differences(Likelihood(body, scores="PC"), q0)
    q, loss = refine_poses(lik, q0, maps, body.max_step(30.0), RefineSettings(mode="estimate", steps=30, step_size=0.3))

    def joint_error(x):
        return float((body.joints(x) - body.joints(q_true)).norm(dim=-1).mean())

    before, after = joint_error(q0), joint_error(q)
    assert after < 0.6 * before, (before, after)
    with torch.no_grad():
        assert float(loss[0]) < float(lik.objective(q0, maps)[0])
    assert bool(((q >= body.lower - 1e-6) & (q <= body.upper + 1e-6)).all())


def test_adam_takes_torch_optims_steps():
    """refine.Adam against torch.optim.Adam: two tensors, their own learning rates, ten steps."""
    g = torch.Generator().manual_seed(3)
    grads = [(torch.randn(3, 5, generator=g), torch.randn(4, generator=g)) for _ in range(10)]
    a, b = torch.zeros(3, 5, requires_grad=True), torch.zeros(4, requires_grad=True)
    ref = torch.optim.Adam([{"params": [a], "lr": 0.3}, {"params": [b], "lr": 0.05}])
    x, y = torch.zeros(3, 5), torch.zeros(4)
    ours = Adam([(x, 0.3), (y, 0.05)])
    for ga, gb in grads:
        a.grad, b.grad = ga.clone(), gb.clone()
        ref.step()
        ours.step([ga, gb])
    torch.testing.assert_close(x, a.detach(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(y, b.detach(), rtol=1e-5, atol=1e-6)
    assert a.detach().abs().min() > 0


@needs_native
def test_the_cpu_default_compiles_nothing():
    """The particles' scores, the refinement and the shape fit of the tracker's CPU likelihood import neither
    dynamo nor inductor (in a child process: this one has imported them for other tests)."""
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).parent
    r = subprocess.run([sys.executable, str(here / "_compiles_nothing.py"), str(here)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"exit {r.returncode}: {r.stderr[-2000:]}"
    assert r.stdout.strip().endswith("ok")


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
