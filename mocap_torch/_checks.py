"""Checks of settings values shared by every settings dataclass: one wording for every message.

Messages name the field as the settings class spells it (``estimate: choose
one of ['mean', 'best'], got 'x'``); :func:`mocap_torch.config.validate`
prefixes the config node (``filter.estimate: ...``).
"""

from __future__ import annotations

import math

__all__ = ["check_choice", "check_positive", "check_range"]


def check_choice(value, allowed, what: str) -> None:
    """``value`` must be one of ``allowed``."""
    if value not in tuple(allowed):
        raise ValueError(f"{what}: choose one of {list(allowed)}, got {value!r}")


def check_positive(value, what: str, integer: bool = False) -> None:
    """``value`` must be a positive finite number (an integer with ``integer``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0 and math.isfinite(value)
    if not ok or (integer and int(value) != value):
        raise ValueError(f"{what} must be a positive {'integer' if integer else 'number'}, got {value!r}")


def check_range(value, lo, hi, what: str, lo_open: bool = False, hi_open: bool = False) -> None:
    """``lo <= value <= hi`` (``<`` on an open side)."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        a, b = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ValueError(f"{what} must be in {a}{lo}, {hi}{b}, got {value!r}")
