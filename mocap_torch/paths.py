"""Where the package finds its configs and keeps its caches."""

from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def config_dir() -> Path:
    """The Hydra config folder: the repository's ``conf/`` (or the copy packaged beside the code)."""
    for cand in (_PKG.parent / "conf", _PKG / "conf"):
        if cand.is_dir():
            return cand
    raise FileNotFoundError(f"no Hydra config folder found beside {_PKG}")


def cache_dir() -> Path:
    """The cache root: ``$MOCAP_TORCH_CACHE`` or ``~/.cache/mocap_torch``."""
    root = os.environ.get("MOCAP_TORCH_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "mocap_torch"
    path.mkdir(parents=True, exist_ok=True)
    return path
