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
def factor_spread(body, stages, owners: torch.Tensor) -> torch.Tensor:
    """``(J,)`` each joint's weighted standard deviation (cm) over the particles at the weighting of its own factor.

    ``stages``: the filter's ``(factor, particles (P, D), log weights (P,))`` of one frame
    (``FactoredFilter.stages``); a factor weighted several times (static diffusion: one
    degree of freedom at a time) counts at its last. ``owners``: :func:`joint_factors`.
    Each joint is measured where its deepest factor was just diffused and weighted, before
    the later factors' resampling narrows the set down to a few ancestors; all the sets go
    through one forward kinematics pass.
    """
    last = {}
    for i, q, lw in stages:
        last[int(i)] = (q, lw)
    need = sorted(set(int(o) for o in owners.tolist()) & set(last))
    if len(need) < len(set(owners.tolist())):
        raise ValueError(f"the stages hold factors {sorted(last)}, the joints need {sorted(set(owners.tolist()))}")
    qs = [last[i][0] for i in need]
    x = body.joints(torch.cat(qs)).split([q.shape[0] for q in qs])  # (P_i, J, 3) per factor
    out = torch.empty(body.J, dtype=x[0].dtype, device=x[0].device)
    for k, i in enumerate(need):
        sel = (owners == i).nonzero().flatten().to(x[k].device)
        w = Weights(last[i][1]).normalised.to(x[k].dtype)
        xi = x[k][:, sel]
        mean = torch.einsum("p,pjk->jk", w, xi)
        out[sel] = torch.einsum("p,pj->j", w, (xi - mean).square().sum(-1)).clamp_min(0.0).sqrt() * 100.0
    return out
