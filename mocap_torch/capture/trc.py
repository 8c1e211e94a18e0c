"""OpenSim ``.trc`` marker trajectories (``ground_truth.trc`` and the tracker's output).

:func:`read_trc` accepts the header variants that Pose2Sim, OpenSim and other
tools write; :func:`write_trc` writes exactly the layout of ``dataset-format.md``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import CaptureError
from ._io import atomic_write_text, read_bytes

__all__ = ["Trc", "read_trc", "write_trc"]

_UNITS = {
    "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "cm": 0.01, "centimeter": 0.01, "centimeters": 0.01, "centimetre": 0.01, "centimetres": 0.01,
    "mm": 0.001, "millimeter": 0.001, "millimeters": 0.001, "millimetre": 0.001, "millimetres": 0.001,
}


@dataclass
class Trc:
    """Marker trajectories.

    Attributes:
        names: the ``M`` marker names.
        xyz: positions ``(F, M, 3)`` float64, NaN where unknown.
        rate: frames per second.
        frame_numbers: ``(F,)`` int, the file's ``Frame#`` (frame ``k`` is image ``k - 1``);
            default ``1 .. F``.
        times: ``(F,)`` seconds; default ``(frame_numbers - 1) / rate``.
        units: ``"m"`` (after :func:`read_trc` with ``to_metres``) or the file's units.
    """

    names: list[str]
    xyz: np.ndarray
    rate: float
    frame_numbers: np.ndarray | None = None
    times: np.ndarray | None = None
    units: str = "m"

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        self.xyz = np.asarray(self.xyz, dtype=np.float64)
        if self.xyz.ndim != 3 or self.xyz.shape[1:] != (len(self.names), 3):
            raise ValueError(f"Trc.xyz must have shape (F, {len(self.names)}, 3), got {self.xyz.shape}")
        F = self.xyz.shape[0]
        self.rate = float(self.rate)
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"Trc.rate must be positive and finite, got {self.rate}")
        if self.frame_numbers is None:
            self.frame_numbers = np.arange(1, F + 1, dtype=np.int64)
        self.frame_numbers = np.asarray(self.frame_numbers, dtype=np.int64).reshape(-1)
        if self.times is None:
            self.times = (self.frame_numbers - 1) / self.rate
        self.times = np.asarray(self.times, dtype=np.float64).reshape(-1)
        if self.frame_numbers.shape != (F,) or self.times.shape != (F,):
            raise ValueError(
                f"Trc.frame_numbers and Trc.times must have shape ({F},), "
                f"got {self.frame_numbers.shape} and {self.times.shape}"
            )

    @property
    def n_frames(self) -> int:
        return self.xyz.shape[0]

    @property
    def n_markers(self) -> int:
        return self.xyz.shape[1]

    def __len__(self) -> int:
        return self.n_frames

    def index(self, name: str) -> int:
        """Column of marker ``name``; ``KeyError`` if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no marker {name!r} in the TRC (markers: {', '.join(self.names)})") from None

    def select(self, names: Sequence[str]) -> "Trc":
        """The markers ``names``, in that order (``KeyError`` for an unknown one)."""
        if isinstance(names, str):
            names = [names]
        idx = [self.index(n) for n in names]
        return Trc(list(names), self.xyz[:, idx].copy(), self.rate, self.frame_numbers.copy(), self.times.copy(), self.units)

    def __getitem__(self, name: str) -> np.ndarray:
        """Positions ``(F, 3)`` of marker ``name``."""
        return self.xyz[:, self.index(name)]


# ---------------------------------------------------------------------------- reading
def _fields(line: str) -> list[str]:
    """Tab separated when the line has tabs (empty fields kept), else runs of whitespace."""
    if "\t" in line:
        return [f.strip() for f in line.split("\t")]
    return line.split()


def read_trc(path: str | os.PathLike, to_metres: bool = True) -> Trc:
    """Read a ``.trc`` file.

    Tolerates tabs or runs of whitespace, ``PathFileType`` line variants (or none),
    missing ``Orig*`` header keys, trailing tabs, a blank line or not before the
    data, empty fields for missing markers, and a names row with trailing empty
    columns. Units ``mm``/``cm``/``m`` are converted to metres when ``to_metres``.

    Raises:
        CaptureError: naming the file and line of a broken header or data row.
    """
    path = Path(path)
    raw = read_bytes(path)
    if b"\0" in raw:
        raise CaptureError(path, "not a TRC file (binary data)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = [ln.rstrip("\r") for ln in text.split("\n")]

    def err(i: int, problem: str) -> CaptureError:
        return CaptureError(path, f"line {i + 1}: {problem}")

    i = 0
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i < len(lines) and lines[i].split() and lines[i].split()[0].lower().startswith("pathfiletype"):
        i += 1
    if i >= len(lines) or not lines[i].split() or lines[i].split()[0].lower() != "datarate":
        raise err(min(i, len(lines) - 1), "not a TRC header (expected a 'PathFileType' line then 'DataRate  CameraRate  NumFrames ...')")
    keys = lines[i].split()
    if i + 1 >= len(lines):
        raise err(i + 1, "missing the line of header values under 'DataRate ...'")
    values = _fields(lines[i + 1])
    if len([v for v in values if v]) < 1:
        raise err(i + 1, "missing the header values under 'DataRate ...'")
    header = {k.lower(): (values[j] if j < len(values) else "") for j, k in enumerate(keys)}
    hline = i + 1

    def hnum(key: str, integer: bool = False):
        s = header.get(key.lower(), "")
        if s == "":
            return None
        try:
            v = float(s)
        except ValueError:
            raise err(hline, f"header {key} is not a number: {s!r}"[:200]) from None
        if not math.isfinite(v) or (integer and (v != int(v) or v < 0)):
            raise err(hline, f"header {key} is not a valid {'count' if integer else 'number'}: {s!r}"[:200])
        return int(v) if integer else v

    rate = hnum("DataRate")
    if rate is None or rate <= 0:
        camera_rate = hnum("CameraRate")
        if camera_rate is not None and camera_rate > 0:
            rate = camera_rate
        else:
            raise err(hline, f"header DataRate must be a positive number, got {header.get('datarate', '')!r}"[:200])
    n_frames_header = hnum("NumFrames", integer=True)
    n_markers_header = hnum("NumMarkers", integer=True)
    units = header.get("units", "") or "m"
    scale = _UNITS.get(units.lower())
    if scale is None and to_metres:
        raise err(hline, f"unknown units {units!r} (expected m, cm or mm)"[:200])

    # names row
    i = hline + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise err(i - 1, "missing the 'Frame#  Time  <marker names>' row")
    names_row = _fields(lines[i])
    if len(names_row) >= 3 and names_row[0].lower() == "frame" and names_row[1] == "#":  # "Frame # Time"
        del names_row[1]
    if len(names_row) < 2 or not names_row[0].lower().startswith("frame") or names_row[1].lower() != "time":
        raise err(i, f"expected the 'Frame#  Time  <marker names>' row, got {lines[i].strip()!r}"[:200])
    names = [n for n in names_row[2:] if n != ""]
    if not names:
        raise err(i, "no marker names in the 'Frame#  Time' row")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise err(i, f"duplicate marker name {dup!r}")
    M = len(names)
    if n_markers_header is not None and n_markers_header != M:
        raise err(i, f"header NumMarkers is {n_markers_header} but the names row has {M} markers")
    i += 1
    # coordinate labels row (X1 Y1 Z1 ...), optional
    if i < len(lines):
        toks = lines[i].split()
        if toks and re.fullmatch(r"[XYZxyz]\w*", toks[0]):
            if len(toks) < 3 * M:
                raise err(i, f"the coordinate labels row has {len(toks)} labels, expected {3 * M} (X1 Y1 Z1 ... for {M} markers)")
            i += 1
    # data
    width = 2 + 3 * M
    frames: list[int] = []
    times: list[float] = []
    rows: list[list[float]] = []
    for j in range(i, len(lines)):
        line = lines[j]
        if not line.strip():
            continue
        f = _fields(line)
        while len(f) > width and f[-1] == "":
            f.pop()
        if len(f) > width:
            raise err(j, f"{len(f)} fields, expected at most {width} (Frame#, Time and 3 x {M} coordinates)")
        if len(f) < 2 or f[0] == "" or f[1] == "":
            raise err(j, "a data row needs a frame number and a time")
        try:
            fr = float(f[0])
            if not math.isfinite(fr) or fr != int(fr) or abs(fr) > 2**53:
                raise ValueError
            fr = int(fr)
        except ValueError:
            raise err(j, f"frame number {f[0]!r} is not an integer"[:200]) from None
        try:
            t = float(f[1])
            if not math.isfinite(t):
                raise ValueError
        except ValueError:
            raise err(j, f"time {f[1]!r} is not a number"[:200]) from None
        row = [math.nan] * (3 * M)
        for k, s in enumerate(f[2:]):
            if s == "":
                continue
            try:
                v = float(s)
            except ValueError:
                raise err(j, f"coordinate {k % 3 + 1} of marker {names[k // 3]!r} is not a number: {s!r}"[:200]) from None
            if math.isinf(v):
                raise err(j, f"coordinate {k % 3 + 1} of marker {names[k // 3]!r} is infinite")
            row[k] = v
        frames.append(fr)
        times.append(t)
        rows.append(row)
    F = len(rows)
    if n_frames_header is not None and F < n_frames_header:
        raise err(len(lines) - 1, f"header NumFrames is {n_frames_header} but the file has only {F} data rows (truncated?)")
    xyz = np.asarray(rows, dtype=np.float64).reshape(F, M, 3)
    # a marker with any coordinate missing is unknown
    xyz[np.isnan(xyz).any(-1)] = np.nan
    out_units = units
    if to_metres:
        xyz *= scale
        out_units = "m"
    return Trc(names, xyz, rate, np.asarray(frames, dtype=np.int64), np.asarray(times, dtype=np.float64), out_units)


# ---------------------------------------------------------------------------- writing
def _rate(r: float) -> str:
    s = f"{r:.2f}"
    return s if float(s) == r else repr(float(r))


def write_trc(path: str | os.PathLike, trc: Trc) -> None:
    """Write ``trc`` in the layout of ``dataset-format.md`` (tab separated, empty fields for NaN), atomically."""
    path = Path(path)
    F, M = trc.n_frames, trc.n_markers
    for n in trc.names:
        if not n or n != n.strip() or any(c in n for c in "\t\r\n"):
            raise ValueError(f"TRC marker name {n!r} must be non-empty, without tabs, newlines or outer spaces")
    start = int(trc.frame_numbers[0]) if F else 1
    r = _rate(trc.rate)
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{r}\t{r}\t{F}\t{M}\t{trc.units}\t{r}\t{start}\t{F}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in trc.names),
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, M + 1)),
        "",
    ]
    xyz = trc.xyz.reshape(F, 3 * M)
    for f in range(F):
        vals = [("" if v != v else repr(v)) for v in xyz[f].tolist()]
        out.append(f"{int(trc.frame_numbers[f])}\t{float(trc.times[f]):.6f}\t" + "\t".join(vals))
    atomic_write_text(path, "\n".join(out) + "\n")
