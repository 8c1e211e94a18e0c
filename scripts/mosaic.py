#!/usr/bin/env python
"""Write a 2x2 mosaic PNG of the four cameras of one frame of a capture folder.

    python scripts/mosaic.py                       # the default scene, frame 100 -> docs/synth_mosaic.png
    python scripts/mosaic.py CAPTURE --frame 40 --out mosaic.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mocap_torch.synth import default_scene, save_mosaic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", nargs="?", help="capture folder (default: the embedded default scene)")
    ap.add_argument("--frame", type=int, default=100)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "synth_mosaic.png"))
    args = ap.parse_args()
    capture = args.capture or default_scene()
    print(save_mosaic(capture, args.frame, args.out))


if __name__ == "__main__":
    main()
