"""The job folders of sweeps: :func:`find_jobs` reads each into a :class:`Job` (config, metrics,
run info, why it is incomplete), :func:`expected_jobs` tells how many a sweep launches, :class:`_Groups`
groups the complete ones by scene and configuration, and :class:`Stat` is the mean +/- standard
deviation over a group's seeds."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Job", "find_jobs", "expected_jobs", "scene_label", "Stat"]

# keys that do not make a configuration: the seed varies within a cell, the rest do not change results
_NOT_SETTING = ("seed", "output", "resume", "device.threads")
DASH = "-"


@dataclass
class Job:
    """One job folder of a sweep."""

    dir: Path
    root: Path
    config: dict
    metrics: dict | None = None
    info: dict | None = None
    problem: str | None = None  # why the job does not count as complete (None: complete)
    setting: str = ""  # the config without seed/output/threads, as sorted JSON: the group key
    scene: str = ""

    @property
    def name(self) -> str:
        try:
            rel = self.dir.relative_to(self.root)
            return f"{self.root.name}/{rel}" if str(rel) != "." else self.root.name
        except ValueError:
            return str(self.dir)

    @property
    def scores(self) -> str:
        return str(self.config.get("scores", {}).get("name", "?"))

    @property
    def diffusion(self) -> str:
        return str(self.config.get("diffusion", {}).get("name", "?"))

    @property
    def seed(self):
        return self.config.get("seed")

    @property
    def complete(self) -> bool:
        return self.problem is None

    def metric(self, kind: str, joint: str, stat: str):
        try:
            v = self.metrics[kind][joint][stat]
        except (TypeError, KeyError):
            return None
        return None if v is None or not math.isfinite(v) else float(v)

    @property
    def fps(self):
        for src in (self.info, self.metrics):
            if src and src.get("fps"):
                return float(src["fps"])
        return None

    @property
    def ms_per_frame(self):
        return 1000.0 / self.fps if self.fps else None

    def stage_ms(self, stage: str):
        try:
            frames = self.info["frames"]
            n = frames[1] - frames[0] if isinstance(frames, list) else int(frames)
            return 1000.0 * float(self.info["stage_s"][stage]) / n if n > 0 else None
        except (TypeError, KeyError, ValueError):
            return None


# --------------------------------------------------------------------- reading


def _load_yaml(path: Path) -> dict:
    from omegaconf import OmegaConf

    node = OmegaConf.load(path)
    try:
        return OmegaConf.to_container(node, resolve=True)
    except Exception:  # an interpolation that needs Hydra's resolvers: keep it as written
        return OmegaConf.to_container(node, resolve=False)


def _load_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _setting(config: dict) -> dict:
    flat = _flatten(config)
    return {k: v for k, v in flat.items() if not any(k == n or k.startswith(n + ".") for n in _NOT_SETTING)}


def scene_label(config: dict) -> str:
    """A short name of the capture a config tracks: ``default``, ``occlusion``, ``home-12f``, a folder's name; plus the frame range."""
    c = config.get("capture", {}) or {}
    if c.get("path"):
        base = Path(str(c["path"])).name or str(c["path"])
    elif c.get("preset"):
        base = str(c["preset"])
        if c.get("scene_frames"):
            base += f"-{c['scene_frames']}f"
        if c.get("scene_seed"):
            base += f"-s{c['scene_seed']}"
    else:
        base = "default"
    start, frames = int(c.get("start") or 0), c.get("frames")
    if frames:
        base += f" (frames {start}-{start + int(frames) - 1})"
    elif start:
        base += f" (from frame {start})"
    return base



def _hash_ok(config: dict, info: dict) -> bool:
    try:
        from omegaconf import OmegaConf

        from ..track import config_hash

        return config_hash(OmegaConf.create(config)) == info.get("config_hash")
    except Exception:  # pragma: no cover - a config the tracker cannot hash: do not judge it
        return True


def find_jobs(roots) -> list[Job]:
    """Every job folder (one holding ``.hydra/config.yaml``) under the folders ``roots``."""
    jobs, seen = [], set()
    for root in roots:
        root = Path(root)
        cands = [root] if (root / ".hydra" / "config.yaml").is_file() else []
        cands += sorted(p.parent.parent for p in root.rglob(".hydra/config.yaml") if p.parent.parent != root)
        for d in cands:
            key = d.resolve()
            if key in seen:
                continue
            seen.add(key)
            jobs.append(_read_job(d, root))
    return jobs


def _read_job(d: Path, root: Path) -> Job:
    try:
        config = _load_yaml(d / ".hydra" / "config.yaml")
    except Exception as e:
        return Job(d, root, {}, problem=f"unreadable .hydra/config.yaml ({e})")
    job = Job(d, root, config)
    job.metrics = _load_json(d / "metrics.json")
    job.info = _load_json(d / "run.json")
    job.setting = json.dumps(_setting(config), sort_keys=True, default=str)
    job.scene = scene_label(config)
    if job.info is None:
        job.problem = "not finished: no run.json (still running, failed or killed)"
    elif not job.info.get("complete"):
        fr = job.info.get("frames")
        job.problem = f"interrupted (frames {fr[0]}..{fr[1] - 1} tracked)" if isinstance(fr, list) else "interrupted"
    elif not _hash_ok(config, job.info):
        job.problem = "results are of another config (.hydra/config.yaml was rewritten by a later, unfinished run)"
    elif job.metrics is None:
        job.problem = "no metrics.json (capture without ground truth)"
    return job


def expected_jobs(root: Path) -> int | None:
    """How many jobs the sweep in ``root`` launches (None if unknown): from its ``multirun.yaml``
    (the basic sweeper), or the ``n_trials`` of an Optuna search (which writes no multirun.yaml)."""
    from omegaconf import OmegaConf

    path = Path(root) / "multirun.yaml"
    if not path.is_file():
        try:  # an Optuna search: any trial's .hydra/hydra.yaml holds the sweeper's settings
            first = next(Path(root).glob("*/.hydra/hydra.yaml"))
            hy = OmegaConf.load(first)
            if "optuna" in str(OmegaConf.select(hy, "hydra.sweeper._target_", default="")).lower():
                return int(OmegaConf.select(hy, "hydra.sweeper.n_trials"))
        except Exception:
            pass
        return None
    try:
        mr = OmegaConf.load(path)
        sweeper = OmegaConf.select(mr, "hydra.sweeper", default=None)
        target = str(OmegaConf.select(mr, "hydra.sweeper._target_", default="") or "")
        if "optuna" in target.lower():
            return int(sweeper.n_trials)
        if "basic" not in target.lower():
            return None
        from hydra.core.override_parser.overrides_parser import OverridesParser

        params = OmegaConf.to_container(sweeper.params, resolve=False) if sweeper.get("params") else {}
        ovs = [f"{k}={v}" for k, v in (params or {}).items()]
        task = list(OmegaConf.select(mr, "hydra.overrides.task", default=[]) or [])
        parser = OverridesParser.create()
        merged = {}
        for o in parser.parse_overrides(ovs) + parser.parse_overrides(task):
            merged[o.get_key_element()] = o  # the command line wins over the config's sweep
        n = 1
        for o in merged.values():
            if o.is_sweep_override():
                n *= len(list(o.sweep_string_iterator()))
        return n
    except Exception:
        return None


def _optuna_best(root: Path) -> str | None:
    """The best trial of an Optuna search (its ``optimization_results.yaml``), as text."""
    path = Path(root) / "optimization_results.yaml"
    if not path.is_file():
        return None
    try:
        d = _load_yaml(path)
        params = ", ".join(f"{k}={_short(v)}" for k, v in (d.get("best_params") or {}).items())
        return f"{params} (objective: mean Pelvis error {float(d['best_value']):.2f} cm)"
    except Exception:
        return None


# --------------------------------------------------------------------- statistics


@dataclass
class Stat:
    values: list = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self):
        return float(np.mean(self.values)) if self.values else None

    @property
    def std(self):
        return float(np.std(self.values, ddof=1)) if len(self.values) > 1 else None

    def fmt(self, digits: int = 1, unit: str = "") -> str:
        if not self.values:
            return DASH
        s = f"{self.mean:.{digits}f}"
        if self.std is not None:
            s += f" ± {self.std:.{digits}f}"
        return s + unit


def _stat(jobs, fn) -> Stat:
    vals = []
    for j in jobs:
        v = fn(j)
        if v is not None and math.isfinite(v):
            vals.append(float(v))
    return Stat(vals)


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------- groups


class _Groups:
    """Complete jobs grouped by scene and configuration."""

    def __init__(self, jobs: list[Job]):
        self.jobs = [j for j in jobs if j.complete]
        self.by_setting: dict[str, list[Job]] = defaultdict(list)
        for j in self.jobs:
            self.by_setting[j.setting].append(j)
        # the keys whose values differ between configurations of the same diffusion strategy (so that
        # the strategies' own defaults, 50 vs 200 particles, do not count), besides scene and scores
        by_diffusion = defaultdict(list)
        for k in self.by_setting:
            s = json.loads(k)
            by_diffusion[s.get("diffusion.name")].append(s)
        varying = set()
        for settings in by_diffusion.values():
            keys = {k for s in settings for k in s}
            varying |= {k for k in keys if len({json.dumps(s.get(k), default=str) for s in settings}) > 1}
        self.varying = sorted(varying)
        scenes: dict[str, int] = defaultdict(int)
        for j in self.jobs:
            scenes[j.scene] += 1
        # scenes with the most jobs first (the ablation before the occlusion scene), ties by name
        self.scenes = sorted(scenes, key=lambda s: (-scenes[s], s))

    def describe(self, setting: str, skip=("scores.name", "diffusion.name")) -> str:
        s = json.loads(setting)
        parts = [f"{k}={_short(s.get(k))}" for k in self.varying if k not in skip and not k.startswith("capture.")]
        return ", ".join(parts)

    def cell(self, scene: str, scores: str, diffusion: str) -> tuple[list[Job], str]:
        """The jobs of one table cell; and a note when several configurations fall into it."""
        groups = [g for g in self.by_setting.values() if g[0].scene == scene and g[0].scores == scores and g[0].diffusion == diffusion]
        if not groups:
            return [], ""
        groups.sort(key=lambda g: (-len(g), g[0].setting))
        note = ""
        if len(groups) > 1:
            note = f"{scores}/{diffusion} on {scene}: {len(groups)} configurations; the cell shows the one with most runs ({self.describe(groups[0][0].setting) or 'first'}); all are under Configurations"
        return groups[0], note

    def common_n(self, scene: str) -> int:
        ns = [len(g) for g in self.by_setting.values() if g[0].scene == scene]
        return max(ns) if ns else 0
