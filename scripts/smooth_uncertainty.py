#!/usr/bin/env python
"""What offline smoothing does to the errors, and how the per-joint spread goes with the error (issue #14).

    python scripts/accuracy_suite.py --jobs 1 --label smooth -- output.smooth=butterworth
    python scripts/smooth_uncertainty.py outputs/suite/smooth --cutoffs 3,4,5,6,8,10 --json smooth.json

Reads the run folders ``<suite>/<scene>-<body>/`` that ``mocap-track`` wrote (``trajectory_raw.trc``
or, without smoothing, ``trajectory.trc``; ``states.csv``; ``uncertainty.csv``; ``run.json`` for the
capture and the frames) and the capture's ``ground_truth.trc``, then per body model:

- **smoothing**: the raw trajectory smoothed again here at each cut-off (``mocap_torch.smooth``, the
  same runs, unseen and restart frames as ``mocap-track``), and the mean 3D error of Pelvis, LKnee,
  LAnkle and the MPJPE (all the model's joints), per scene and averaged over the scenes (the suite's
  overall row), raw and smoothed over the same frames; and the error the same filter puts on the
  ground truth itself (what a cut-off costs a perfect trajectory);
- **uncertainty**: Pearson and Spearman correlation between the spread (cm, ``uncertainty.csv``) and
  the 3D error (cm) of the raw trajectory, pooled over every frame and joint of every scene; also
  within each joint, within each scene, per frame (mean spread vs mean error over the joints), and
  the mean error per spread quartile.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mocap_torch.capture import read_trc  # noqa: E402
from mocap_torch.metrics import joint_errors  # noqa: E402
from mocap_torch.smooth import SmoothSettings, smooth_trajectory  # noqa: E402

KEY = ("Pelvis", "LKnee", "LAnkle")


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def load_run(run: Path, spread_file: str = "uncertainty.csv") -> dict | None:
    """One run's raw trajectory, truth, flags and spreads, or None where something is missing."""
    info_p = run / "run.json"
    if not info_p.is_file():
        return None
    info = json.loads(info_p.read_text())
    raw_p = run / "trajectory_raw.trc"
    traj = read_trc(raw_p if raw_p.is_file() else run / "trajectory.trc")
    truth = read_trc(Path(info["capture"]) / "ground_truth.trc")
    a, b = info["frames"]
    names = [n for n in traj.names if n in truth.names]
    est = np.stack([traj.xyz[:, traj.index(n)] for n in names], 1)
    tru = np.stack([truth.xyz[a:b, truth.index(n)] for n in names], 1)
    states = _csv(run / "states.csv")
    sp = None
    if (run / spread_file).is_file():
        rows = _csv(run / spread_file)
        sp = np.array([[float(r[f"{n}_cm"]) if r[f"{n}_cm"] else np.nan for n in names] for r in rows])
    fps = float(traj.rate)
    return {
        "name": run.name, "names": names, "raw": est, "truth": tru, "fps": fps, "spread": sp,
        "unseen": np.array([r["flag"] == "unseen" for r in states]), "restart": np.array([r["reinitialised"] == "1" for r in states]),
        "metrics": json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").is_file() else None,
    }  # fmt: skip


def _means(err: np.ndarray, names: list[str], rows: np.ndarray) -> dict:
    e = err[rows]
    out = {j: float(np.nanmean(e[:, names.index(j)])) for j in KEY if j in names}
    out["mpjpe_mm"] = float(np.nanmean(e)) * 10.0
    return out


def smoothing_table(runs: list[dict], cutoffs: list[float], order: int) -> dict:
    """Per scene and overall: the raw and smoothed mean errors, on the frames the smoothed trajectory holds."""
    per = {}
    for r in runs:
        raw_err = joint_errors(r["raw"], r["truth"])
        row = {}
        for c in cutoffs:
            sm = smooth_trajectory(r["raw"], r["fps"], SmoothSettings("butterworth", c, order), unseen=r["unseen"], restart=r["restart"])
            err = joint_errors(sm.joints, r["truth"])
            rows = np.isfinite(sm.joints).all((1, 2))
            row[f"{c:g}"] = _means(err, r["names"], rows)
            # what the same filter costs a perfect trajectory: the ground truth smoothed, against itself
            gt = smooth_trajectory(r["truth"], r["fps"], SmoothSettings("butterworth", c, order), unseen=r["unseen"], restart=r["restart"])
            row[f"truth {c:g}"] = _means(joint_errors(gt.joints, r["truth"]), r["names"], rows)
            row.setdefault("raw_same_frames", _means(raw_err, r["names"], rows))
            row.setdefault("frames_empty", int((~rows).sum()))
        row["raw"] = _means(raw_err, r["names"], np.ones(len(raw_err), bool))
        per[r["name"]] = row
    keys = ["raw", "raw_same_frames", *(f"{c:g}" for c in cutoffs), *(f"truth {c:g}" for c in cutoffs)]
    overall = {k: {m: float(np.mean([per[n][k][m] for n in per])) for m in per[next(iter(per))][k]} for k in keys}
    better = {f"{c:g}": int(sum(per[n][f"{c:g}"]["mpjpe_mm"] < per[n]["raw_same_frames"]["mpjpe_mm"] for n in per)) for c in cutoffs}
    return {"per_scene": per, "overall": overall, "scenes_mpjpe_improved": better, "scenes": len(per), "order": order}


def correlations(runs: list[dict]) -> dict:
    """Spread vs raw error over (frame, joint), pooled and within joints / scenes / per frame."""
    S, E, J, R = [], [], [], []
    frame_s, frame_e = [], []
    for k, r in enumerate(runs):
        if r["spread"] is None:
            continue
        err = joint_errors(r["raw"], r["truth"])
        ok = np.isfinite(err) & np.isfinite(r["spread"])
        S.append(r["spread"][ok])
        E.append(err[ok])
        J.append(np.broadcast_to(np.arange(len(r["names"])), err.shape)[ok])
        R.append(np.full(ok.sum(), k))
        fr = ok.all(1)
        frame_s.append(r["spread"][fr].mean(1))
        frame_e.append(err[fr].mean(1))
    if not S:
        return {}
    S, E, J, R = map(np.concatenate, (S, E, J, R))
    names = runs[0]["names"]

    def pr(x, y):
        if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
            return {"pearson": None, "spearman": None, "n": int(len(x))}
        return {"pearson": float(stats.pearsonr(x, y)[0]), "spearman": float(stats.spearmanr(x, y)[0]), "n": int(len(x))}

    within_joint = {names[j]: pr(S[J == j], E[J == j]) for j in np.unique(J)}
    within_scene = {runs[k]["name"]: pr(S[R == k], E[R == k]) for k in np.unique(R)}
    bins = np.empty(len(S), int)
    bins[np.argsort(S, kind="stable")] = np.arange(len(S)) * 4 // len(S)  # quartiles by rank (ties split)
    quart = [{"spread_cm": [float(S[bins == b].min()), float(S[bins == b].max())], "error_cm_mean": float(E[bins == b].mean()),
              "share_over_10cm": float((E[bins == b] > 10).mean())} for b in range(4)]  # fmt: skip

    def avg(d, key):
        v = [x[key] for x in d.values() if x[key] is not None]
        return float(np.mean(v)) if v else None

    return {
        "pooled": pr(S, E),
        "within_joint_mean": {"pearson": avg(within_joint, "pearson"), "spearman": avg(within_joint, "spearman")},
        "within_scene_mean": {"pearson": avg(within_scene, "pearson"), "spearman": avg(within_scene, "spearman")},
        "per_frame": pr(np.concatenate(frame_s), np.concatenate(frame_e)),
        "within_joint": within_joint,
        "within_scene": within_scene,
        "quartiles": quart,
    }


def _f(x, nd=1):
    return "-" if x is None else f"{x:.{nd}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", help="a suite label's folder: outputs/suite/<label>")
    ap.add_argument("--cutoffs", default="3,4,5,6,8,10", help="Hz, comma separated")
    ap.add_argument("--order", type=int, default=4)
    ap.add_argument("--spread-file", default="uncertainty.csv")
    ap.add_argument("--only", default=None, help="scene name prefixes, comma separated (default: the held-out scenes, D0 left out)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cutoffs = [float(c) for c in args.cutoffs.split(",")]
    root = Path(args.suite)
    result = {}
    for body in ("paper8", "full"):
        want = tuple(w.strip() for w in args.only.split(",")) if args.only else None
        paths = [p for p in sorted(root.glob(f"*-{body}")) if (p.name.startswith(want) if want else not p.name.startswith("D0"))]
        runs = [r for p in paths if (r := load_run(p, args.spread_file))]
        if not runs:
            continue
        sm = smoothing_table(runs, cutoffs, args.order)
        co = correlations(runs)
        result[body] = {"smoothing": sm, "uncertainty": co}
        print(f"== {body}: {len(runs)} scenes (mean over scenes of each scene's mean; cm, MPJPE mm)")
        print(f"{'trajectory':<24} {'Pelvis':>7} {'LKnee':>7} {'LAnkle':>7} {'MPJPE':>7}  scenes better (MPJPE)")
        for k in ["raw", "raw_same_frames", *(f"{c:g}" for c in cutoffs), *(f"truth {c:g}" for c in cutoffs)]:
            o = sm["overall"][k]
            label = {"raw": "raw (all frames)", "raw_same_frames": "raw (frames kept)"}.get(k, f"butterworth {k} Hz")
            if k.startswith("truth"):
                label = f"truth smoothed {k[6:]} Hz"
            extra = f"  {sm['scenes_mpjpe_improved'][k]}/{sm['scenes']}" if k in sm["scenes_mpjpe_improved"] else ""
            print(f"{label:<24} {_f(o.get('Pelvis'), 2):>7} {_f(o.get('LKnee'), 2):>7} {_f(o.get('LAnkle'), 2):>7} {_f(o['mpjpe_mm'], 1):>7}{extra}")
        empty = sum(v["frames_empty"] for v in sm["per_scene"].values())
        print(f"frames left empty (unseen, gaps): {empty}")
        for r in runs:  # the recomputed smoothing is the one mocap-track wrote
            m = r["metrics"] or {}
            s = m.get("smoothing") or {}
            if s.get("method") == "butterworth" and s.get("order") == args.order and f"{s['cutoff_hz']:g}" in sm["per_scene"][r["name"]]:
                mine = sm["per_scene"][r["name"]][f"{s['cutoff_hz']:g}"]["Pelvis"]
                if abs(mine - m["joints_cm"]["Pelvis"]["mean"]) > 1e-3:
                    print(f"  MISMATCH {r['name']}: Pelvis {mine:.4f} here, {m['joints_cm']['Pelvis']['mean']:.4f} in metrics.json")
        if co:
            p = co["pooled"]
            print(f"spread vs error, pooled over {p['n']} (frame, joint): Pearson {_f(p['pearson'], 2)}, Spearman {_f(p['spearman'], 2)}")
            for k in ("within_joint_mean", "within_scene_mean"):
                print(f"  {k.replace('_', ' ')}: Pearson {_f(co[k]['pearson'], 2)}, Spearman {_f(co[k]['spearman'], 2)}")
            f = co["per_frame"]
            print(f"  per frame (mean over joints): Pearson {_f(f['pearson'], 2)}, Spearman {_f(f['spearman'], 2)} (n {f['n']})")
            print("  per joint: " + ", ".join(f"{n} {_f(v['spearman'], 2)}" for n, v in co["within_joint"].items()))
            for i, qd in enumerate(co["quartiles"]):
                print(f"  spread quartile {i + 1} ({qd['spread_cm'][0]:.1f}-{qd['spread_cm'][1]:.1f} cm): error {qd['error_cm_mean']:.1f} cm, {qd['share_over_10cm']:.0%} over 10 cm")
        print()
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
