"""Per-joint uncertainty of a tracked frame: the spread of the weighted particles' joints.

The spread of joint ``j`` over a weighted particle set ``(P, D)`` is the
weighted standard deviation of its 3D position,

    s_j = sqrt( sum_p w_p |x_pj - m_j|^2 ),    m_j = sum_p w_p x_pj,

with ``w`` the normalised weights and ``x_pj`` the forward kinematics of
particle ``p``: the root of the trace of the weighted covariance, in cm
(:func:`joint_spread`; batched, no loop over particles).

Which particle set: the factored filter weights the factors one after the
other, and each factor's diffusion first resamples the set by the weights so
far. By the end of a frame the torso's degrees of freedom have been resampled
once per later factor, and the final set (``FactoredFilter.particles`` /
``log_w``) holds only a few distinct torsos: on the full body the final set's
Pelvis spread was under 0.5 mm on 56 % of the suite's frames (2 % at its own factor). :func:`factor_spread` (what
``mocap-track`` writes) measures each joint at the weighting of its own factor
instead (:func:`joint_factors`: the deepest factor that moves it; the knee at
the thigh's, the ankle at the shin's), where that factor's degrees of freedom
were just diffused and weighted, from ``FactoredFilter.stages``. On the
accuracy suite it goes with the error better than the final set's within a
joint and per frame (README, "Per-joint uncertainty").

It says how far the filter's own belief extends around the estimate, not how
far the estimate is from the truth: a filter that is confidently wrong (a leg
taken for the other) shows a small spread.
"""

from __future__ import annotations

import torch

from .filter import Weights
from .scores.native import pose_joints_native as native_joints, supports_poses

__all__ = ["joint_spread", "joint_factors", "factor_spread"]


@torch.no_grad()
def joint_spread(body, particles: torch.Tensor, log_w: torch.Tensor) -> torch.Tensor:
    """``(J,)`` the weighted standard deviation (cm) of each joint's position over ``particles (P, D)``
    weighted by ``log_w (P,)`` (NaN and -inf weigh nothing; all of them: equal weights)."""
    w = Weights(log_w).normalised.to(particles.dtype)  # (P,)
    x = body.joints(particles)  # (P, J, 3)
    mean = torch.einsum("p,pjk->jk", w, x)
    var = torch.einsum("p,pj->j", w, (x - mean).square().sum(-1))
    return var.clamp_min(0.0).sqrt() * 100.0


@torch.no_grad()
def joint_factors(body, tol: float = 1e-5) -> torch.Tensor:
    """``(J,)`` for each joint the last factor (in the filter's tree order) whose degrees of freedom move it.

    Found by moving each factor's degrees of freedom by 0.05 from a few poses
    inside the limits and seeing which joints move more than ``tol`` metres.
    """
    g = torch.Generator(device="cpu").manual_seed(0)
    lo, hi = body.lower.cpu().double(), body.upper.cpu().double()
    lo, hi = torch.where(torch.isfinite(lo), lo, torch.full_like(lo, -1.0)), torch.where(torch.isfinite(hi), hi, torch.full_like(hi, 1.0))
    u = torch.rand((4, body.D), generator=g, dtype=torch.float64) * 0.6 + 0.2
    base = (lo + u * (hi - lo)).to(device=body.device, dtype=body.dtype)
    x0 = body.joints(base)
    owner = torch.zeros(body.J, dtype=torch.long)
    for i, f in enumerate(body.factors):
        q = base.clone()
        d = list(f.dofs)
        step = torch.where(q[:, d] + 0.05 <= body.upper[d], 0.05, -0.05)
        q[:, d] = q[:, d] + step
        moved = ((body.joints(q) - x0).norm(dim=-1) > tol).any(0).cpu()
        owner[moved] = i
    return owner


@torch.no_grad()
def factor_spread(body, stages, owners: torch.Tensor, native: bool = False) -> torch.Tensor:
    """``(J,)`` each joint's weighted standard deviation (cm) over the particles at the weighting of its own factor.

    ``stages``: the filter's ``(factor, particles (P, D), log weights (P,))`` of one frame
    (``FactoredFilter.stages``); a factor weighted several times (static diffusion: one
    degree of freedom at a time) counts at its last. ``owners``: :func:`joint_factors`.
    Each joint is measured where its deepest factor was just diffused and weighted, before
    the later factors' resampling narrows the set down to a few ancestors; all the sets go
    through one forward kinematics pass: with ``native``, where it can, the C library's
    (:func:`~mocap_torch.scores.native.pose_joints_native`: 920 poses of the full body in
    1.0 ms against 20 eager, one thread, the other core busy; the same joints).
    """
    last = {}
    for i, q, lw in stages:
        last[int(i)] = (q, lw)
    need = sorted(set(int(o) for o in owners.tolist()))
    missing = [i for i in need if i not in last]
    if missing:
        raise ValueError(f"the stages hold factors {sorted(last)}, the joints need {need}")
    qs = [last[i][0] for i in need]
    sizes = torch.tensor([q.shape[0] for q in qs])
    q = torch.cat(qs)
    x = native_joints(body, q) if native and supports_poses(body, q) else body.joints(q)  # (N, J, 3): every set in one pass
    dev, dt = x.device, x.dtype
    lw = torch.cat([last[i][1] for i in need]).to(dev)
    lw = torch.where(torch.isnan(lw), torch.full_like(lw, -torch.inf), lw)
    k = torch.repeat_interleave(torch.arange(len(need), device=dev), sizes.to(dev))  # each particle's set
    m = torch.full((len(need),), -torch.inf, dtype=lw.dtype, device=dev).scatter_reduce(0, k, lw, "amax")
    w = torch.where(torch.isfinite(m[k]), torch.exp(lw - m[k]), torch.ones_like(lw))  # a set with no finite weight: equal
    w = (w / torch.zeros_like(m).index_add(0, k, w)[k]).to(dt)  # normalised within each set
    mean = torch.zeros((len(need), body.J, 3), dtype=dt, device=dev).index_add(0, k, w[:, None, None] * x)  # (K, J, 3)
    var = torch.zeros((len(need), body.J), dtype=dt, device=dev).index_add(0, k, w[:, None] * (x - mean[k]).square().sum(-1))
    own = torch.as_tensor([need.index(int(o)) for o in owners.tolist()], device=dev)
    return var[own, torch.arange(body.J, device=dev)].clamp_min(0.0).sqrt() * 100.0
