"""``mocap-import-calib``: convert camera calibrations to ``calibration.toml``.

Usage::

    mocap-import-calib FILE... --out calibration.toml [--format auto|bouguet|qualisys|opencv|anipose]
        [--units auto|mm|cm|m] [--direction world-to-camera|camera-to-world]
        [--names cam1,cam2,...] [--size W,H] [--check-points X,Y,Z[;X,Y,Z...]]

Prints, per camera, what it read (units, direction, size) and the checks; on
any problem prints one line ``mocap-import-calib: <file>: <problem>`` and
exits with status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Sequence

from ..capture.calibration import write_calibration
from ..errors import CaptureError
from . import DIRECTIONS, FORMATS, UNITS, import_calibration

PROG = "mocap-import-calib"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        print(f"{PROG}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def _numbers(text: str, n: int, what: str) -> list[float]:
    parts = [p for p in text.replace(" ", "").split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated finite numbers, got {text!r}")
    return vals


def _size(text: str) -> tuple[float, float]:
    w, h = _numbers(text.lower().replace("x", ","), 2, "--size")
    if w <= 0 or h <= 0 or w != int(w) or h != int(h):
        raise argparse.ArgumentTypeError(f"--size must be two positive whole numbers W,H, got {text!r}")
    return (w, h)


def _points(text: str) -> list[list[float]]:
    return [_numbers(p, 3, "--check-points") for p in text.split(";") if p.strip()]


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(f"--names must be comma-separated non-empty names, got {text!r}")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description="Convert camera calibrations (Bouguet .cal, Qualisys .qca.txt, OpenCV YAML/XML, "
        "anipose toml) to calibration.toml (world Z up, metres, Rodrigues world->camera).",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="calibration file(s); cameras are taken in this order")
    p.add_argument("--out", "-o", required=True, help="the calibration.toml to write (atomically)")
    p.add_argument("--format", default="auto", choices=("auto",) + FORMATS)
    p.add_argument(
        "--units", default="auto", choices=("auto",) + tuple(UNITS),
        help="translation units of the input (auto: by the camera centre distances)",
    )
    p.add_argument(
        "--direction", default=None, choices=DIRECTIONS,
        help="the input's transforms: world-to-camera (X_cam = R X + t) or camera-to-world "
        "(X = R X_cam + t, t the camera centre); default: the format's",
    )
    p.add_argument("--names", type=_names, default=None, help="output camera names, comma separated, in order")
    p.add_argument("--size", type=_size, default=None, help="image size W,H for files without one (default 640,480)")
    p.add_argument(
        "--check-points", type=_points, default=[], action="extend", metavar="X,Y,Z[;X,Y,Z]",
        help="world points (metres) whose projection in every camera is reported",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; returns 0, raises SystemExit(2) on any error."""
    args = build_parser().parse_args(argv)
    try:
        cams = import_calibration(
            args.files,
            fmt=args.format,
            units=args.units,
            direction=args.direction,
            names=args.names,
            size=args.size,
            check_points=args.check_points,
        )
        write_calibration(args.out, cams, metadata={"adjusted": False, "error": 0.0})
    except CaptureError as e:
        msg = str(e) if e.path is not None else str(e.problem)
        print(f"{PROG}: {' '.join(msg.split())}", file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as e:
        print(f"{PROG}: {e.filename or args.out}: {e.strerror or e}", file=sys.stderr)
        raise SystemExit(2) from None
    print(f"wrote {len(cams)} cameras to {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
