"""Fingerprints of tracking results, to show that a change leaves them bit for bit as they were.

Tracks the default scene's first 60 frames with PCO + Ad and PCO + Sd, and
``../shared/data/sequenceB_1`` (paper8 and full), then prints the SHA-256 of
each run's ``trajectory.trc`` and of ``states.csv`` (pose, fit, ESS, flags).
Run it before and after a change and compare:

    python scripts/result_fingerprint.py --out before.json
    ... change ...
    python scripts/result_fingerprint.py --out after.json --compare before.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEQ_B = ROOT.parent / "shared" / "data" / "sequenceB_1"

RUNS = {
    "default_PCO_Ad_60": ["diffusion=adaptive", "capture.frames=60"],
    "default_PCO_Sd_60": ["diffusion=static", "capture.frames=60"],
    "sequenceB_1_paper8": [f"capture.path={SEQ_B}"],
    "sequenceB_1_full": [f"capture.path={SEQ_B}", "body=full"],
}


def _sha(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="write the fingerprints here (JSON)")
    ap.add_argument("--compare", help="a JSON written by an earlier run: report every difference")
    ap.add_argument("--keep", help="keep the run folders under this folder")
    args = ap.parse_args(argv)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="fingerprint-"))
    result = {}
    for name, overrides in RUNS.items():
        if "sequenceB_1" in name and not SEQ_B.is_dir():
            print(f"{name}: skipped ({SEQ_B} is absent)")
            continue
        run = base / name
        cmd = ["mocap-track", *overrides, f"hydra.run.dir={run}", "output.progress=false", "output.overlay_every=0", "resume=false"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        result[name] = {f: _sha(run / f) for f in ("trajectory.trc", "states.csv")}
        print(name, result[name])
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    if args.compare:
        old = json.loads(Path(args.compare).read_text())
        diff = [f"{k}/{f}" for k in old for f in old[k] if result.get(k, {}).get(f) != old[k][f]]
        print("identical to " + args.compare if not diff else "DIFFERENT: " + ", ".join(diff))
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
