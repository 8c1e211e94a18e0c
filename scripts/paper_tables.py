#!/usr/bin/env python
"""The paper's tables from the reproduction's sweeps (see scripts/reproduce_paper.sh).

    python scripts/paper_tables.py                          # outputs/sweeps/{paper_ablation,occlusion_recovery} -> outputs/paper
    python scripts/paper_tables.py SWEEP_DIR ... [--out DIR] [--no-plots]

The same as ``mocap-report`` (mocap_torch.report) with the reproduction's folders as defaults.
"""

import sys
from pathlib import Path

from mocap_torch.report import main

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    sys.exit(main(default_sweeps=[ROOT / "outputs/sweeps/paper_ablation", ROOT / "outputs/sweeps/occlusion_recovery"], default_out=ROOT / "outputs/paper"))
