"""``mocap-report SWEEP_DIR [SWEEP_DIR ...] [--out DIR] [--no-plots]``: :func:`main`, the command line
of :func:`mocap_torch.report.build_report` (the console script ``mocap-report``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .jobs import find_jobs

__all__ = ["main"]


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
    from . import build_report  # the package's, which imports this module

    summary = build_report(sweeps, out, plots=not args.no_plots)
    print(f"mocap-report: {summary['complete']} of {summary['jobs']} jobs complete; scenes: {', '.join(summary['scenes']) or '-'}")
    for name, problem in summary["incomplete"]:
        print(f"  incomplete: {name}: {problem}")
    print(f"report: {out / 'report.md'}")
    return 0
