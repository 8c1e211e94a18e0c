"""The report's tables, one builder per table: each returns its Markdown lines and its CSV rows
(a :class:`Part`); :func:`mocap_torch.report.build_report` puts them together in order.

The per-scene tables (:func:`table1`, :func:`table2`, :func:`table3`, :func:`cost_table`) take the
grouped jobs and a scene; :func:`recovery_table`, :func:`configurations_table` and
:func:`jobs_table` cover every scene. :data:`CSV_HEADERS` names each CSV file and its columns.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .jobs import DASH, Job, Stat, _Groups, _optuna_best, _stat, expected_jobs
from .paper import ALL_SCORES, DIFFUSIONS, PAPER, SCORE_ROWS, TABLE3_JOINTS

__all__ = [
    "Part",
    "CSV_HEADERS",
    "preamble",
    "table1",
    "table2",
    "table3",
    "cost_table",
    "recovery_table",
    "ablation_table",
    "cue_table",
    "configurations_table",
    "jobs_table",
]

_PAIR_HEADER = ["scene", "scores", "diffusion", "runs", "mean", "mean_std", "max", "max_std", "paper_mean", "paper_max"]
CSV_HEADERS = {
    "table1.csv": _PAIR_HEADER,
    "table2.csv": _PAIR_HEADER,
    "table3.csv": ["scene", "joint", "runs", "mean_cm", "mean_cm_std", "max_cm", "max_cm_std", "paper_mean_cm", "paper_max_cm"],
    "cost.csv": ["scene", "scores", "diffusion", "particles", "runs", "ms_per_frame", "ms_per_frame_std", "likelihood_ms_per_frame", "observations_ms_per_frame", "relative_cost"],
    "recovery.csv": ["scene", "scores", "diffusion", "runs", "occlusions", "never", "recovery_s", "recovery_s_std", "paper_recovery_s"],
    "ablation.csv": ["body", "scores", "diffusion", "particles", "stage", "scenes", "pelvis_cm", "lknee_cm", "lankle_cm", "mpjpe_mm", "lankle_cm_worst", "worst_scene",
                     "recovery_s", "recovery_s_max", "never", "fps", "refine_ms_per_frame"],
    "cues.csv": ["body", "diffusion", "particles", "scores", "silhouette", "scenes", "pelvis_cm", "lknee_cm", "lankle_cm", "mpjpe_mm", "lankle_cm_worst", "worst_scene",
                 "fps", "person_found_rate", "person_used_rate", "likelihood_ms_per_frame", "failed_scenes"],
    "configurations.csv": ["scene", "scores", "diffusion", "settings", "runs", "pelvis_cm", "pelvis_cm_std", "pelvis_px", "pelvis_px_std", "lankle_px", "lankle_px_std", "ms_per_frame"],
    "jobs.csv": ["job", "complete", "problem", "scene", "scores", "diffusion", "seed", "particles", "pelvis_cm", "pelvis_px", "lankle_px", "fps", "version", "git_commit", "config_hash"],
}  # fmt: skip


class Part(NamedTuple):
    """One table of the report: its Markdown lines, its CSV rows, and notes for the end of the report."""

    md: list[str]
    rows: list[list]
    notes: tuple[str, ...] = ()


# --------------------------------------------------------------------- formatting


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


def _md_table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _num(x, digits=4):
    return "" if x is None else round(float(x), digits)


def _is_occlusion_scene(scene: str) -> bool:
    return scene.startswith("occlusion")


# --------------------------------------------------------------------- the tables


def preamble(roots: list[Path], jobs: list[Job], G: _Groups) -> list[str]:
    """The title and what a cell means."""
    md: list[str] = ["# mocap_torch: the paper's experiments reproduced", ""]
    md.append(f"Sweeps: {', '.join(f'`{r}`' for r in roots)}. Jobs found: {len(jobs)}, complete: {len(G.jobs)}.")
    md.append("Each cell: mean ± standard deviation over the seeds of one configuration (mean / max are a run's "
              "mean and maximum over its frames); `-`: no complete run. Columns marked *paper* are the published "
              "numbers (three real captures; ours: the scenes named below).")  # fmt: skip
    md.append("")
    return md


def _pixel_table(G: _Groups, scene: str, key: str, joint: str, title: str) -> Part:
    """Tables I and II: ``joint``'s pixel error, rows :data:`SCORE_ROWS`, columns Ad and Sd, the paper's beside."""
    n_common = G.common_n(scene)
    rows, rows_csv, notes = [], [], []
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
    md = [f"### {title}", ""]
    md += _md_table(["scores", "Ad", "Sd", "Ad (paper)", "Sd (paper)"], rows)
    md.append("")
    return Part(md, rows_csv, tuple(notes))


def table1(G: _Groups, scene: str) -> Part:
    """Table I: the torso (Pelvis) pixel error, mean / max."""
    return _pixel_table(G, scene, "table1", "Pelvis", "Table I: torso (Pelvis) position error in pixels, mean / max")


def table2(G: _Groups, scene: str) -> Part:
    """Table II: the left ankle pixel error, mean / max."""
    return _pixel_table(G, scene, "table2", "LAnkle", "Table II: left ankle position error in pixels, mean / max")


def table3(G: _Groups, scene: str) -> Part:
    """Table III: PCO with adaptive diffusion, the 3D error (cm) of :data:`TABLE3_JOINTS`."""
    n_common = G.common_n(scene)
    jobs_c, _ = G.cell(scene, "PCO", "adaptive")
    rows, rows_csv = [], []
    for joint in TABLE3_JOINTS:
        rows.append([joint, _pair(jobs_c, "joints_cm", joint, n_common=n_common), _paper_pair(PAPER["table3"][joint])])
        m = _stat(jobs_c, lambda j: j.metric("joints_cm", joint, "mean"))
        x = _stat(jobs_c, lambda j: j.metric("joints_cm", joint, "max"))
        p = PAPER["table3"][joint]
        rows_csv.append([scene, joint, m.n, _num(m.mean), _num(m.std), _num(x.mean), _num(x.std), p[0], p[1]])
    md = ["### Table III: PCO with adaptive diffusion, 3D error in cm, mean / max", ""]
    md += _md_table(["joint", "PCO Ad", "PCO Ad (paper)"], rows)
    md.append("")
    return Part(md, rows_csv)


def cost_table(G: _Groups, scene: str) -> Part:
    """The cost of each configuration (ms per frame, and of the likelihood and observation stages), and of adding C."""
    rows, ms, cost_rows = [], {}, []
    for sc in ALL_SCORES:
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
    md = ["### Cost per frame (ms per frame = 1000 / tracking fps)", ""]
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
    return Part(md, cost_rows)


def recovery_table(G: _Groups) -> Part:
    """The recovery after occlusion, Ad vs Sd, every scene (occlusion scenes first), the paper's beside."""
    md = ["## Recovery after occlusion", ""]
    md.append("Seconds from the end of each occlusion interval until the Pelvis error stays under 10 cm for 5 frames "
              "(metrics.json `recovery_s`); per run the mean over its occlusions that it recovered from, then mean ± std "
              "over seeds; *never*: occlusions (over all seeds) with no recovery before the end of the run.")  # fmt: skip
    md.append("")
    rows, rec_rows = [], []
    for scene in sorted(G.scenes, key=lambda s: (not _is_occlusion_scene(s), G.scenes.index(s))):
        for sc in ALL_SCORES:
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
    return Part(md, rec_rows)


# the stages of the ablation: what the tracker does after the filter (filter.refine, output.smooth)
STAGE_FILTER, STAGE_REFINE, STAGE_SMOOTH = "filter", "filter + refine", "filter + refine + smooth"


def _stages(job: Job) -> list[tuple[str, dict]]:
    """The ablation stages one job measures, each with its metrics: a smoothed run also holds the
    errors of its unsmoothed trajectory (``metrics.json`` ``raw``), so it measures two."""
    m = job.metrics or {}
    refine = str((job.config.get("filter") or {}).get("refine", "none"))
    smooth = str((job.config.get("output") or {}).get("smooth", "none"))
    before = STAGE_FILTER if refine == "none" else STAGE_REFINE
    if smooth == "none":
        return [(before, m)]
    after = "filter + smooth" if refine == "none" else STAGE_SMOOTH
    return ([(before, m["raw"])] if m.get("raw") else []) + [(after, m)]


def _scene_mean(per_scene: dict, fn) -> dict:
    """Per scene, the mean of ``fn(metrics, job)`` over its runs (the scenes where it is known)."""
    vals = {}
    for sc, items in per_scene.items():
        v = [x for x in (fn(m, j) for m, j in items) if x is not None and math.isfinite(x)]
        if v:
            vals[sc] = float(np.mean(v))
    return vals


def _joint_mean(name: str):
    return lambda m, j: ((m.get("joints_cm") or {}).get(name) or {}).get("mean")


def _mpjpe(m: dict, j=None):
    """The mean of all the joints' mean errors, mm."""
    means = [v.get("mean") for v in (m.get("joints_cm") or {}).values() if isinstance(v, dict) and v.get("mean") is not None]
    return 10.0 * float(np.mean(means)) if means else None


def _errors(per_scene: dict) -> tuple[dict, dict, dict, dict, str | None]:
    """Per scene, the mean Pelvis, LKnee, LAnkle (cm) and MPJPE (mm) over its runs, and the scene worst by LAnkle."""
    pel, kne, ank, mp = (_scene_mean(per_scene, f) for f in (_joint_mean("Pelvis"), _joint_mean("LKnee"), _joint_mean("LAnkle"), _mpjpe))
    return pel, kne, ank, mp, (max(ank, key=ank.get) if ank else None)


def _avg(d: dict):
    return float(np.mean(list(d.values()))) if d else None


def _fmt(x, digits: int = 1) -> str:
    return DASH if x is None else f"{x:.{digits}f}"


def ablation_table(G: _Groups) -> Part:
    """What each stage after the filter does, over every scene of the jobs (an accuracy suite):
    filter alone, + gradient refinement, + smoothing; per body model, scores and diffusion.

    Only the scenes that every stage of a (body, scores, diffusion) family covers count, so the
    rows of a family compare the same scenes. Empty unless the jobs span two scenes or more.
    """
    if len(G.scenes) < 2:
        return Part([], [])
    cells: dict[tuple, dict[str, list[tuple[dict, Job]]]] = defaultdict(lambda: defaultdict(list))
    for j in G.jobs:
        fam = (_body(j), j.scores, j.diffusion, _particles(j), _silhouette(j))
        for stage, m in _stages(j):
            cells[fam + (stage,)][j.scene].append((m, j))
    order = {STAGE_FILTER: 0, "filter + smooth": 1, STAGE_REFINE: 2, STAGE_SMOOTH: 3}
    rows, csv_rows = [], []
    fams = sorted({k[:5] for k in cells})
    for fam in fams:
        stages = sorted((k[5] for k in cells if k[:5] == fam), key=lambda s: order.get(s, 9))
        common = set.intersection(*(set(cells[fam + (s,)]) for s in stages))
        if len(common) < 2:
            continue
        for stage in stages:
            per_scene = {sc: cells[fam + (stage,)][sc] for sc in sorted(common)}
            pel, kne, ank, mp, worst = _errors(per_scene)
            fps = _scene_mean(per_scene, lambda m, j: j.fps)
            ref = _scene_mean(per_scene, lambda m, j: j.stage_ms("refine"))
            rec, never = [], 0
            for items in per_scene.values():
                for m, _ in items:
                    r = m.get("recovery_s") or []
                    never += sum(x is None for x in r)
                    rec += [float(x) for x in r if x is not None]

            body, scores, diffusion, particles, sil = fam
            dl = dict(DIFFUSIONS).get(diffusion, diffusion)
            rows.append([body, f"{scores} {dl} {particles}" + ("" if sil == "auto" else f", {sil} silhouettes"), stage, len(common), _fmt(_avg(pel)), _fmt(_avg(kne)), _fmt(_avg(ank)), _fmt(_avg(mp), 0),
                         DASH if worst is None else f"{ank[worst]:.1f} ({worst})", DASH if not rec else f"{np.mean(rec):.2f} / {max(rec):.2f}",
                         never, _fmt(_avg(fps)), _fmt(_avg(ref), 1) if stage != STAGE_FILTER else DASH])  # fmt: skip
            csv_rows.append([body, scores, diffusion, particles, stage, len(common), _num(_avg(pel)), _num(_avg(kne)), _num(_avg(ank)), _num(_avg(mp)),
                             _num(ank.get(worst) if worst else None), worst or "", _num(float(np.mean(rec)) if rec else None),
                             _num(max(rec) if rec else None), never, _num(_avg(fps)), _num(_avg(ref))])  # fmt: skip
    if not rows:
        return Part([], [])
    md = ["## Ablation: filter, refinement, smoothing", ""]
    md.append("Over the scenes that every stage of a row's family covers: the mean over scenes of each run's mean 3D error (cm); "
              "MPJPE is the mean of all the model's joints (mm); recovery: mean / max seconds over the occlusions recovered from, "
              "*never* how many were not; fps: the runs' tracking frames/s (run.json `fps`, the first frame's search included); "
              "refine: the refinement stage's ms per frame. A smoothed run (output.smooth) gives two rows: its unsmoothed "
              "trajectory's errors (metrics.json `raw`) and its smoothed one's.")  # fmt: skip
    md.append("")
    md += _md_table(["body", "configuration", "stage", "scenes", "Pelvis cm", "LKnee cm", "LAnkle cm", "MPJPE mm", "worst LAnkle cm",
                     "recovery s", "never", "fps", "refine ms / frame"], rows)  # fmt: skip
    md.append("")
    return Part(md, csv_rows)


def _silhouette(job: Job) -> str:
    """Where the job's silhouettes came from (``observe.silhouette``), ``auto`` resolved where run.json says."""
    src = str((job.config.get("observe") or {}).get("silhouette", "auto"))
    if src == "auto":
        return "auto + person" if (job.info or {}).get("person_model") else "auto"
    return src


def _body(job: Job) -> str:
    return str((job.config.get("body") or {}).get("name", "?"))


def _particles(job: Job) -> int:
    return int((job.config.get("diffusion") or {}).get("particles", 0))


def _person(job: Job, key: str):
    v = ((job.info or {}).get("person_model") or {}).get(key)
    return None if v is None else float(v)


def cue_table(G: _Groups) -> Part:
    """The person model's two uses over the scenes of the jobs (an accuracy suite, issue #15):
    PCO against PCOK (the 2D keypoint score K) and background difference against the person
    model's silhouettes, per body, diffusion and particle count.

    A family's rows compare the scenes that all its rows tracked to the end; the scenes that other
    rows have and a row lacks (its run failed, was interrupted or is missing) are named in its last
    column. Empty unless the jobs span two scenes or more and some family has two rows.
    """
    if len(G.scenes) < 2:
        return Part([], [])
    cells: dict[tuple, dict[str, Job]] = defaultdict(dict)
    for j in G.jobs:
        if j.metrics:
            cells[(_body(j), j.diffusion, _particles(j), j.scores, _silhouette(j))][j.scene] = j
    rows, csv_rows = [], []
    for fam in sorted({k[:3] for k in cells}):
        keys = sorted(k for k in cells if k[:3] == fam)
        if len(keys) < 2:
            continue
        common = sorted(set.intersection(*(set(cells[k]) for k in keys)))
        if len(common) < 2:
            continue
        for key in keys:
            per = {sc: [(cells[key][sc].metrics, cells[key][sc])] for sc in common}
            pel, kne, ank, mp, worst = _errors(per)
            fps = _scene_mean(per, lambda m, j: j.fps)
            found = _scene_mean(per, lambda m, j: _person(j, "found_rate"))
            used = _scene_mean(per, lambda m, j: _person(j, "used_rate"))
            kms = _scene_mean(per, lambda m, j: j.stage_ms("likelihood"))
            body, diffusion, particles, scores, sil = key
            dl = dict(DIFFUSIONS).get(diffusion, diffusion)
            fails = sorted(set().union(*(set(cells[k]) for k in keys)) - set(cells[key]))
            rows.append([body, f"{dl} {particles}", scores, sil, len(common), _fmt(_avg(pel)), _fmt(_avg(kne)), _fmt(_avg(ank)), _fmt(_avg(mp), 0),
                         DASH if worst is None else f"{ank[worst]:.1f} ({worst})", _fmt(_avg(fps)),
                         DASH if not found else f"{100 * _avg(found):.0f} / {100 * _avg(used):.0f}" if used else f"{100 * _avg(found):.0f} / -",
                         DASH if not kms else f"{_avg(kms):.1f}", ", ".join(fails) or DASH])  # fmt: skip
            csv_rows.append([body, diffusion, particles, scores, sil, len(common), _num(_avg(pel)), _num(_avg(kne)), _num(_avg(ank)), _num(_avg(mp)),
                             _num(ank.get(worst) if worst else None), worst or "", _num(_avg(fps)), _num(_avg(found)), _num(_avg(used)),
                             _num(_avg(kms)), " ".join(fails)])  # fmt: skip
    if not rows:
        return Part([], [])
    md = ["## Cues: PCO against PCOK, background against person silhouettes", ""]
    md.append("Over the scenes that every row of a family (body, diffusion, particles) tracked: the mean over scenes of each run's mean 3D "
              "error (cm); MPJPE, the mean of all the model's joints (mm); fps, the runs' tracking frames/s (run.json `fps`); person "
              "found / used, the % of views in which the person model found the subject and in which the tracker used it (it agreed "
              "with the estimate, or before an estimate with the other cameras); likelihood ms / frame, the scores' stage (K's cost is its difference between PCO and PCOK); not tracked: "
              "the scenes a row lacks (its run failed or is missing). The person model's own cost is paid once per capture before "
              "tracking and cached; scripts/bench_rig.py measures it.")  # fmt: skip
    md.append("")
    md += _md_table(["body", "diffusion", "scores", "silhouettes", "scenes", "Pelvis cm", "LKnee cm", "LAnkle cm", "MPJPE mm", "worst LAnkle cm",
                     "fps", "person found / used %", "likelihood ms / frame", "not tracked"], rows)  # fmt: skip
    md.append("")
    return Part(md, csv_rows)


def configurations_table(G: _Groups) -> Part:
    """Every configuration, per scene best Pelvis error first (the ranking of a temperature sweep)."""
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
    md = ["## Configurations, best Pelvis error first", ""]
    if conf_rows:
        md += _md_table(["scene", "scores", "diffusion", "settings", "runs", "Pelvis cm", "Pelvis px", "LAnkle px", "ms / frame"], [r[2] for r in conf_rows])
    else:
        md.append(DASH)
    md.append("")
    return Part(md, conf_csv)


def jobs_table(roots: list[Path], jobs: list[Job], G: _Groups, notes: list[str]) -> Part:
    """The jobs: missing and incomplete ones, the provenance of the runs, the ``notes`` of the tables; one CSV row per job."""
    md = ["## Jobs", ""]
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
    rows = [[j.name, int(j.complete), j.problem or "", j.scene, j.scores, j.diffusion, j.seed, (j.config.get("diffusion") or {}).get("particles"),
             _num(j.metric("joints_cm", "Pelvis", "mean")), _num(j.metric("pixels", "Pelvis", "mean")), _num(j.metric("pixels", "LAnkle", "mean")),
             _num(j.fps), (j.info or {}).get("version", ""), (j.info or {}).get("git_commit", ""), (j.info or {}).get("config_hash", "")] for j in jobs]  # fmt: skip
    return Part(md, rows)
