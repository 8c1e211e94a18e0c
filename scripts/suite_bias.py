#!/usr/bin/env python
"""Where the accuracy suite's errors come from: the Pelvis height bias and the legs, per run (issue #13).

    python scripts/suite_bias.py outputs/suite/after [outputs/suite/baseline ...]

For every run folder of each suite label (``<label>/<scene>-<body>/``, the scene's
capture from the label's ``suite.json``), over the frames tracked:

- ``dz``: the mean signed error of the Pelvis height (cm; negative: the model sits too low);
- ``knee``: the correlation of the model's knee bend (the hip-knee-ankle angle, both
  legs) with the truth's; near 0 when the legs are tracked straight while the subject's bend;
- ``swap``: the share of frames where the left and right ankles are nearer the truth
  exchanged (left/right confusion);
- ``lost``: the share of frames with an ankle more than 30 cm off;
- ``away``: the share of frames where the model faces more than 90 degrees from the
  truth (its hip line seen from above: a front/back confusion), and ``away0`` whether
  it did so on the first frame (the search's pick).

Under each label's means, the held-out frames pooled by kind, each kind's share of the
frames and of the summed LAnkle error: ``away`` (facing away, as above), ``exchanged``
(the ankles nearer the truth exchanged, by 10 cm over both), ``one leg`` (one ankle
within 15 cm, the other nearer the first's truth than its own by 10 cm: both legs on
one), ``off`` (an ankle more than 15 cm off otherwise) and ``on`` (both within 15 cm).

Then, over the frames where the truth's Pelvis stands (slower than
0.1 m/s over 5 frames), how often the estimate's moves faster than 0.3 and 0.6 m/s over
the same 5 frames (the jitter that O's rule, ``filter.turn_speed``, may read as walking).

Last, the Pelvis across the floor against the truth one frame later, at its own frame and one
frame earlier, in the way back (the frames ``run.json``'s ``start_frames_taken`` says the run took
from the start pass tracked back to the first) and after it: a filter that trails the subject is
closer to the truth of the frame before in its own direction of time (one frame later on the way back).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mocap_torch.capture import read_trc  # noqa: E402


def _bend(xyz: np.ndarray, names: list[str], side: str) -> np.ndarray:
    """The knee's bend (rad, 0 straight) of frames ``xyz (F, J, 3)``."""
    h, k, a = (xyz[:, names.index(side + j)] for j in ("Hip", "Knee", "Ankle"))
    u, v = h - k, a - k
    c = (u * v).sum(-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1) + 1e-12)
    return np.pi - np.arccos(np.clip(c, -1.0, 1.0))


def run_bias(run: Path, truth_path: Path) -> dict | None:
    """The bias figures of one run folder against its capture's ground truth."""
    if not (run / "trajectory.trc").is_file():
        return None
    est, gt = read_trc(run / "trajectory.trc"), read_trc(truth_path)
    idx = np.asarray(est.frame_numbers) - 1
    names = list(est.names)
    g = gt.xyz[idx][:, [list(gt.names).index(n) for n in names]]
    e = est.xyz
    ok = np.isfinite(e).all((1, 2)) & np.isfinite(g).all((1, 2))
    e, g = e[ok], g[ok]
    p = names.index("Pelvis")
    out = {"frames": int(ok.sum()), "dz_cm": 100 * float(np.mean(e[:, p, 2] - g[:, p, 2]))}
    bends = [(_bend(e, names, s), _bend(g, names, s)) for s in ("L", "R")]
    be, bg = np.concatenate([b[0] for b in bends]), np.concatenate([b[1] for b in bends])
    out["knee_corr"] = float(np.corrcoef(be, bg)[0, 1]) if be.std() > 1e-9 and bg.std() > 1e-9 else None
    la, ra = names.index("LAnkle"), names.index("RAnkle")
    d = lambda a, b: np.linalg.norm(e[:, a] - g[:, b], axis=-1)  # noqa: E731  estimate's joint a against the truth's b
    lae, rae = d(la, la), d(ra, ra)
    same, swapped = lae + rae, d(la, ra) + d(ra, la)
    out["swap"] = float(np.mean(swapped < same))
    out["lost"] = float(np.mean(np.maximum(lae, rae) > 0.30))
    lh, rh = names.index("LHip"), names.index("RHip")
    facing = lambda x: np.arctan2(*(x[:, lh, :2] - x[:, rh, :2]).T[::-1])  # noqa: E731  the hip line's direction
    off = np.abs(np.remainder(facing(e) - facing(g) + np.pi, 2 * np.pi) - np.pi)
    out["away"], out["away0"] = float(np.mean(off > np.pi / 2)), bool(off[0] > np.pi / 2)
    # each frame's kind (the first that holds): away, exchanged, one leg, off, on
    one = ((d(la, ra) < lae - 0.1) & (rae < 0.15)) | ((d(ra, la) < rae - 0.1) & (lae < 0.15))
    out["kinds"] = np.select(
        [off > np.pi / 2, swapped < same - 0.1, one, np.maximum(lae, rae) > 0.15], ["away", "exchanged", "one leg", "off"], "on"
    )
    out["lankle"] = lae
    lag = 5  # O's displacement lag (filter.orientation_lag)
    speed = lambda x: np.linalg.norm(x[lag:, p, :2] - x[:-lag, p, :2], axis=-1) * est.rate / lag  # noqa: E731
    still = speed(g) < 0.1
    out["still_speeds"] = speed(e)[still] if len(e) > lag else np.zeros(0)
    # the pelvis across the floor against the truth one frame later, at its own frame and one frame earlier
    # (frame i's estimate against the truth's i + 1, i, i - 1), in the way back (the frames the run took from
    # the start pass tracked back to the first: run.json's start_frames_taken) and after it
    meta = run / "run.json"
    n = int(json.loads(meta.read_text()).get("start_frames_taken") or 0) if meta.is_file() else 0
    n = min(n, len(e))
    ep, gp = e[:, p, :2], g[:, p, :2]
    out["trail"] = {}
    for part, (lo, hi) in (("back", (0, n)), ("after", (n, len(e)))):
        if hi - lo >= 3:
            a, b = ep[lo:hi], gp[lo:hi]
            out["trail"][part] = (
                np.linalg.norm(a[:-1] - b[1:], axis=-1), np.linalg.norm(a - b, axis=-1), np.linalg.norm(a[1:] - b[:-1], axis=-1)
            )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("suites", nargs="+", help="suite label folders (outputs/suite/<label>)")
    args = ap.parse_args(argv)
    for suite in map(Path, args.suites):
        meta = json.loads((suite / "suite.json").read_text())
        paths = {s["name"]: Path(s["path"]) for s in meta["scenes"] if s.get("path")}
        print(f"== {suite.name}  ({' '.join(meta.get('overrides') or []) or 'defaults'})")
        print(f"{'run':28} {'dz cm':>7} {'knee r':>7} {'swap':>6} {'lost':>6} {'away':>6} {'away0':>6}")
        rows = {}
        for run in sorted(p for p in suite.iterdir() if p.is_dir() and (p / "run.json").is_file()):
            scene = next((n for n in paths if run.name.startswith(n + "-")), None)
            if scene is None:
                continue
            r = run_bias(run, paths[scene] / "ground_truth.trc")
            if r is None:
                continue
            rows[run.name] = r
            kc = "-" if r["knee_corr"] is None else f"{r['knee_corr']:.2f}"
            print(f"{run.name:28} {r['dz_cm']:7.1f} {kc:>7} {r['swap']:6.2f} {r['lost']:6.2f} {r['away']:6.2f} {'yes' if r['away0'] else 'no':>6}")
        for body in ("paper8", "full"):
            sel = [r for n, r in rows.items() if n.endswith("-" + body) and not n.startswith("D0")]
            if sel:
                kc = [r["knee_corr"] for r in sel if r["knee_corr"] is not None]
                print(
                    f"{'mean held-out ' + body:28} {np.mean([r['dz_cm'] for r in sel]):7.1f} {np.mean(kc):7.2f} "
                    f"{np.mean([r['swap'] for r in sel]):6.2f} {np.mean([r['lost'] for r in sel]):6.2f} "
                    f"{np.mean([r['away'] for r in sel]):6.2f} {sum(r['away0'] for r in sel):3d}/{len(sel)}"
                )
                kinds, la_err = np.concatenate([r["kinds"] for r in sel]), np.concatenate([r["lankle"] for r in sel])
                print("  frames by kind (share of the frames / of the summed LAnkle error): " + ", ".join(
                    f"{k} {100 * np.mean(kinds == k):.0f} / {100 * la_err[kinds == k].sum() / la_err.sum():.0f} %"
                    for k in ("away", "exchanged", "one leg", "off", "on")))  # fmt: skip
                for part, what in (("back", "in the way back (the start pass's frames the run takes)"), ("after", "after the way back")):
                    t = [r["trail"][part] for r in sel if part in r["trail"]]
                    if t:
                        later, own, earlier = (100 * np.concatenate([x[k] for x in t]).mean() for k in range(3))
                        print(f"  the pelvis across the floor {what}, against the truth one frame later / at its own frame / one frame earlier: {later:.2f} / {own:.2f} / {earlier:.2f} cm")
                v = np.concatenate([r["still_speeds"] for r in sel])
                if v.size:
                    print(f"  the estimate's speed while the truth stands ({v.size} frames): > 0.3 m/s on {100 * np.mean(v > 0.3):.0f} %, > 0.6 m/s on {100 * np.mean(v > 0.6):.0f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
