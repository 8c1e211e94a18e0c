"""Image sizes against the calibration: what a few pixels off means, and what is then assumed.

A camera's frames (video or PNGs), masks and background plate are normally the
size that ``calibration.toml`` gives it. Real recordings are sometimes a few
pixels off: an H.264 stream is coded in 16-pixel macroblocks, and a tool that
reports the coded size says 1088 where the pictures are 1080 (or the other way
round), or an odd size loses a pixel to 4:2:0 chroma. Such a difference is
taken as padding or a crop at the right or bottom of the calibrated image,
the principal point kept: pixel (u, v) of the file is pixel (u, v) of the
calibrated sensor. The camera's image is then the part that every file of it
covers (the smallest width and height), each file cropped at the right and
bottom to it; a model point projecting beyond it is off the image.

"A few pixels" is at most :data:`TOLERANCE_PX` (one macroblock) and at most
:data:`TOLERANCE_FRACTION` of the calibrated size, per dimension: a larger
difference is another resolution (a resized or re-encoded video, the wrong
calibration), for which keeping the principal point would be wrong, and the
capture is refused with one line that says how to go on.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CaptureError

__all__ = ["TOLERANCE_PX", "TOLERANCE_FRACTION", "tolerance", "fit_size"]

TOLERANCE_PX = 16
TOLERANCE_FRACTION = 0.03


def tolerance(n: int) -> int:
    """The most pixels a dimension of ``n`` calibrated pixels may be off."""
    return int(min(TOLERANCE_PX, TOLERANCE_FRACTION * n))


def fit_size(path: Path, what: str, got: tuple[int, int], calibrated: tuple[int, int], camera: str) -> str | None:
    """Check a file's size ``got = (w, h)`` against the camera's ``calibrated`` size.

    Returns None when they are equal, else what is assumed ("padded 8 px at the
    right (principal point kept)"); raises a :class:`CaptureError` (one line, the
    file first) when a dimension is off by more than :func:`tolerance`.
    """
    (w, h), (W, H) = got, calibrated
    if (w, h) == (W, H):
        return None
    noun = what.split()[0]  # "video", "image", "mask", "background"
    if abs(w - W) > tolerance(W) or abs(h - H) > tolerance(H):
        fix = {"video": "convert the video", "image": "resize the images", "mask": "resize the masks"}.get(noun, f"resize the {noun}")
        raise CaptureError(
            path,
            f"{what} is {w}x{h} but calibration.toml says {W}x{H}, more than padding could explain "
            f"(at most {TOLERANCE_PX} px and {TOLERANCE_FRACTION:.0%} per side): calibrate camera {camera!r} at {w}x{h} "
            f"(its size and matrix in calibration.toml) or {fix} to {W}x{H}",
        )
    parts = []
    for got_n, cal_n, side in ((w, W, "right"), (h, H, "bottom")):
        if got_n < cal_n:
            parts.append(f"padded {cal_n - got_n} px at the {side}")
        elif got_n > cal_n:
            parts.append(f"cropped {got_n - cal_n} px at the {side}")
    return f"{', '.join(parts)} (principal point kept)"
