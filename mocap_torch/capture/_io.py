"""Small helpers shared by the capture readers and writers: reading with clear errors, atomic writes, a TOML writer."""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import math
import os
import re
import tempfile
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Iterator, Mapping

import numpy as np

try:  # Python >= 3.11
    import tomllib as _tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as _tomllib  # type: ignore[no-redef]

from ..errors import CaptureError

__all__ = [
    "atomic_path",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_csv",
    "toml_dumps",
    "load_toml",
    "read_bytes",
    "finite_number",
    "check_finite",
    "short_repr",
]


def short_repr(x: Any) -> str:
    """``repr(x)`` cut to 60 characters, for error messages."""
    s = repr(x)
    return s if len(s) <= 60 else s[:57] + "..."


def finite_number(path, where: str, x: Any) -> float:
    """``x`` as a finite float, or a :class:`CaptureError` naming ``path`` and ``where``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise CaptureError(path, f"{where} must be a number, got {type(x).__name__} {short_repr(x)}")
    try:
        f = float(x)
    except OverflowError:
        raise CaptureError(path, f"{where} is out of range") from None
    if not math.isfinite(f):
        raise CaptureError(path, f"{where} is not finite ({f})")
    return f


def read_bytes(path: str | os.PathLike) -> bytes:
    """The file's bytes; missing or unreadable is a :class:`CaptureError`."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise CaptureError(path, "file not found") from None
    except OSError as e:
        raise CaptureError(path, f"cannot read the file ({e.strerror or e})") from None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, sync: bool = True) -> Iterator[Path]:
    """A temporary path next to ``path`` (same suffix, so tools that guess the format from it still do)
    that becomes ``path`` by ``os.replace`` when the block ends without an exception, and is removed otherwise.

    For writers that want a file name (PyAV, matplotlib). A reader never sees a half-written
    ``path``: the old file or the new one, whole; with ``sync`` the data is on disk before the
    rename, so that holds across a crash of the machine too.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if sync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        try:
            mode = path.stat().st_mode & 0o777
        except OSError:
            mode = 0o644
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any], sync: bool = True) -> None:
    """Call ``write(file)`` on a temporary binary file next to ``path``, then rename it to ``path``.

    E.g. ``atomic_write(p, lambda f: image.save(f, format="PNG"))``; ``sync`` as :func:`atomic_path`.
    """
    with atomic_path(path, sync) as tmp:
        with open(tmp, "wb") as f:
            write(f)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_csv(path: str | os.PathLike, rows: Iterable[Iterable[Any]]) -> None:
    """``rows`` (the header first) as CSV, ``csv.writer``'s default dialect, through :func:`atomic_write_text`."""
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows(rows)
    atomic_write_text(path, buf.getvalue())


def check_finite(path, data: Any, where: str = "") -> None:
    """Raise a :class:`CaptureError` naming the first non-finite float (NaN, inf) anywhere in parsed TOML ``data``.

    ``where`` prefixes the dotted key in the message (``"camera [cam1] key "`` gives
    ``camera [cam1] key 'rotation[1]' is not finite (nan)``).
    """

    def walk(x: Any, key: str) -> None:
        if isinstance(x, float):
            if not math.isfinite(x):
                raise CaptureError(path, f"{where}key '{key}' is not finite ({x})")
        elif isinstance(x, Mapping):
            for k, v in x.items():
                walk(v, f"{key}.{k}" if key else str(k))
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{key}[{i}]")

    walk(data, "")


def load_toml(path: str | os.PathLike) -> dict:
    """Parse a TOML file; any problem (missing, unreadable, not UTF-8, not TOML) is a :class:`CaptureError`."""
    path = Path(path)
    raw = read_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise CaptureError(path, f"not UTF-8 text (byte {e.start})") from None
    try:
        return _tomllib.loads(text)
    except _tomllib.TOMLDecodeError as e:
        raise CaptureError(path, f"not valid TOML ({e})") from None
    except (RecursionError, ValueError, TypeError) as e:
        raise CaptureError(path, f"not valid TOML ({type(e).__name__}: {e})") from None


# ----------------------------------------------------------------------------- TOML writer
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")
_ESC = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _str(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESC:
            out.append(_ESC[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    k = str(k)
    return k if _BARE.match(k) else _str(k)


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    return v


def _value(v: Any) -> str:
    v = _plain(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _str(v)
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, (list,)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


def _is_aot(v: Any) -> bool:
    v = _plain(v)
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def _body(lines: list[str], prefix: list[str], d: Mapping) -> None:
    for k, v in d.items():
        if v is None or _is_table(v) or _is_aot(v):
            continue
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in d.items():
        if _is_table(v):
            name = ".".join(_key(p) for p in [*prefix, k])
            lines.append("")
            lines.append(f"[{name}]")
            _body(lines, [*prefix, k], v)
    for k, v in d.items():
        if not _is_table(v) and _is_aot(v):
            name = ".".join(_key(p) for p in [*prefix, k])
            for item in _plain(v):
                lines.append("")
                lines.append(f"[[{name}]]")
                _body(lines, [*prefix, k], item)


def toml_dumps(d: Mapping) -> str:
    """A small TOML writer: scalars, arrays, tables and arrays of tables; floats at full precision."""
    lines: list[str] = []
    _body(lines, [], d)
    while lines and lines[0] == "":
        lines.pop(0)
    return "\n".join(lines) + "\n"
