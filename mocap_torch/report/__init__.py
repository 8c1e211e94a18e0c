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
  over jobs that span several scenes (an accuracy suite) the ablation of the
  stages after the filter (filter alone, + refinement, + smoothing; per body,
  scores and diffusion: errors, recovery, frames/s),
  every configuration ranked (for temperature sweeps), the incomplete jobs,
  and the provenance of the runs; the paper's published numbers stand
  beside ours in columns labelled "paper";
- ``table1.csv``, ``table2.csv``, ``table3.csv``, ``cost.csv``,
  ``recovery.csv``, ``ablation.csv``, ``configurations.csv``, ``jobs.csv``;
- ``errors_<scene>.png`` (bar charts with std) and
  ``error_over_time_<scene>.png`` (mean over seeds, occlusions shaded).

A partial sweep is fine: missing cells read ``-`` and the report lists the
jobs that are incomplete and, where the sweep's ``multirun.yaml`` tells how
many jobs it launches, how many are missing.

The package: :mod:`.paper` (the published numbers, the tables' layout), :mod:`.jobs`
(job folders read and grouped, statistics over seeds), :mod:`.tables` (one builder per
table), :mod:`.plots`, :mod:`.cli` (``main``); :func:`build_report` puts them together.
Every file is written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

from pathlib import Path

from ..capture._io import atomic_write_csv, atomic_write_text
from .cli import main
from .jobs import Job, _Groups, find_jobs
from .paper import PAPER
from .plots import scene_plots
from .tables import CSV_HEADERS, ablation_table, configurations_table, cost_table, cue_table, jobs_table, preamble, recovery_table, table1, table2, table3

__all__ = ["PAPER", "Job", "find_jobs", "build_report", "main"]


def build_report(roots, out: str | Path, plots: bool = True) -> dict:
    """Read the sweeps in ``roots``; write ``report.md``, the CSVs and the plots into ``out``; return a summary."""
    roots = [Path(r) for r in roots]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = find_jobs(roots)
    G = _Groups(jobs)
    md = preamble(roots, jobs, G)
    rows: dict[str, list] = {name: [] for name in CSV_HEADERS}
    notes: list[str] = []
    for scene in G.scenes:
        md += [f"## Scene: {scene}", ""]
        for name, table in (("table1.csv", table1), ("table2.csv", table2), ("table3.csv", table3), ("cost.csv", cost_table)):
            part = table(G, scene)
            md += part.md
            rows[name] += part.rows
            notes += part.notes
        if plots:
            for title, name in scene_plots(out, scene, G):
                md += [f"![{title}]({name})", ""]
    for name, part in (
        ("recovery.csv", recovery_table(G)),
        ("ablation.csv", ablation_table(G)),
        ("cues.csv", cue_table(G)),
        ("configurations.csv", configurations_table(G)),
        ("jobs.csv", jobs_table(roots, jobs, G, notes)),
    ):
        md += part.md
        rows[name] += part.rows

    atomic_write_text(out / "report.md", "\n".join(md))
    for name, header in CSV_HEADERS.items():
        atomic_write_csv(out / name, [header, *rows[name]])
    bad = [j for j in jobs if not j.complete]
    return {"jobs": len(jobs), "complete": len(G.jobs), "incomplete": [(j.name, j.problem) for j in bad], "scenes": G.scenes, "out": str(out)}
