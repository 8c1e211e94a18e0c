"""Inductor's check of the CPU's vector instruction sets, remembered from one process to the next.

Before its first CPU graph, inductor builds a test library for each vector
instruction set the CPU reports (AVX2, AVX-512, ...) and loads each in a fresh
Python, to make sure the compiler and the machine agree. It keeps the answer for
the process only: on our 2-core machines that was 1.4-1.8 s of every run's first
compile, with the compiled graphs themselves found in inductor's cache. Here the
answer is kept in the package's cache, keyed by torch's version, the CPU's flags
and the C++ compiler. Where every set the CPU reports passed, a later process
tells inductor so (``torch._inductor.config.cpp.vec_isa_ok``) instead of checking
again; where one failed, inductor checks as before.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import shutil
from pathlib import Path

import torch

from ..paths import cache_dir

__all__ = ["remember_vec_isa"]

log = logging.getLogger(__name__)
_done = False


def _key() -> str | None:
    """What the check's answer depends on, or None where inductor does not check (not x86-64 Linux)."""
    if platform.system() != "Linux" or platform.machine() != "x86_64":
        return None
    cxx = shutil.which(os.environ.get("CXX") or "g++")
    if cxx is None:
        return None
    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
        st = os.stat(cxx)
    except OSError:
        return None
    text = "\n".join([torch.__version__, flags, os.path.realpath(cxx), str(st.st_size), str(st.st_mtime_ns)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def remember_vec_isa(root: Path | None = None) -> bool | None:
    """Let inductor skip its check where a process before this one found every instruction set good.

    Call it before the first ``torch.compile``d CPU graph runs. The first process on a
    machine (and after an update of torch or the compiler) checks as inductor would,
    with inductor's own functions (their answer is cached for the process, so its
    first compile does not check again), and writes the answer under ``root``
    (the package's cache, ``$MOCAP_TORCH_CACHE``). Does nothing where the user set
    ``cpp.vec_isa_ok`` or where torch's internals are not as expected.

    Returns:
        True where inductor was told the sets are good, False where they were checked
        now, None where nothing was done.
    """
    global _done
    if _done:
        return None
    _done = True
    try:
        import torch._inductor.config as inductor_config
        from torch._inductor import cpu_vec_isa
    except Exception:  # noqa: BLE001 - an inductor of another layout: leave it alone
        return None
    try:
        if inductor_config.cpp.vec_isa_ok is not None:
            return None
    except AttributeError:  # an inductor without the setting (or with it deleted)
        return None
    key = _key()
    if key is None:
        return None
    path = (root if root is not None else cache_dir()) / "inductor" / f"vec_isa-{key}.json"
    try:
        if json.loads(path.read_text()).get("all_valid") is True:
            inductor_config.cpp.vec_isa_ok = True
            return True
    except (OSError, ValueError, AttributeError):
        pass
    try:
        reported = cpu_vec_isa.x86_isa_checker()
        flagged = [str(i) for i in cpu_vec_isa.supported_vec_isa_list if all(f in reported for f in str(i).split())]
        valid = [str(i) for i in cpu_vec_isa.valid_vec_isa_list()]
    except Exception as e:  # noqa: BLE001
        log.debug("inductor's instruction-set check not remembered: %s", e)
        return None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"all_valid": bool(flagged) and sorted(flagged) == sorted(valid), "reported": flagged, "valid": valid}))
        os.replace(tmp, path)
    except OSError:
        pass
    return False
