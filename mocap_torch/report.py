"""``mocap-report``: the paper's tables and plots from the job folders of one or more sweeps.

Run ``mocap-report SWEEP_DIR [SWEEP_DIR ...] [--out DIR]``. Every folder under
the sweep folders that holds a ``.hydra/config.yaml`` is a job; its
``metrics.json`` (errors), ``run.json`` (speed, stage timings, version, git
commit, seed, completeness), ``errors.csv`` and ``states.csv`` (errors over
time) are read. Jobs are grouped by their whole config less the seed (and the
output and thread settings): each group is one configuration, and each table
cell is the mean +/- standard deviation over its seeds. Into ``--out``
(default ``SWEEP_DIR/report``) it writes:

- ``report.md``: per scene Table I (Pelvis pixel error, mean / max; rows PCO,
  PC, PO; columns Ad, Sd), Table II (LAnkle pixels), Table III (PCO with
  adaptive diffusion: 3D cm for Pelvis, LKnee, LAnkle), the cost of each
  configuration (ms per frame) and of adding the chamfer score C, the
  recovery after occlusion (Ad vs Sd, seconds, how many never recovered),
  every configuration ranked (for temperature sweeps), the incomplete jobs,
  and the provenance of the runs; the paper's published numbers stand
  beside ours in columns labelled "paper";
- ``table1.csv``, ``table2.csv``, ``table3.csv``, ``cost.csv``,
  ``recovery.csv``, ``configurations.csv``, ``jobs.csv``;
- ``errors_<scene>.png`` (bar charts with std) and
  ``error_over_time_<scene>.png`` (mean over seeds, occlusions shaded).

A partial sweep is fine: missing cells read ``-`` and the report lists the
jobs that are incomplete and, where the sweep's ``multirun.yaml`` tells how
many jobs it launches, how many are missing.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["PAPER", "Job", "find_jobs", "build_report", "main"]

# The paper's published numbers (shared/method.md), the "paper" reference columns.
PAPER = {
    # Table I: torso (Pelvis) position error in pixels, (mean, max)
    "table1": {
        ("PCO", "adaptive"): (8.2, 15.5), ("PCO", "static"): (12.9, 26.0),
        ("PC", "adaptive"): (12.8, 23.9), ("PC", "static"): (13.2, 25.3),
        ("PO", "adaptive"): (13.2, 26.5), ("PO", "static"): (13.3, 24.32),
    },
    # Table II: left ankle position error in pixels, (mean, max)
    "table2": {
        ("PCO", "adaptive"): (11.9, 41.1), ("PCO", "static"): (14.7, 59.4),
        ("PC", "adaptive"): (16.8, 63.2), ("PC", "static"): (16.8, 61.5),
        ("PO", "adaptive"): (12.6, 45.3), ("PO", "static"): (14.4, 62.2),
    },
    # Table III: PCO with adaptive diffusion, 3D error in cm, (mean, max)
    "table3": {"Pelvis": (8.0, 14.8), "LKnee": (9.0, 19.5), "LAnkle": (11.1, 39.9)},
    # recovery after occlusion, seconds (virtual occlusion scene, all three scores)
    "recovery_s": {"adaptive": 0.52, "static": 2.08},
    # particle counts of the paper's runs
    "particles": {"adaptive": 50, "static": 200},
    # "adding the distance map to the silhouette improves tracking at about 15 % more computation"
    "c_cost": 0.15,
}  # fmt: skip

SCORE_ROWS = ("PCO", "PC", "PO")
DIFFUSIONS = (("adaptive", "Ad"), ("static", "Sd"))
TABLE3_JOINTS = ("Pelvis", "LKnee", "LAnkle")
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


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_") or "scene"


def _hash_ok(config: dict, info: dict) -> bool:
    try:
        from omegaconf import OmegaConf

        from .track import config_hash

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


def _pair(jobs, kind, joint, digits=1, n_common=None) -> str:
    m = _stat(jobs, lambda j: j.metric(kind, joint, "mean"))
    x = _stat(jobs, lambda j: j.metric(kind, joint, "max"))
    if not m.values:
        return DASH
    s = f"{m.fmt(digits)} / {x.fmt(digits)}"
    if n_common is not None and m.n != n_common:
        s += f" (n={m.n})"
    return s


def _paper_num(x: float) -> str:
    """A published number as printed in the paper: at least one decimal (26.0, 24.32)."""
    t = f"{x:.2f}".rstrip("0")
    return t + "0" if t.endswith(".") else t


def _paper_pair(p) -> str:
    return DASH if p is None else f"{_paper_num(p[0])} / {_paper_num(p[1])}"


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------- report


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


def _md_table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _write_csv(path: Path, header, rows) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def _num(x, digits=4):
    return "" if x is None else round(float(x), digits)


def _is_occlusion_scene(scene: str) -> bool:
    return scene.startswith("occlusion")


def build_report(roots, out: str | Path, plots: bool = True) -> dict:
    """Read the sweeps in ``roots``; write ``report.md``, the CSVs and the plots into ``out``; return a summary."""
    roots = [Path(r) for r in roots]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = find_jobs(roots)
    G = _Groups(jobs)
    md: list[str] = ["# mocap_torch: the paper's experiments reproduced", ""]
    md.append(f"Sweeps: {', '.join(f'`{r}`' for r in roots)}. Jobs found: {len(jobs)}, complete: {len(G.jobs)}.")
    md.append("Each cell: mean ± standard deviation over the seeds of one configuration (mean / max are a run's "
              "mean and maximum over its frames); `-`: no complete run. Columns marked *paper* are the published "
              "numbers (three real captures; ours: the scenes named below).")  # fmt: skip
    md.append("")
    notes: list[str] = []
    t1, t2, t3, cost_rows, rec_rows = [], [], [], [], []

    for scene in G.scenes:
        n_common = G.common_n(scene)
        md += [f"## Scene: {scene}", ""]
        # Tables I and II
        for key, joint, title, rows_csv in (
            ("table1", "Pelvis", "Table I: torso (Pelvis) position error in pixels, mean / max", t1),
            ("table2", "LAnkle", "Table II: left ankle position error in pixels, mean / max", t2),
        ):
            rows = []
            for sc in SCORE_ROWS:
                row = [sc]
                for dname, _ in DIFFUSIONS:
                    jobs_c, note = G.cell(scene, sc, dname)
                    if note:
                        notes.append(note)
                    row.append(_pair(jobs_c, "pixels", joint, n_common=n_common))
                    m = _stat(jobs_c, lambda j: j.metric("pixels", joint, "mean"))
                    x = _stat(jobs_c, lambda j: j.metric("pixels", joint, "max"))
                    p = PAPER[key].get((sc, dname))
                    rows_csv.append([scene, sc, dname, m.n, _num(m.mean), _num(m.std), _num(x.mean), _num(x.std), p[0], p[1]])
                row += [_paper_pair(PAPER[key].get((sc, d))) for d, _ in DIFFUSIONS]
                rows.append(row)
            md += [f"### {title}", ""]
            md += _md_table(["scores", "Ad", "Sd", "Ad (paper)", "Sd (paper)"], rows)
            md.append("")
        # Table III
        jobs_c, _ = G.cell(scene, "PCO", "adaptive")
        rows = []
        for joint in TABLE3_JOINTS:
            rows.append([joint, _pair(jobs_c, "joints_cm", joint, n_common=n_common), _paper_pair(PAPER["table3"][joint])])
            m = _stat(jobs_c, lambda j: j.metric("joints_cm", joint, "mean"))
            x = _stat(jobs_c, lambda j: j.metric("joints_cm", joint, "max"))
            p = PAPER["table3"][joint]
            t3.append([scene, joint, m.n, _num(m.mean), _num(m.std), _num(x.mean), _num(x.std), p[0], p[1]])
        md += ["### Table III: PCO with adaptive diffusion, 3D error in cm, mean / max", ""]
        md += _md_table(["joint", "PCO Ad", "PCO Ad (paper)"], rows)
        md.append("")
        # cost
        rows, ms = [], {}
        for sc in ("PCO", "PC", "PO", "P", "CO", "C"):
            for dname, dl in DIFFUSIONS:
                jobs_c, _ = G.cell(scene, sc, dname)
                if not jobs_c:
                    continue
                t = _stat(jobs_c, lambda j: j.ms_per_frame)
                lik = _stat(jobs_c, lambda j: j.stage_ms("likelihood"))
                obs = _stat(jobs_c, lambda j: j.stage_ms("observations"))
                parts = sorted({int(j.config.get("diffusion", {}).get("particles", 0)) for j in jobs_c})
                ms[(sc, dname)] = t.mean
                rows.append([f"{sc} {dl}", "/".join(map(str, parts)), t.fmt(1), lik.fmt(1), obs.fmt(1), PAPER["particles"][dname]])
                cost_rows.append([scene, sc, dname, "/".join(map(str, parts)), t.n, _num(t.mean), _num(t.std), _num(lik.mean), _num(obs.mean)])
        md += ["### Cost per frame (ms per frame = 1000 / tracking fps)", ""]
        if rows:
            md += _md_table(["configuration", "particles", "ms / frame", "likelihood ms / frame", "observations ms / frame", "particles (paper)"], rows)
            md.append("")
            lines = []
            for with_c, without in (("PC", "P"), ("PCO", "PO")):
                for dname, dl in DIFFUSIONS:
                    a, b = ms.get((with_c, dname)), ms.get((without, dname))
                    rel = f"{100.0 * (a / b - 1.0):+.0f} %" if a and b else DASH
                    lines.append([f"{with_c} vs {without}", dl, rel, f"about +{100 * PAPER['c_cost']:.0f} %"])
                    cost_rows.append([scene, f"{with_c} vs {without}", dname, "", "", "", "", "", "", rel])
            md += ["Relative cost of adding the chamfer score C:", ""]
            md += _md_table(["comparison", "diffusion", "ours", "paper"], lines)
        else:
            md.append(DASH)
        md.append("")
        # error plots
        if plots:
            pngs = _plots(out, scene, G)
            for title, name in pngs:
                md += [f"![{title}]({name})", ""]

    # recovery after occlusion
    md += ["## Recovery after occlusion", ""]
    md.append("Seconds from the end of each occlusion interval until the Pelvis error stays under 10 cm for 5 frames "
              "(metrics.json `recovery_s`); per run the mean over its occlusions that it recovered from, then mean ± std "
              "over seeds; *never*: occlusions (over all seeds) with no recovery before the end of the run.")  # fmt: skip
    md.append("")
    rows = []
    for scene in sorted(G.scenes, key=lambda s: (not _is_occlusion_scene(s), G.scenes.index(s))):
        for sc in ("PCO", "PC", "PO", "P", "CO", "C"):
            cells = [G.cell(scene, sc, d)[0] for d, _ in DIFFUSIONS]
            if not any(cells):
                continue
            row = [scene, sc]
            nev = []
            for (dname, _), jobs_c in zip(DIFFUSIONS, cells):
                per_run, never, events = [], 0, 0
                for j in jobs_c:
                    rec = (j.metrics or {}).get("recovery_s") or []
                    events += len(rec)
                    never += sum(r is None for r in rec)
                    ok = [r for r in rec if r is not None]
                    if ok:
                        per_run.append(float(np.mean(ok)))
                s = Stat(per_run)
                row.append((s.fmt(2, " s") if s.values else "never") if events else ("no occlusion" if jobs_c else DASH))
                nev.append(f"{never} of {events}" if jobs_c else DASH)
                rec_rows.append([scene, sc, dname, len(jobs_c), events, never, _num(s.mean), _num(s.std),
                                 PAPER["recovery_s"][dname] if _is_occlusion_scene(scene) and sc == "PCO" else ""])  # fmt: skip
            paper = [f"{PAPER['recovery_s'][d]:.2f} s" if _is_occlusion_scene(scene) and sc == "PCO" else "" for d, _ in DIFFUSIONS]
            rows.append(row + nev + paper)
    if rows:
        md += _md_table(["scene", "scores", "Ad", "Sd", "Ad never", "Sd never", "Ad (paper)", "Sd (paper)"], rows)
    else:
        md.append(DASH)
    md += ["", "The paper's numbers are for its virtual scene with obstacles (four cameras, all three scores): "
           "compare them with the `occlusion` scene's PCO row.", ""]  # fmt: skip

    # all configurations
    conf_rows, conf_csv = [], []
    for setting, g in G.by_setting.items():
        j0 = g[0]
        pel = _stat(g, lambda j: j.metric("joints_cm", "Pelvis", "mean"))
        pel_px = _stat(g, lambda j: j.metric("pixels", "Pelvis", "mean"))
        ank = _stat(g, lambda j: j.metric("pixels", "LAnkle", "mean"))
        t = _stat(g, lambda j: j.ms_per_frame)
        desc = G.describe(setting)
        conf_rows.append((j0.scene, pel.mean if pel.mean is not None else math.inf,
                          [j0.scene, j0.scores, j0.diffusion, desc or "", len(g), pel.fmt(1), pel_px.fmt(1), ank.fmt(1), t.fmt(1)]))  # fmt: skip
        conf_csv.append([j0.scene, j0.scores, j0.diffusion, desc, len(g), _num(pel.mean), _num(pel.std), _num(pel_px.mean), _num(pel_px.std), _num(ank.mean), _num(ank.std), _num(t.mean)])
    conf_rows.sort(key=lambda r: (G.scenes.index(r[0]), r[1]))
    md += ["## Configurations, best Pelvis error first", ""]
    if conf_rows:
        md += _md_table(["scene", "scores", "diffusion", "settings", "runs", "Pelvis cm", "Pelvis px", "LAnkle px", "ms / frame"], [r[2] for r in conf_rows])
    else:
        md.append(DASH)
    md.append("")

    # jobs: incomplete, missing, provenance
    md += ["## Jobs", ""]
    bad = [j for j in jobs if not j.complete]
    for r in roots:
        n_exp = expected_jobs(r)
        n_found = sum(1 for j in jobs if j.root == r)
        if n_exp is not None and n_found < n_exp:
            md.append(f"- `{r}`: {n_found} of the sweep's {n_exp} jobs have a folder; {n_exp - n_found} missing (not started yet, or failed before their folder was made).")
        elif n_exp is not None:
            md.append(f"- `{r}`: all {n_exp} jobs of the sweep have a folder.")
        elif not (r / "multirun.yaml").is_file():
            md.append(f"- `{r}`: {n_found} job folders (no multirun.yaml: the sweep's size is unknown).")
        best = _optuna_best(r)
        if best:
            md.append(f"- `{r}`: Optuna's best trial: {best}.")
    if bad:
        md += ["", f"Incomplete jobs ({len(bad)}), left out of the tables:", ""]
        md += [f"- `{j.name}`: {j.problem}" for j in bad]
    else:
        md += ["", "Every job folder found is complete."]
    md += ["", "Provenance (run.json of each complete job; the full config of each is in its `.hydra/config.yaml`):", ""]
    prov = defaultdict(set)
    for j in G.jobs:
        for k in ("version", "git_commit", "torch", "device", "threads"):
            prov[k].add(str((j.info or {}).get(k)))
    for k in ("version", "git_commit", "torch", "device", "threads"):
        md.append(f"- {k}: {', '.join(sorted(prov[k])) or DASH}")
    if len(prov["git_commit"]) > 1:
        md.append("- **the jobs ran from different commits**")
    if notes:
        md += ["", "Notes:", ""] + [f"- {n}" for n in dict.fromkeys(notes)]
    md.append("")

    (out / "report.md").write_text("\n".join(md))
    pair_header = ["scene", "scores", "diffusion", "runs", "mean", "mean_std", "max", "max_std", "paper_mean", "paper_max"]
    _write_csv(out / "table1.csv", pair_header, t1)
    _write_csv(out / "table2.csv", pair_header, t2)
    _write_csv(out / "table3.csv", ["scene", "joint", "runs", "mean_cm", "mean_cm_std", "max_cm", "max_cm_std", "paper_mean_cm", "paper_max_cm"], t3)
    _write_csv(out / "cost.csv", ["scene", "scores", "diffusion", "particles", "runs", "ms_per_frame", "ms_per_frame_std", "likelihood_ms_per_frame", "observations_ms_per_frame", "relative_cost"], cost_rows)
    _write_csv(out / "recovery.csv", ["scene", "scores", "diffusion", "runs", "occlusions", "never", "recovery_s", "recovery_s_std", "paper_recovery_s"], rec_rows)
    _write_csv(out / "configurations.csv", ["scene", "scores", "diffusion", "settings", "runs", "pelvis_cm", "pelvis_cm_std", "pelvis_px", "pelvis_px_std", "lankle_px", "lankle_px_std", "ms_per_frame"], conf_csv)
    _write_csv(
        out / "jobs.csv",
        ["job", "complete", "problem", "scene", "scores", "diffusion", "seed", "particles", "pelvis_cm", "pelvis_px", "lankle_px", "fps", "version", "git_commit", "config_hash"],
        [[j.name, int(j.complete), j.problem or "", j.scene, j.scores, j.diffusion, j.seed, (j.config.get("diffusion") or {}).get("particles"),
          _num(j.metric("joints_cm", "Pelvis", "mean")), _num(j.metric("pixels", "Pelvis", "mean")), _num(j.metric("pixels", "LAnkle", "mean")),
          _num(j.fps), (j.info or {}).get("version", ""), (j.info or {}).get("git_commit", ""), (j.info or {}).get("config_hash", "")] for j in jobs],
    )  # fmt: skip
    return {"jobs": len(jobs), "complete": len(G.jobs), "incomplete": [(j.name, j.problem) for j in bad], "scenes": G.scenes, "out": str(out)}


# --------------------------------------------------------------------- plots


def _read_series(job: Job, column: str):
    """``(times_s, values)`` of one errors.csv column (times from states.csv; 30 fps if unknown)."""
    try:
        with open(job.dir / "errors.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError:
        return None
    if not rows or column not in rows[0]:
        return None
    frames = np.array([int(r["frame"]) for r in rows])
    vals = np.array([float(r[column]) if r[column] not in ("", "nan") else np.nan for r in rows])
    fps = 30.0
    try:
        with open(job.dir / "states.csv", newline="") as fh:
            st = list(csv.DictReader(fh))
        if len(st) >= 2 and float(st[1]["time"]) > float(st[0]["time"]):
            fps = (int(st[1]["frame"]) - int(st[0]["frame"])) / (float(st[1]["time"]) - float(st[0]["time"]))
    except (OSError, KeyError, ValueError):
        pass
    return frames, vals, fps


def _plots(out: Path, scene: str, G: _Groups) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    slug = _slug(scene)
    # bar charts: Tables I and II and the cost, Ad vs Sd per score combination
    present = [sc for sc in SCORE_ROWS if any(G.cell(scene, sc, d)[0] for d, _ in DIFFUSIONS)]
    if present:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
        panels = (
            ("Pelvis pixel error (Table I)", "px", lambda j: j.metric("pixels", "Pelvis", "mean"), "table1"),
            ("LAnkle pixel error (Table II)", "px", lambda j: j.metric("pixels", "LAnkle", "mean"), "table2"),
            ("cost", "ms / frame", lambda j: j.ms_per_frame, None),
        )
        x = np.arange(len(present))
        w = 0.38
        colors = {"adaptive": "tab:blue", "static": "tab:orange"}
        for ax, (title, unit, fn, key) in zip(axes, panels):
            for k, (dname, dl) in enumerate(DIFFUSIONS):
                st = [_stat(G.cell(scene, sc, dname)[0], fn) for sc in present]
                means = [s.mean if s.mean is not None else np.nan for s in st]  # a missing cell: no bar
                errs = [s.std or 0.0 for s in st]
                xs = x + (k - 0.5) * w
                ax.bar(xs, means, w, yerr=errs, capsize=3, color=colors[dname], label=dl, alpha=0.85)
                if key:
                    ref = [PAPER[key].get((sc, dname), (np.nan,))[0] for sc in present]
                    ax.plot(xs, ref, "k_", ms=14, mew=2, label="paper" if k == 0 else None)
            ax.set_xticks(x, present)
            ax.set_ylabel(unit)
            ax.set_title(title, fontsize=10)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"{scene}: mean over seeds, bars ± std; black ticks: the paper's means", fontsize=10)
        fig.tight_layout()
        name = f"errors_{slug}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        made.append((f"errors per configuration, {scene}", name))
    # error over time: mean over seeds per configuration, occlusions shaded
    series = []
    for sc in ("PCO", "PC", "PO", "P", "CO", "C"):
        for dname, dl in DIFFUSIONS:
            jobs_c, _ = G.cell(scene, sc, dname)
            got = [s for s in (_read_series(j, "Pelvis_cm") for j in jobs_c) if s is not None]
            got2 = [s for s in (_read_series(j, "LAnkle_cm") for j in jobs_c) if s is not None]
            if got:
                series.append((f"{sc} {dl}", got, got2, jobs_c))
    if series:
        fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        occ, fps = [], 30.0
        for label, got, got2, jobs_c in series:
            for ax, data in zip(axes, (got, got2)):
                if not data:
                    continue
                n = min(len(s[1]) for s in data)
                fps = data[0][2]
                t = data[0][0][:n] / fps
                m = np.nanmean(np.stack([s[1][:n] for s in data]), 0)
                (line,) = ax.plot(t, m, lw=1.2, label=f"{label} (n={len(data)})")
                if len(data) > 1:
                    sd = np.nanstd(np.stack([s[1][:n] for s in data]), 0, ddof=1)
                    ax.fill_between(t, m - sd, m + sd, color=line.get_color(), alpha=0.12, lw=0)
            if not occ:
                for j in jobs_c:
                    if j.metrics and j.metrics.get("occlusions"):
                        start = int((j.config.get("capture") or {}).get("start") or 0)
                        occ = [(a + start, b + start) for a, b in j.metrics["occlusions"]]
                        break
        for ax, title in zip(axes, ("Pelvis 3D error (cm)", "LAnkle 3D error (cm)")):
            for a, b in occ:
                ax.axvspan(a / fps, b / fps, color="grey", alpha=0.3, lw=0)
            ax.axhline(10.0, color="k", ls=":", lw=0.8)
            ax.set_ylabel(title)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[0].set_title(f"{scene}: error over time, mean over seeds (band ± std; grey: occlusion intervals)", fontsize=10)
        axes[1].set_xlabel("time (s)")
        fig.tight_layout()
        name = f"error_over_time_{slug}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        made.append((f"error over time, {scene}", name))
    return made


# --------------------------------------------------------------------- command line


def main(argv=None, default_sweeps=None, default_out=None) -> int:
    """``mocap-report SWEEP_DIR [SWEEP_DIR ...] [--out DIR] [--no-plots]``."""
    ap = argparse.ArgumentParser(
        prog="mocap-report",
        description="Tables I-III, the occlusion recovery and the cost of each configuration (Markdown, CSV, PNG) from mocap-track sweep folders.",
    )
    ap.add_argument("sweeps", nargs="*", metavar="SWEEP_DIR", help="sweep folders (hydra.sweep.dir), e.g. outputs/sweeps/paper_ablation")
    ap.add_argument("--out", help="where to write report.md, the CSVs and the plots (default: SWEEP_DIR/report)")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    args = ap.parse_args(argv)
    sweeps = [Path(s) for s in (args.sweeps or default_sweeps or [])]
    if not sweeps:
        ap.error("name at least one SWEEP_DIR")
    missing = [s for s in sweeps if not s.is_dir()]
    for s in missing:
        print(f"mocap-report: {s} is not a folder: left out", file=sys.stderr)
    sweeps = [s for s in sweeps if s.is_dir()]
    if not sweeps or not find_jobs(sweeps):
        print("mocap-report: no job folder (with .hydra/config.yaml) found under " + ", ".join(map(str, sweeps or missing)), file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else (Path(default_out) if default_out else sweeps[0] / "report")
    summary = build_report(sweeps, out, plots=not args.no_plots)
    print(f"mocap-report: {summary['complete']} of {summary['jobs']} jobs complete; scenes: {', '.join(summary['scenes']) or '-'}")
    for name, problem in summary["incomplete"]:
        print(f"  incomplete: {name}: {problem}")
    print(f"report: {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
