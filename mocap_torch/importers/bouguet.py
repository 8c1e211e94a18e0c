"""Bouguet (Caltech camera calibration toolbox) ``.cal``: one camera per file.

The file is 25 numbers, whitespace separated (one per line in the HumanEva /
PARSEC exports such as ``sequenceB_1/parsec/CALIB/Camera1.cal``)::

    fc(1) fc(2)              focal lengths, pixels
    cc(1) cc(2)              principal point, pixels
    alpha_c                  skew coefficient: K[0][1] = alpha_c * fc(1)
    kc(1..5)                 k1 k2 p1 p2 k3, OpenCV order and model
    Rc(1,1) Rc(1,2) ... Rc(3,3)   world -> camera rotation, row by row
    Tc(1..3)                 world -> camera translation, calibration-target units
    omc(1..3)                Rodrigues vector of Rc (optional: 22 numbers also read)

``X_cam = Rc X + Tc`` (the toolbox's ``XXc = Rc_ext * XX + Tc_ext``). The
toolbox puts pixel (0, 0) at the centre of the top-left pixel, as this package
does, so ``cc`` is kept as is. The translation is in the units of the target's
squares (mm in sequenceB_1): ``--units auto`` decides. No image size is stored.
"""

from __future__ import annotations

from pathlib import Path


from ..errors import CaptureError
from ._common import RawCamera, camera_matrix, distortion, finite_array

__all__ = ["read_bouguet", "looks_like_bouguet"]


def _numbers(path: Path, text: str) -> list[float]:
    out = []
    for i, tok in enumerate(text.replace(",", " ").split()):
        try:
            out.append(float(tok))
        except ValueError:
            raise CaptureError(path, f"value {i + 1} {tok[:30]!r} is not a number (expected a Bouguet .cal file)") from None
    return out


def looks_like_bouguet(text: str) -> bool:
    toks = text.replace(",", " ").split()
    if len(toks) not in (22, 25):
        return False
    try:
        [float(t) for t in toks]
    except ValueError:
        return False
    return True


def read_bouguet(path: str | Path) -> list[RawCamera]:
    path = Path(path)
    text = path.read_text(encoding="utf-8", errors="replace")
    v = _numbers(path, text)
    if len(v) not in (22, 25):
        raise CaptureError(
            path,
            f"expected 25 numbers (fc 2, cc 2, skew 1, kc 5, R 9, T 3, Rodrigues 3) or 22 (without Rodrigues), got {len(v)}",
        )
    a = finite_array(path, "Bouguet values", v)
    fx, fy, cx, cy, skew = a[:5]
    K = camera_matrix(path, "camera", [[fx, skew * fx, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = distortion(path, "camera", a[5:10])
    R = a[10:19].reshape(3, 3)
    t = a[19:22]
    rvec = a[22:25] if len(v) == 25 else None
    notes = []
    if skew != 0:
        notes.append(f"skew alpha_c = {skew:g}: matrix[0][1] = alpha_c * fx = {skew * fx:g}")
    return [
        RawCamera(
            path=path,
            label="",
            name=None,
            size=None,
            K=K,
            dist=dist,
            R=R,
            t=t,
            direction="world-to-camera",
            direction_fixed=False,
            units=None,
            rvec=rvec,
            notes=notes,
        )
    ]
