"""PNG files of a capture folder: a cheap structural check at load (:func:`_check_png`),
the size from the header (:func:`_png_size`), decoding to numpy with the size checked
(:func:`_read_image`), and the crop and integer reduction of a decoded image (:func:`_shrink`).

Both raise a :class:`~mocap_torch.errors.CaptureError` naming the file and the problem.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path

import numpy as np
from PIL import Image

from ..errors import CaptureError

try:  # libspng: 8-bit grey and RGB files decoded in half Pillow's time, the same pixels (tests/test_capture.py)
    import pyspng
except ImportError:  # no wheel for this platform: Pillow decodes every file
    pyspng = None

try:  # libdeflate: the image data of a frame inflated in half zlib's time (2.0 ms against 3.9 for a 640x480 RGB frame)
    from deflate import zlib_decompress as _libdeflate
except ImportError:  # no wheel for this platform: zlib inflates
    _libdeflate = None

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"  # the IEND chunk's type and CRC: the last 8 bytes of every whole PNG


def _check_png(path: Path, expect: tuple[int, int] | None, what: str, says: str = "calibration.toml says") -> None:
    """A cheap structural check of a PNG without decoding it: signature, IHDR size, IEND at the end.

    Catches the files that are not PNGs, truncated ones and ones of the wrong size
    (``expect``; None: any size) at load; damage inside the compressed data is only
    seen when the frame is decoded. ``says`` names where the expected size comes from.
    """
    _png_header(path, expect, what, says)


def _png_header(path: Path, expect: tuple[int, int] | None, what: str, says: str = "calibration.toml says") -> tuple[int, int]:
    """:func:`_check_png`, returning the ``(w, h)`` of the header."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
            size = os.fstat(f.fileno()).st_size
            f.seek(max(0, size - 64))
            tail = f.read()
    except FileNotFoundError:
        raise CaptureError(path, f"missing {what}") from None
    except OSError as e:
        raise CaptureError(path, f"cannot read the {what} ({e.strerror or e})") from None
    if size == 0:
        raise CaptureError(path, f"empty file (the {what} has 0 bytes)")
    if head[:8] != _PNG_SIGNATURE:
        raise CaptureError(path, f"not a PNG file (the {what} does not start with the PNG signature)")
    if len(head) < 24 or head[12:16] != b"IHDR":
        raise CaptureError(path, f"truncated or corrupt PNG (the {what} has no IHDR header, {size} bytes)")
    w, h = struct.unpack(">II", head[16:24])
    if expect is not None and (w, h) != tuple(expect):
        raise CaptureError(path, f"{what} is {w}x{h} but {says} {expect[0]}x{expect[1]}")
    if _PNG_IEND not in tail:
        raise CaptureError(path, f"truncated PNG (the {what} ends before its IEND chunk, after {size} bytes)")
    return int(w), int(h)


def _png_size(path: Path, what: str) -> tuple[int, int]:
    """``(w, h)`` of a PNG from its header (checked as :func:`_check_png` checks it)."""
    return _png_header(path, None, what)


def _chunks(data: bytes) -> tuple[str | None, list]:
    """The first chunk of a PNG whose CRC does not match (or that runs past the file's end), None if every chunk
    up to IEND is whole; and the IDAT chunks' data. libspng does not check the image data as Pillow does (a flipped
    byte inside it can decode to wrong pixels): checked here first, 0.2 ms for a 600 kB frame."""
    mv, i, n, idat = memoryview(data), 8, len(data), []
    while i + 12 <= n:
        length = struct.unpack_from(">I", data, i)[0]
        kind = bytes(mv[i + 4 : i + 8])
        if i + 12 + length > n:
            return f"{kind.decode('latin-1')} runs past the end", idat
        if zlib.crc32(mv[i + 4 : i + 8 + length]) != struct.unpack_from(">I", data, i + 8 + length)[0]:
            return f"{kind.decode('latin-1')} fails its CRC", idat
        if kind == b"IEND":
            return None, idat
        if kind == b"IDAT":
            idat.append(mv[i + 8 : i + 8 + length])
        i += 12 + length
    return "no IEND chunk", idat


def _read_image(path: Path, expect: tuple[int, int], what: str, says: str = "calibration.toml says") -> np.ndarray:
    """A PNG as ``(H, W)`` or ``(H, W, 3)``: uint8, or float32 in [0, 1] for 16-bit files; size checked.

    8-bit greyscale and RGB files (what cameras and our writer make), not interlaced,
    are decoded by :func:`_decode_fast` where the C library of
    :mod:`mocap_torch.scores.native` is built (5.3 ms a 640x480 RGB frame here,
    against libspng's 7.3 and Pillow's 11.8: ``scripts/bench_decode.py``; four of
    them a frame were once slower than tracking it), else by libspng (``pyspng``)
    where it is installed. Every other kind goes to Pillow.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
        arr = _decode_fast(data) if _fast_kind(data) else None
        if arr is None:
            arr = _read_pillow(io.BytesIO(data))
    except FileNotFoundError:
        raise CaptureError(path, f"missing {what}") from None
    except Exception as e:  # PIL raises OSError, SyntaxError, ValueError, zlib.error ...; pyspng RuntimeError; libdeflate DeflateError
        raise CaptureError(path, f"cannot read the {what} ({type(e).__name__}: {e})") from None
    if not arr.flags.writeable:  # np.asarray(PIL image) is read-only; torch wants writable arrays
        arr = arr.copy()
    h, w = arr.shape[:2]
    if (w, h) != tuple(expect):
        raise CaptureError(path, f"{what} is {w}x{h} but {says} {expect[0]}x{expect[1]}")
    return arr


def _fast_kind(data: bytes) -> bool:
    """The IHDR of ``data`` says 8 bits, grey (colour type 0) or RGB (2), deflate, the standard filters, no interlace."""
    return len(data) > 28 and data[12:16] == b"IHDR" and data[24] == 8 and data[25] in (0, 2) and data[26:29] == b"\0\0\0"


def _decode_fast(data: bytes) -> np.ndarray | None:
    """An 8-bit grey or RGB PNG (:func:`_fast_kind`), its chunks' CRCs checked first: inflated by libdeflate
    (zlib without it) and unfiltered by the C library (:func:`~mocap_torch.scores.native.png_unfilter_native`),
    or decoded by libspng where that library is not built; None where neither is there (Pillow reads it).
    A damaged file raises a ValueError."""
    unfilter = _c_unfilter()
    if unfilter is None and pyspng is None:
        return None
    damaged, idat = _chunks(data)
    if damaged is not None:
        raise ValueError(f"damaged PNG: {damaged}")
    channels = 1 if data[25] == 0 else 3
    if unfilter is None:
        return pyspng.load(data, "L" if channels == 1 else "RGB")
    w, h = struct.unpack_from(">II", data, 16)
    size = h * (w * channels + 1)
    stream = idat[0] if len(idat) == 1 else b"".join(idat)
    raw = _libdeflate(stream, size) if _libdeflate is not None else zlib.decompress(stream, bufsize=size)
    return unfilter(raw, h, w, channels)


def _c_unfilter():
    """:func:`~mocap_torch.scores.native.png_unfilter_native` where the C library is built, else None."""
    from ..scores import native

    return native.png_unfilter_native if native.available() else None


def _read_pillow(file) -> np.ndarray:
    """A PNG (a path or a file object) by Pillow: grey or RGB uint8, 16-bit as float32 in [0, 1]."""
    with Image.open(file) as im:
        im.load()
        mode = im.mode
        if mode in ("L", "RGB"):
            return np.asarray(im)
        if mode.startswith("I;16") or mode == "I":
            return np.asarray(im).astype(np.float32) / 65535.0
        if mode in ("1", "LA", "La"):
            return np.asarray(im.convert("L"))
        return np.asarray(im.convert("RGB"))


def _shrink(arr: np.ndarray, crop: tuple[int, int], reduce: int = 1, mask: bool = False) -> np.ndarray:
    """``arr`` cropped at the right and bottom to ``crop = (w, h)``, then shrunk ``reduce`` times (``k x k`` block means).

    The block mean keeps the pixel-centre convention of ``Cameras.scaled(1 / reduce)``
    (:mod:`mocap_torch.observe.resize`). An 8-bit image comes out as float32 in [0, 1]:
    its values over 255, then the block sums taken as
    :func:`~mocap_torch.observe.resize.resize_images` takes them (along each row, then
    down the columns, then times ``1 / reduce**2``), so the frames decoded at ``1 / k`` are
    those the tracker's own resize made of the full-size ones, to the bit (rounded to 8
    bits, as Pillow's ``reduce`` gives them, they moved the accuracy suite's errors).
    With ``mask``, ``arr`` is a mask: a pixel above 127 is the subject, and a
    reduced pixel is the subject when at least half of its block is (as
    :func:`~mocap_torch.observe.resize.resize_masks` decides); uint8 {0, 255} out.
    """
    w, h = crop
    if arr.shape[0] != h or arr.shape[1] != w:
        arr = arr[:h, :w]
    if mask:
        fg = arr > (127 if arr.dtype == np.uint8 else 127.0 / 255.0)
        if fg.ndim == 3:
            fg = fg.any(-1)
        arr = fg.astype(np.uint8) * np.uint8(255)
    if reduce == 1:
        return arr
    k = reduce
    hh, ww = h // k, w // k
    if arr.dtype == np.uint8 and mask:
        out = np.asarray(Image.fromarray(np.ascontiguousarray(arr)).reduce(reduce))
        return (out >= 128).astype(np.uint8) * np.uint8(255)
    if arr.dtype == np.uint8:
        from ..scores import native  # the same values in C, ten times faster (in the decoding process, beside PNG decoding)

        if native.available():
            return native.block_mean_u8_native(arr[: hh * k, : ww * k], k)
        x = arr[: hh * k, : ww * k].astype(np.float32)
        np.divide(x, np.float32(255.0), out=x)
        a = x[:, 0::k]
        for i in range(1, k):
            a = a + x[:, i::k]
        b = a[0::k]
        for i in range(1, k):
            b = b + a[i::k]
        return b * np.float32(1.0 / (k * k))
    # 16-bit files, as float32
    return arr[: hh * k, : ww * k].reshape(hh, k, ww, k, *arr.shape[2:]).mean((1, 3), dtype=np.float32)
