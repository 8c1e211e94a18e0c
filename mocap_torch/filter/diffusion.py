"""The paper's two diffusion strategies, registered by name.

Both explore one factor's degrees of freedom within the interval its dynamic
constraints allow over one frame (``max step = speed / fps`` per degree of
freedom, from the body model):

- **static** (Sd): deterministic interval exploration, one degree of freedom
  at a time: the ``N`` best particles survive and each is expanded into ``K``
  children placed regularly over ``[q - step, q + step]`` of that degree of
  freedom: ``N x K`` particles, re-weighted before the factor's next degree
  of freedom (``stages`` splits a factor into its degrees of freedom).
- **adaptive** (Ad): condensation: each particle gets a number of children in
  proportion to its weight (resampling), then Gaussian noise of standard
  deviation ``noise * step`` on the factor's degrees of freedom.

A strategy maps ``(particles (P, D), log weights (P,), dofs, step (D,))``
to new particles ``(P', D)``; the caller clamps to the joint limits and
re-weights. ``stages(dofs)`` says how a factor's degrees of freedom are
grouped into such calls: all at once (adaptive) or one by one (static).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .._checks import check_choice, check_positive
from .resampling import RESAMPLERS, resample

__all__ = ["AdaptiveDiffusion", "StaticDiffusion", "DIFFUSIONS", "make_diffusion", "lattice"]


def _primes(n: int) -> list[int]:
    out, k = [], 2
    while len(out) < n:
        if all(k % p for p in out):
            out.append(k)
        k += 1
    return out


def lattice(k: int, d: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """``K`` points regularly spread over ``[-1, 1]^d``: ``(K, d)``.

    Each degree of freedom takes the ``K`` values ``-1 + (2i + 1) / K`` once
    (regular in every axis); for ``d > 1`` the axes are paired by a rank-1
    lattice with generator ``(1, g, g^2, ...)`` coprime to ``K`` so that the
    points also spread over the box.
    """
    if k < 1 or d < 1:
        raise ValueError(f"lattice needs k >= 1 and d >= 1, got k={k}, d={d}")
    i = torch.arange(k, dtype=torch.float64)
    g = next((p for p in _primes(12) if math.gcd(p, k) == 1 and p < k), 1)
    gens = [pow(g, j, max(k, 1)) if k > 1 else 0 for j in range(d)]
    pts = torch.stack([torch.remainder(i * gj, k) for gj in gens], -1)
    return (-1.0 + (2.0 * pts + 1.0) / k).to(dtype=dtype, device=device)


@dataclass(frozen=True)
class AdaptiveDiffusion:
    """Condensation resampling then Gaussian noise scaled from the dynamic constraints.

    Args:
        particles: number of particles kept (the paper: 50).
        noise: noise standard deviation as a fraction of the per-frame max step.
        scheme: resampling scheme (one of :data:`~mocap_torch.filter.resampling.RESAMPLERS`).
        name: ``"adaptive"`` (the config's name for this strategy).
    """

    particles: int = 50
    noise: float = 0.5
    scheme: str = "systematic"
    name: str = "adaptive"

    def __post_init__(self) -> None:
        check_choice(self.name, ("adaptive",), "name")
        check_positive(self.particles, "particles", integer=True)
        if not (isinstance(self.noise, (int, float)) and self.noise >= 0 and math.isfinite(self.noise)):
            raise ValueError(f"noise must be >= 0, got {self.noise!r}")
        check_choice(self.scheme, tuple(RESAMPLERS), "scheme")

    @property
    def count(self) -> int:
        return self.particles

    def stages(self, dofs) -> list[tuple[int, ...]]:
        return [tuple(dofs)]

    def __call__(self, q, log_w, dofs, step, generator=None) -> torch.Tensor:
        idx = resample(log_w, self.particles, self.scheme, generator)
        q = q[idx].clone()
        d = torch.as_tensor(dofs, dtype=torch.long, device=q.device)
        eps = torch.randn((q.shape[0], d.numel()), generator=generator, dtype=q.dtype, device=q.device)
        q[:, d] = q[:, d] + eps * (self.noise * step[d])
        return q


@dataclass(frozen=True)
class StaticDiffusion:
    """Deterministic interval exploration: the N best particles, K regular children each.

    Args:
        particles: N x K, the particle count (the paper: 200); a multiple of ``points``.
        points: K, the points per surviving particle.
        span: the half-width of the explored interval as a fraction of the max step.
        name: ``"static"`` (the config's name for this strategy).
    """

    particles: int = 200
    points: int = 10
    span: float = 1.0
    name: str = "static"

    def __post_init__(self) -> None:
        check_choice(self.name, ("static",), "name")
        check_positive(self.particles, "particles", integer=True)
        check_positive(self.points, "points", integer=True)
        check_positive(self.span, "span")
        if self.particles % self.points:
            raise ValueError(f"particles must be a multiple of points ({self.points}) for static diffusion, got {self.particles}")

    @property
    def survivors(self) -> int:
        """N, the particles kept after weighting."""
        return self.particles // self.points

    @property
    def count(self) -> int:
        return self.particles

    def stages(self, dofs) -> list[tuple[int, ...]]:
        return [(d,) for d in dofs]

    def __call__(self, q, log_w, dofs, step, generator=None) -> torch.Tensor:
        N = self.survivors
        n = min(N, q.shape[0])
        lw = torch.where(torch.isnan(log_w), torch.full_like(log_w, -torch.inf), log_w)
        best = torch.topk(lw, n).indices
        # fill up to N by repeating the best when fewer distinct particles exist
        if n < N:
            best = best[torch.arange(N, device=q.device) % n]
        d = torch.as_tensor(dofs, dtype=torch.long, device=q.device)
        offsets = lattice(self.points, d.numel(), q.dtype, q.device) * (self.span * step[d])  # (K, d)
        out = q[best].repeat_interleave(self.points, 0)
        out[:, d] = out[:, d] + offsets.repeat(N, 1)
        return out


DIFFUSIONS = {"adaptive": AdaptiveDiffusion, "static": StaticDiffusion}


def make_diffusion(name: str, **kwargs):
    """A diffusion strategy by name (``adaptive`` or ``static``)."""
    if name not in DIFFUSIONS:
        raise ValueError(f"unknown diffusion {name!r}: choose one of {sorted(DIFFUSIONS)}")
    return DIFFUSIONS[name](**kwargs)
