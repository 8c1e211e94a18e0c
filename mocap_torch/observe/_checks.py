"""Shape checks shared by the observation stage (messages end in "got ...")."""

from __future__ import annotations

from typing import Sequence

import torch

from .._checks import check_choice

__all__ = ["check_images", "check_masks", "check_choice", "as_float_images", "as_bool_masks"]


def check_images(x, name: str = "images", channels: Sequence[int] = (1, 3)) -> None:
    """``x`` must be a ``(V, C, H, W)`` tensor with ``C`` in ``channels``."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.ndim != 4 or x.shape[1] not in channels or x.shape[-1] < 1 or x.shape[-2] < 1:
        chans = "|".join(str(c) for c in channels)
        raise ValueError(f"{name} must have shape (V, {chans}, H, W), got {tuple(x.shape)}")


def check_masks(x, name: str = "masks", like: torch.Tensor | None = None, same_size: bool = True) -> None:
    """``x`` must be ``(V, 1, H, W)``; with ``like`` ``(V, C, H', W')``, the same ``V`` (and ``H, W``)."""
    check_images(x, name, channels=(1,))
    if like is not None:
        if x.shape[0] != like.shape[0] or (same_size and x.shape[-2:] != like.shape[-2:]):
            want = f"({like.shape[0]}, 1, {like.shape[-2]}, {like.shape[-1]})" if same_size else f"({like.shape[0]}, 1, H, W)"
            raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def as_float_images(x: torch.Tensor) -> torch.Tensor:
    """Images as floating point in [0, 1]: 8-bit integers are divided by 255, floats pass through."""
    if x.is_floating_point():
        return x
    if x.dtype == torch.bool:
        return x.float()
    return x.float().div_(255.0)


def as_bool_masks(x: torch.Tensor) -> torch.Tensor:
    """Masks as bool: floats above 0.5, integers and bools above 0 (so both {0, 1} and {0, 255} work)."""
    if x.dtype == torch.bool:
        return x
    if x.is_floating_point():
        return x > 0.5
    return x > 0
