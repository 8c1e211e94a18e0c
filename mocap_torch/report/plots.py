"""The report's plots, per scene: bar charts of Tables I and II and of the cost (:func:`error_bars`,
``errors_<scene>.png``), and the 3D error over time with the occlusions shaded
(:func:`error_over_time`, ``error_over_time_<scene>.png``); each PNG is written atomically."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from ..capture._io import atomic_write
from .jobs import Job, _Groups, _stat
from .paper import ALL_SCORES, DIFFUSIONS, PAPER, SCORE_ROWS

__all__ = ["scene_plots", "error_bars", "error_over_time"]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_") or "scene"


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


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    """``fig`` as a PNG at ``path`` (through a temporary file and a rename), then closed."""
    import matplotlib.pyplot as plt

    atomic_write(path, lambda f: fig.savefig(f, dpi=100, format="png"))
    plt.close(fig)


def error_bars(out: Path, scene: str, G: _Groups) -> tuple[str, str] | None:
    """Tables I and II and the cost as bars, Ad vs Sd per score combination, the paper's means as ticks;
    ``(title, file name)``, or None without any of the table's configurations."""
    plt = _pyplot()
    present = [sc for sc in SCORE_ROWS if any(G.cell(scene, sc, d)[0] for d, _ in DIFFUSIONS)]
    if not present:
        return None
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
    name = f"errors_{_slug(scene)}.png"
    _save(fig, out / name)
    return f"errors per configuration, {scene}", name


def error_over_time(out: Path, scene: str, G: _Groups) -> tuple[str, str] | None:
    """Pelvis and LAnkle 3D error over time, mean over seeds per configuration (band +/- std), occlusions
    shaded; ``(title, file name)``, or None without any ``errors.csv``."""
    plt = _pyplot()
    series = []
    for sc in ALL_SCORES:
        for dname, dl in DIFFUSIONS:
            jobs_c, _ = G.cell(scene, sc, dname)
            got = [s for s in (_read_series(j, "Pelvis_cm") for j in jobs_c) if s is not None]
            got2 = [s for s in (_read_series(j, "LAnkle_cm") for j in jobs_c) if s is not None]
            if got:
                series.append((f"{sc} {dl}", got, got2, jobs_c))
    if not series:
        return None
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
    name = f"error_over_time_{_slug(scene)}.png"
    _save(fig, out / name)
    return f"error over time, {scene}", name


def scene_plots(out: Path, scene: str, G: _Groups) -> list[tuple[str, str]]:
    """Both plots of ``scene`` into ``out``: ``(title, file name)`` of each that was drawn."""
    return [p for p in (error_bars(out, scene, G), error_over_time(out, scene, G)) if p is not None]
