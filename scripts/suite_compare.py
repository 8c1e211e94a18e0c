#!/usr/bin/env python
"""Two configs compared on the accuracy suite, one draw or several (issue #13).

    python scripts/suite_compare.py BASE OTHER [BASE2 OTHER2 ...]

Each pair is two suite labels (``outputs/suite/<label>``, their ``suite.json``) of one
draw: the same scenes, the same seed, one config against the other. For every body
tracked in both, it prints per held-out scene the MPJPE (mm) and LAnkle (cm) of each and
the change, then per draw and over all the draws:

- the means over the scenes of Pelvis, LKnee, LAnkle (cm) and MPJPE (mm);
- on how many scenes the MPJPE got lower and higher, and the median change.

One draw of the suite is not enough to choose a default: two draws of the same config
differed by 5 cm in the mean LAnkle, and by 240 mm on one scene (see the README). A
change whose mean improves while most scenes get worse helps a few scenes a lot.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

JOINTS = ("Pelvis", "LKnee", "LAnkle")


def held_out(label: Path) -> dict[str, dict]:
    """``{body: {scene: results}}`` of a suite label's held-out scenes."""
    meta = json.loads((Path(label) / "suite.json").read_text())
    return {body: dict(r.get("held_out", {})) for body, r in meta.get("bodies", {}).items()}


def compare(pairs: list[tuple[Path, Path]]) -> dict:
    """Per body, the per-draw and overall comparison of ``pairs`` of labels (see the module doc)."""
    out: dict = {}
    for a, b in pairs:
        A, B = held_out(a), held_out(b)
        for body in sorted(set(A) & set(B)):
            scenes = [s for s in A[body] if s in B[body]]
            if not scenes:
                continue
            d = out.setdefault(body, {"draws": []})
            rows = [(s, A[body][s], B[body][s]) for s in scenes]
            delta = np.array([y["mpjpe_mm"] - x["mpjpe_mm"] for _, x, y in rows])
            d["draws"].append({
                "base": str(a), "other": str(b), "scenes": scenes,
                "rows": [(s, x["mpjpe_mm"], y["mpjpe_mm"], x["LAnkle"]["mean"], y["LAnkle"]["mean"]) for s, x, y in rows],
                "mean_base": {j: float(np.mean([x[j]["mean"] for _, x, _ in rows])) for j in JOINTS} | {"mpjpe_mm": float(np.mean([x["mpjpe_mm"] for _, x, _ in rows]))},
                "mean_other": {j: float(np.mean([y[j]["mean"] for _, _, y in rows])) for j in JOINTS} | {"mpjpe_mm": float(np.mean([y["mpjpe_mm"] for _, _, y in rows]))},
                "lower": int((delta < 0).sum()), "higher": int((delta > 0).sum()), "median_mm": float(np.median(delta)),
            })  # fmt: skip
    for d in out.values():
        dr = d["draws"]
        d["overall"] = {
            "mean_base": {k: float(np.mean([x["mean_base"][k] for x in dr])) for k in dr[0]["mean_base"]},
            "mean_other": {k: float(np.mean([x["mean_other"][k] for x in dr])) for k in dr[0]["mean_other"]},
            "lower": sum(x["lower"] for x in dr), "higher": sum(x["higher"] for x in dr), "scenes": sum(len(x["scenes"]) for x in dr),
        }  # fmt: skip
    return out


def _means(m: dict) -> str:
    return " / ".join(f"{m[j]:.1f}" for j in JOINTS) + f", {m['mpjpe_mm']:.0f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("labels", nargs="+", type=Path, help="BASE OTHER pairs of suite label folders, one pair per draw")
    args = ap.parse_args(argv)
    if len(args.labels) % 2:
        ap.error("give the labels in pairs: BASE OTHER [BASE2 OTHER2 ...]")
    pairs = list(zip(args.labels[0::2], args.labels[1::2]))
    result = compare(pairs)
    if not result:
        print("no body and held-out scene tracked in both labels of any pair")
        return 1
    for body, d in result.items():
        print(f"== {body}")
        for x in d["draws"]:
            print(f"-- {x['base']} -> {x['other']}")
            print(f"   {'scene':24} {'MPJPE mm':>16} {'change':>7} {'LAnkle cm':>14}")
            for s, ma, mb, la, lb in x["rows"]:
                print(f"   {s:24} {ma:7.0f} -> {mb:5.0f} {mb - ma:+7.0f} {la:6.1f} -> {lb:5.1f}")
            print(f"   means Pelvis / LKnee / LAnkle cm, MPJPE mm: {_means(x['mean_base'])} -> {_means(x['mean_other'])}")
            print(f"   MPJPE lower on {x['lower']} of {len(x['scenes'])} scenes, higher on {x['higher']}; median change {x['median_mm']:+.0f} mm")
        o = d["overall"]
        print(f"over {len(d['draws'])} draw(s): {_means(o['mean_base'])} -> {_means(o['mean_other'])}; MPJPE lower on {o['lower']} of {o['scenes']} scene runs, higher on {o['higher']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
