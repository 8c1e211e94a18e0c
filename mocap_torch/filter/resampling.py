"""Log weights and resampling schemes, registered by name.

Weights are always kept as logs and normalised by subtracting the maximum, so
a filter never under- or overflows however peaked its scores get.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

__all__ = ["Weights", "RESAMPLERS", "resample", "register_resampler"]


@dataclass(frozen=True)
class Weights:
    """Immutable log weights ``(P,)`` with derived normalised weights and ESS."""

    log: torch.Tensor

    def __post_init__(self) -> None:
        if self.log.ndim != 1:
            raise ValueError(f"log weights must have shape (P,), got {tuple(self.log.shape)}")

    @property
    def normalised(self) -> torch.Tensor:
        """``(P,)`` summing to 1; uniform when every log weight is -inf or NaN."""
        lw = torch.where(torch.isnan(self.log), torch.full_like(self.log, -torch.inf), self.log)
        m = lw.max()
        if not torch.isfinite(m):
            return torch.full_like(lw, 1.0 / lw.numel())
        w = torch.exp(lw - m)
        return w / w.sum()

    @property
    def ess(self) -> float:
        """Effective sample size ``1 / sum w^2``."""
        w = self.normalised
        return float(1.0 / (w * w).sum())


def _systematic(w: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
    u = (torch.rand((), generator=generator, dtype=torch.float64, device=w.device) + torch.arange(n, dtype=torch.float64, device=w.device)) / n
    cdf = torch.cumsum(w.double(), 0)
    cdf[-1] = 1.0
    return torch.searchsorted(cdf, u).clamp_max(w.numel() - 1)


def _stratified(w: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
    u = (torch.rand(n, generator=generator, dtype=torch.float64, device=w.device) + torch.arange(n, dtype=torch.float64, device=w.device)) / n
    cdf = torch.cumsum(w.double(), 0)
    cdf[-1] = 1.0
    return torch.searchsorted(cdf, u).clamp_max(w.numel() - 1)


def _multinomial(w: torch.Tensor, n: int, generator: torch.Generator | None) -> torch.Tensor:
    return torch.multinomial(w.double(), n, replacement=True, generator=generator)


RESAMPLERS: dict[str, Callable[[torch.Tensor, int, torch.Generator | None], torch.Tensor]] = {
    "systematic": _systematic,
    "stratified": _stratified,
    "multinomial": _multinomial,
}


def register_resampler(name: str, fn) -> None:
    """Add a scheme ``fn(weights (P,), n, generator) -> indices (n,)``."""
    RESAMPLERS[name] = fn


def resample(weights: Weights | torch.Tensor, n: int, scheme: str = "systematic", generator=None) -> torch.Tensor:
    """Indices ``(n,)`` of the selected particles; each particle gets children in proportion to its weight.

    Args:
        weights: a :class:`Weights` or log weights ``(P,)``.
        scheme: one of :data:`RESAMPLERS`.
    """
    if scheme not in RESAMPLERS:
        raise ValueError(f"unknown resampling scheme {scheme!r}: choose one of {sorted(RESAMPLERS)}")
    w = (weights if isinstance(weights, Weights) else Weights(weights)).normalised
    return RESAMPLERS[scheme](w, n, generator)
