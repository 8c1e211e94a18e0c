"""A run's bookkeeping: signals, resuming, provenance.

- :class:`SignalGuard`: SIGINT, SIGTERM and SIGHUP become a KeyboardInterrupt
  while tracking, and wait while the results are written;
- :func:`resume_command`: the command line that goes on from the next frame;
- :func:`config_hash`, :func:`is_complete`: a sweep being resumed skips runs
  whose folder holds complete results of the same config;
- :func:`provenance`: package version, git commit, torch, device, threads;
- :func:`steady_fps`: frames per second once the start-up is over;
- :func:`discard_hydra_only`: a run that failed before any work leaves no folder.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shlex
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf

from . import __version__

__all__ = [
    "Interrupted", "SignalGuard", "resume_command", "config_hash", "is_complete", "git_commit", "provenance",
    "steady_fps", "STEADY_AFTER", "discard_hydra_only",
]  # fmt: skip

STEADY_AFTER = 10  # frames: the first frame's search and torch.compile's warm-up are over


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP, turned into the KeyboardInterrupt path of Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalGuard:
    """SIGINT, SIGTERM and SIGHUP (Ctrl-C, a killed job, a closed terminal) while tracking: a KeyboardInterrupt.

    While the results are written (:meth:`defer`), a first signal only says to wait
    and is remembered (:meth:`release` returns it); a second one interrupts.
    Installed only in the main thread (elsewhere Python allows no handlers).
    """

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self._old: dict = {}
        self._defer = False
        self.pending: int | None = None
        self.caught: int | None = None  # the last signal raised: :meth:`check` raises it again if code swallowed it

    def _handler(self, signum, frame):
        if self._defer and self.pending is None:
            self.pending = signum
            print(f"mocap-track: {signal.Signals(signum).name}: writing the results of the frames done first (again to abort)", file=sys.stderr)
            return
        self.caught = signum
        raise Interrupted(signum)

    def check(self) -> None:
        """Raise a signal that arrived but was swallowed on the way (torch.compile falls back to eager on any
        exception raised while it compiles, a KeyboardInterrupt included)."""
        if self.caught is not None:
            raise Interrupted(self.caught)

    def __enter__(self) -> "SignalGuard":
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name, None)
                if sig is None:
                    continue
                try:
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):
                    pass
        return self

    def __exit__(self, *exc) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old.clear()

    def defer(self) -> None:
        self._defer = True

    def release(self) -> int | None:
        self._defer = False
        return self.pending


def resume_command(next_start: int, remaining: int | None, out: Path) -> str:
    """The command line that tracks on from frame ``next_start`` into a new run folder (from Hydra's overrides)."""
    args = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else None
    if args is None:
        return f"track again with capture.start={next_start}" + (f" capture.frames={remaining}" if remaining is not None else "") + " into a new run folder"
    keep = [a for a in args if a.split("=", 1)[0].lstrip("+~") not in ("capture.start", "capture.frames")]
    keep.append(f"capture.start={next_start}")
    if remaining is not None:
        keep.append(f"capture.frames={remaining}")
    keep.append(f"hydra.run.dir={out}-from{next_start}")
    return "mocap-track " + " ".join(shlex.quote(a) for a in keep)


# keys added after runs were stored, at the value that computes what those runs computed: left out of
# the hash there, so that a stored run of a config without them is still recognised as this config's
_LATER_KEYS = {
    ("observe", "max_side"): 640, ("capture", "reduce"): True, ("likelihood", "p_form"): "paper",
    ("filter", "refine"): "none", ("filter", "limb_search"): 0, ("body", "shape"): "none",
    ("observe", "silhouette"): "auto", ("observe", "person_band"): 0,  # auto: the masks, else the plates, as before the person model
    ("filter", "init_turns"): False, ("filter", "turn_every"): 0, ("filter", "start"): "search",  # front/back hypotheses: at initialisation, while moving
    ("likelihood", "native"): False,  # the C kernel: the same sums to float32 rounding, but a run's particles then drift apart
    ("likelihood", "keypoint_sigma"): 0.05, ("likelihood", "keypoint_mirror"): True, ("temperatures", "K"): 0.5,  # K off: they mean nothing
    ("body", "shape_spread"): 0.2,  # the shape fit's bound, fixed before it was an option
    ("body", "shape_groups"): ["thigh+shin"],  # the legs only, fixed before it was an option
    ("body", "shape_trade"): None,  # the legs' factor alone, the trunk left, as before it was an option
    ("body", "shape_girth"): "keep",  # the girth not measured from the silhouettes' area
    ("likelihood", "p_max"): None,  # the paper's P uncapped
    ("likelihood", "floor"): None,  # no floor term
    ("filter", "ensemble"): 1,  # one filter
}  # fmt: skip
# the keys that mean nothing while such a key is at that value: left out with it
_DEPENDENT = {
    ("filter", "refine"): ("refine_steps", "refine_step_size", "refine_k", "refine_prior", "refine_blur"),
    ("filter", "limb_search"): ("limb_parts",),
    ("filter", "turn_every"): ("turn_margin",),
    ("body", "shape"): ("shape_seconds", "shape_frames", "shape_spread", "shape_groups", "shape_trade", "shape_girth"),
}


def config_hash(cfg) -> str:
    """A hash of everything that decides a run's result (the config without output and launcher settings)."""
    d = OmegaConf.to_container(cfg, resolve=True)
    o = d.get("output") or {}
    for k in ("output", "hydra", "check"):  # what is written and checked, not what is computed
        d.pop(k, None)
    d.get("device", {}).pop("threads", None)
    if o.get("smooth", "none") != "none":  # smoothing changes trajectory.trc; left out when off, so older runs keep their hash
        d["output.smooth"] = {k: o.get(k) for k in ("smooth", "smooth_cutoff", "smooth_order")}
    for (node, key), default in _LATER_KEYS.items():
        if isinstance(d.get(node), dict) and key in d[node] and d[node][key] == default:
            d[node].pop(key)
            for k in _DEPENDENT.get((node, key), ()):
                d[node].pop(k, None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def is_complete(out_dir: str | Path, cfg) -> bool:
    """``out_dir`` already holds the finished results of this very config (a sweep being resumed)."""
    try:
        info = json.loads((Path(out_dir) / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(info.get("complete")) and info.get("config_hash") == config_hash(cfg) and (Path(out_dir) / "trajectory.trc").is_file()


def git_commit() -> str | None:
    """The commit of the source tree this package runs from, if it is a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5)
            return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return None


def provenance(seed: int, device) -> dict:
    """Where a result came from: package, version, git commit, seed, device, torch, threads, command."""
    return {
        "package": "mocap_torch",
        "version": __version__,
        "git_commit": git_commit(),
        "seed": int(seed),
        "device": str(device),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "command": sys.argv,
    }


def steady_fps(t_done: list[float], skip: int = STEADY_AFTER) -> float | None:
    """Frames per second after the first ``skip`` frames (the first frame's search and torch.compile's warm-up), or None for short runs."""
    if len(t_done) < 2 * skip:
        return None
    return (len(t_done) - skip) / max(t_done[-1] - t_done[skip - 1], 1e-9)


def discard_hydra_only(out_dir, job_name: str) -> bool:
    """Remove the run folder when it holds only what Hydra wrote before the run failed (``.hydra/``, the job's log).

    A capture that fails its checks leaves no run folder behind; a folder with
    anything else in it (an earlier run's results, the user's files) is left as
    it is. Returns whether the folder is gone.
    """
    d = Path(out_dir)
    logname = f"{job_name}.log"
    try:
        entries = {p.name for p in d.iterdir()}
    except OSError:
        return not d.exists()
    if not entries <= {".hydra", logname}:
        return False
    hydra_dir = d / ".hydra"
    if hydra_dir.is_dir() and not {p.name for p in hydra_dir.iterdir()} <= {"config.yaml", "hydra.yaml", "overrides.yaml"}:
        return False
    root = logging.getLogger()
    for h in list(root.handlers):
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename).parent.resolve() == d.resolve():
            root.removeHandler(h)
            h.close()
    shutil.rmtree(hydra_dir, ignore_errors=True)
    try:
        (d / logname).unlink()
    except OSError:
        pass
    try:
        d.rmdir()
    except OSError:
        return False
    return True
