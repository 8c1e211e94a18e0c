"""The lattice kernel in C (``lattice.c``), for the tracker's CPU path: ``"nearest"`` lookups, no gradients; the poses' capsules
(forward kinematics and projection) in the same library; and image helpers.

The tensor path tests every lattice point of every part against every other
part for the union of parts (``likelihood.union``): ``L^2`` work per particle
and camera. The C kernel works in tiles of one camera and 16 particles, the
particles in this CPU's vectors, in OpenMP threads (``torch.get_num_threads()``),
and tests a pair of parts only where their bounding boxes meet for some
particle of the tile. Its arithmetic follows the tensor path operation by
operation, so the sums agree to float32 rounding (``tests/test_kernel.py``).

:func:`pose_capsules_native` computes what the lattice kernel takes from the poses: the forward
kinematics of :class:`~mocap_torch.body.BodyModel` and the projection of each part's axis end points
into every camera (:func:`~mocap_torch.render.raster.project_parts`), in one pass over tiles of 16
particles. Compiled, those two stages were two of the three torch graphs a run traced on its first
frame, and cost 28.6 ms of a 4,000-particle call on two threads (eager: 75); this takes 4.7 (the
full body, four cameras). Its operations come in another order than the tensor path's, so the capsules agree
with it to float32 rounding, not to the bit (``tests/test_kernel.py``).

The same library holds six image helpers of the CPU path, each checked
against its torch, numpy or Pillow reference (``tests/test_kernel.py``, ``tests/test_capture.py``):
:func:`blur_separable_native`, the refinement's smoothed silhouette (torch's
one-channel ``conv2d`` took 5-12 ms of a four-camera 320x240 frame, this
0.7); :func:`squared_distance_native`, the exact truncated distance
transform of ``observe.distance`` ``"fast"`` (the same integers; 0.8 ms
against 2.9); :func:`block_mean_u8_native`, the block means of image
files decoded at ``1 / k`` (the same floats; 0.6 ms a 640x480 camera against
numpy's 2.4); and the observation stage's two steps before the distance,
:func:`plate_silhouette_native` (the silhouettes from a background plate and
their clean-up) and :func:`sobel_near_native` (the Sobel edges near them), the
same booleans as the tensor path (0.4 and 0.7 ms a four-camera 320x240 RGB
frame against 1.9-3.0 and 2.9-4.9 on one thread).
:func:`png_unfilter_native` undoes the row filters of PNG frames after their
image data is inflated (:mod:`mocap_torch.capture.png`; Pillow's pixels; 1.3 ms
a 640x480 RGB frame of Paeth rows against 2.1 for the same loop in scalar C).

It is compiled on first use with the system's C compiler (``$CC``, else
``cc``; about a second), for this CPU (``-march=native``), into
``$MOCAP_TORCH_CACHE/native`` (default ``~/.cache/mocap_torch/native``) and
loaded with :mod:`ctypes`: no torch headers, no build step at install.
Without a compiler (or with ``MOCAP_TORCH_NATIVE=0``) :func:`available` is
False and the likelihood keeps the tensor path, with one log line saying so.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import weakref
from pathlib import Path

import torch

from ..kernel import Capsules, Overlap

__all__ = ["available", "lattice_overlap_native", "pose_capsules_native", "pose_joints_native", "reach_native", "supports_poses", "blur_separable_native", "squared_distance_native", "block_mean_u8_native", "png_unfilter_native", "supports_images", "plate_silhouette_native", "sobel_near_native", "library_path"]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("lattice.c")
# -ffp-contract=off: no fused multiply-add, so each operation rounds as the tensor path's does;
# -march=native: the particles of a tile in this CPU's widest vectors (2.5x the speed of SSE2 here);
# -fno-trapping-math: the lanes' selects (clamps, cover tests, off-image reads) computed both ways and
# blended, which lets gcc vectorise those loops at all (with traps assumed it kept them scalar, with
# branches: a third of the speed); the values are the same, each operation rounds as before
FLAGS = ("-O3", "-march=native", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math")
MAX_PARTS = 64  # lattice.c's MAX_PARTS
MAX_FRAMES = 64  # lattice.c's MAX_FRAMES

_lib = None
_tried = False


def _cache_dir() -> Path:
    root = os.environ.get("MOCAP_TORCH_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "mocap_torch") / "native"


def _cpu() -> str:
    """What ``-march=native`` compiles for: the machine and its instruction-set flags (a cache shared by
    several machines, a cluster's home directory, keeps one library per kind of CPU)."""
    flags = ""
    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return platform.machine() + flags


def library_path(openmp: bool = True) -> Path:
    """Where the compiled kernel of this source, these flags and this CPU lives."""
    h = hashlib.sha256(SOURCE.read_bytes() + " ".join(FLAGS).encode() + bytes([openmp]) + _cpu().encode()).hexdigest()[:16]
    return _cache_dir() / f"lattice-{h}{'' if openmp else '-serial'}.so"


def _build(openmp: bool) -> Path:
    out = library_path(openmp)
    if out.is_file():
        return out
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise OSError("no C compiler found (set CC)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(fd)
    try:
        cmd = [cc, *FLAGS, *(["-fopenmp"] if openmp else ["-fopenmp-simd"]), "-o", tmp, str(SOURCE), "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise OSError(f"{' '.join(cmd)} failed: {r.stderr.strip()[-500:]}")
        os.replace(tmp, out)  # another process may have built it meanwhile: the same bytes
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _load():
    global _lib, _tried
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("MOCAP_TORCH_NATIVE", "1") == "0":
        log.info("native lattice kernel: off (MOCAP_TORCH_NATIVE=0); the tensor path scores")
        return None
    errors = []
    for openmp in (True, False):
        try:
            lib = ctypes.CDLL(str(_build(openmp)))
            break
        except (OSError, subprocess.SubprocessError) as e:  # no compiler, a failed build, an unwritable cache
            errors.append(str(e))
    else:
        log.info("native lattice kernel unavailable (%s); the tensor path scores", "; ".join(errors))
        return None
    f = lib.mocap_lattice_overlap
    f.restype = ctypes.c_int
    p, i = ctypes.c_void_p, ctypes.c_int
    f.argtypes = [p, p, p, p, p, i, i, i, i, i, ctypes.c_float, i, i, i, i, i, i, i, i, p, p, p, p]
    g = lib.mocap_blur_separable
    g.restype = ctypes.c_int
    g.argtypes = [p, p, p, i, i, i, p, i, i]
    d = lib.mocap_sq_distance_truncated
    d.restype = ctypes.c_int
    d.argtypes = [p, p, i, i, i, i, i]
    m = lib.mocap_block_mean_u8
    m.restype = ctypes.c_int
    m.argtypes = [p, p, i, i, i, i]
    u = lib.mocap_png_unfilter
    u.restype = ctypes.c_int
    u.argtypes = [p, p, i, i, i]
    k = lib.mocap_pose_capsules
    k.restype = ctypes.c_int
    k.argtypes = [p, p, p, i, i, i, p, p, p, p, p, p, i, p, p, p, i, p, ctypes.c_float, i, p, p, i, p, p, p]
    for name in ("mocap_plate_silhouette", "mocap_sobel_near"):
        getattr(lib, name).restype = ctypes.c_int
    lib.mocap_plate_silhouette.argtypes = [p, p, p, i, i, i, i, ctypes.c_float, i, i, i, ctypes.c_float, ctypes.c_float, ctypes.c_float]
    lib.mocap_sobel_near.argtypes = [p, p, p, i, i, i, i, ctypes.c_float, ctypes.c_float, i, i]
    r = lib.mocap_reach
    r.restype = ctypes.c_int
    r.argtypes = [p, i, i, p, p, p, p, p, p, p, i, p, p, i, p, p, p, p, i, i, ctypes.c_float, i]
    _lib = lib
    return _lib


def _required():
    lib = _load()
    if lib is None:
        raise RuntimeError("the native lattice kernel is not available")
    return lib


def available() -> bool:
    """The C kernel is compiled and loaded (built on the first call)."""
    return _load() is not None


def supports(capsules: Capsules, lookup: str, needs_grad: bool) -> bool:
    """The C kernel can compute this call: CPU float32, no gradients, at most 64 parts (either lookup)."""
    ax = capsules.ax
    return (
        lookup in ("nearest", "bilinear") and not needs_grad and ax.device.type == "cpu" and ax.dtype == torch.float32
        and ax.shape[1] <= MAX_PARTS and available()
    )  # fmt: skip


def _plane(x: torch.Tensor | None):
    """A (V, 1, H, W) map as a contiguous float32 (V, H, W) and its pointer (None: NULL)."""
    if x is None:
        return None, None
    x = x.reshape(x.shape[0], x.shape[-2], x.shape[-1]).to(torch.float32).contiguous()
    return x, x.data_ptr()


def lattice_overlap_native(
    capsules: Capsules,
    valid: torch.Tensor,
    part_weight: torch.Tensor,
    silhouette: torch.Tensor,
    distance: torch.Tensor,
    max_distance: float,
    n_along: int,
    n_across: int,
    n_outline: int,
    pixel: bool = True,
    chamfer: bool = True,
    union: bool = True,
    occluder_depth: torch.Tensor | None = None,
    lookup: str = "nearest",
) -> Overlap:
    """:func:`~mocap_torch.scores.kernel.lattice_overlap` by the C kernel: the sums ``(V, P)`` (``lookup``
    ``"nearest"`` or ``"bilinear"``, the values without their gradient)."""
    if lookup not in ("nearest", "bilinear"):
        raise ValueError(f"lookup must be 'nearest' or 'bilinear', got {lookup!r}")
    lib = _required()
    V, L, P = valid.shape
    base = capsules.ax._base  # pose_capsules_native's (8, V, L, P), whose views they are: no copy
    if base is None or base.dtype != torch.float32 or base.shape != (8, V, L, P) or not base.is_contiguous() or any(
        c._base is not base or c.data_ptr() != base.data_ptr() + 4 * i * c.numel() for i, c in enumerate(capsules)
    ):
        base = torch.stack([c.to(torch.float32) for c in capsules]).contiguous()
    caps = base
    present = (valid.to(torch.float32) * part_weight.to(torch.float32).view(1, L, 1)).contiguous()
    sil, sil_p = _plane(silhouette if pixel else None)
    dist, dist_p = _plane(distance if chamfer else None)
    occ, occ_p = _plane(occluder_depth)
    H, W = (silhouette if pixel else distance).shape[-2:]
    out = torch.zeros(4, V, P, dtype=torch.float32)
    rc = lib.mocap_lattice_overlap(
        caps.data_ptr(), present.data_ptr(), sil_p, dist_p, occ_p, V, L, P, H, W, float(max_distance),
        int(n_along), int(n_across), int(n_outline), int(pixel), int(chamfer), int(union), int(lookup == "bilinear"), int(torch.get_num_threads()),
        out[0].data_ptr(), out[1].data_ptr(), out[2].data_ptr(), out[3].data_ptr(),
    )  # fmt: skip
    if rc != 0:
        raise RuntimeError(f"native lattice kernel failed ({rc})")
    del caps, present, sil, dist, occ  # kept alive until the call returned
    dt = capsules.ax.dtype
    return Overlap(
        out[0].to(dt) if pixel else None, out[1].to(dt) if pixel else None, out[2].to(dt) if chamfer else None, out[3].to(dt) if chamfer else None
    )


def blur_separable_native(x: torch.Tensor, taps: torch.Tensor) -> torch.Tensor:
    """``x (..., H, W)`` CPU float32 blurred by the odd-length ``taps`` along each row, then each
    column, edges replicated (:func:`~mocap_torch.refine.smooth_silhouette`'s two convolutions)."""
    lib = _required()
    H, W = x.shape[-2:]
    src = x.to(torch.float32).contiguous()
    k = taps.to(torch.float32).contiguous()
    tmp, out = torch.empty_like(src), torch.empty_like(src)
    rc = lib.mocap_blur_separable(src.data_ptr(), tmp.data_ptr(), out.data_ptr(), src.numel() // (H * W), H, W, k.data_ptr(), (k.numel() - 1) // 2,
                                  int(torch.get_num_threads()))  # fmt: skip
    if rc != 0:
        raise RuntimeError(f"native blur failed ({rc})")
    return out


def squared_distance_native(edges: torch.Tensor, radius: int) -> torch.Tensor:
    """:func:`~mocap_torch.observe.distance.squared_distance_truncated` of CPU ``edges (..., H, W)``
    by the C library: the same integers (int32), exactly."""
    lib = _required()
    H, W = edges.shape[-2:]
    e = edges.to(torch.uint8).contiguous()
    out = torch.empty(e.shape, dtype=torch.int32)
    n = e.numel() // (H * W) if H * W else 0
    if n:
        rc = lib.mocap_sq_distance_truncated(e.data_ptr(), out.data_ptr(), n, H, W, int(radius), int(torch.get_num_threads()))
        if rc != 0:
            raise RuntimeError(f"native distance failed ({rc})")
    return out


def block_mean_u8_native(arr, k: int):
    """The ``k x k`` block means of an 8-bit numpy image ``(H, W)`` or ``(H, W, C)`` (H and W multiples of ``k``)
    as float32 in [0, 1], by the C library: :func:`~mocap_torch.capture.png._shrink`'s values to the bit."""
    import numpy as np

    lib = _required()
    a = np.ascontiguousarray(arr)
    H, W = a.shape[:2]
    C = a.shape[2] if a.ndim == 3 else 1
    out = np.empty((H // k, W // k, *a.shape[2:]), dtype=np.float32)
    rc = lib.mocap_block_mean_u8(a.ctypes.data, out.ctypes.data, H, W, C, int(k))
    if rc != 0:
        raise RuntimeError(f"native block mean failed ({rc})")
    return out


def png_unfilter_native(raw, height: int, width: int, channels: int):
    """The pixels ``(H, W)`` (one channel) or ``(H, W, C)`` uint8 of an 8-bit, non-interlaced PNG from its
    inflated image data ``raw`` (a buffer of ``H * (W * C + 1)`` bytes: each row's filter type, then the row),
    by the C library. A ValueError names the row of an unknown filter type."""
    import numpy as np

    lib = _required()
    src = np.frombuffer(raw, dtype=np.uint8)
    rowbytes = width * channels
    if src.size != height * (rowbytes + 1):
        raise ValueError(f"image data of {src.size} bytes, not the {height * (rowbytes + 1)} of {height} rows of {rowbytes} bytes and a filter type")
    out = np.empty((height, width, channels) if channels > 1 else (height, width), dtype=np.uint8)
    rc = lib.mocap_png_unfilter(src.ctypes.data, out.ctypes.data, height, rowbytes, channels)
    if rc != 0:
        raise ValueError(f"unknown filter type {src[(-1 - rc) * (rowbytes + 1)]} in row {-1 - rc}" if rc >= -height else f"native PNG unfilter failed ({rc})")
    return out


def supports_images(images: torch.Tensor) -> bool:
    """:func:`plate_silhouette_native` and :func:`sobel_near_native` can take these images: CPU float32, one or three channels."""
    return images.device.type == "cpu" and images.dtype == torch.float32 and images.ndim == 4 and images.shape[1] in (1, 3) and available()


def plate_silhouette_native(
    images: torch.Tensor, background: torch.Tensor, threshold: float, kernel: int, method: str = "difference",
    shadow_range: tuple[float, float] = (0.5, 0.95), chroma_threshold: float = 0.05,
) -> torch.Tensor:  # fmt: skip
    """The silhouettes of ``images (V, C, H, W)`` against the plate ``background`` (the same shape), CPU float32:
    :func:`~mocap_torch.observe.background._foreground` (``method`` ``"difference"`` or ``"shadow"``, with its
    ``shadow_range`` and ``chroma_threshold``) then :func:`~mocap_torch.observe.morphology._clean` with a
    ``kernel`` square, by the C library: the same booleans ``(V, 1, H, W)``."""
    lib = _required()
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"kernel must be a positive odd integer, got {kernel!r}")
    if method not in ("difference", "shadow"):
        raise ValueError(f"method must be 'difference' or 'shadow', got {method!r}")
    if background.shape != images.shape:
        raise ValueError(f"the plate must have the images' shape {tuple(images.shape)}, got {tuple(background.shape)}")
    V, C, H, W = images.shape
    x, b = images.to(torch.float32).contiguous(), background.to(torch.float32).contiguous()
    out = torch.empty((V, 1, H, W), dtype=torch.bool)
    if out.numel():
        lo, hi = shadow_range
        c2 = float(chroma_threshold) * float(chroma_threshold)  # the tensor path's Python product, rounded to float32 by c_float as torch rounds it
        rc = lib.mocap_plate_silhouette(
            x.data_ptr(), b.data_ptr(), out.data_ptr(), V, C, H, W, float(threshold), kernel // 2, int(torch.get_num_threads()),
            int(method == "shadow"), float(lo), float(hi), c2,
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"native plate silhouette failed ({rc})")
    return out


def sobel_near_native(images: torch.Tensor, silhouette: torch.Tensor, threshold: float, band: int) -> torch.Tensor:
    """:func:`~mocap_torch.observe.edges._edges` with ``method="sobel"`` and ``edges="near_silhouette"`` for CPU
    float32 ``images (V, 1|3, H, W)`` and bool ``silhouette (V, 1, H, W)``, by the C library: the same
    booleans ``(V, 1, H, W)``."""
    lib = _required()
    V, C, H, W = images.shape
    if C not in (1, 3):
        raise ValueError(f"images must have 1 or 3 channels, got {C}")
    x = images.to(torch.float32).contiguous()
    s = silhouette.to(torch.bool).reshape(V, 1, H, W).contiguous()
    out = torch.empty((V, 1, H, W), dtype=torch.bool)
    if out.numel():  # the threshold and the hair (1 - 1e-6) go as c_float: rounded to float32 as torch rounds its scalars
        rc = lib.mocap_sobel_near(x.data_ptr(), s.data_ptr(), out.data_ptr(), V, C, H, W, (8.0 * threshold) ** 2, 1.0 - 1e-6, int(band), int(torch.get_num_threads()))
        if rc != 0:
            raise RuntimeError(f"native Sobel edges failed ({rc})")
    return out


_KINDS = {"fixed": 0, "revolute": 1, "continuous": 1, "prismatic": 2}
_bodies: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def supports_poses(body, q: torch.Tensor) -> bool:
    """:func:`pose_capsules_native` can place these poses: CPU float32, no gradient asked for, at most 64 frames and parts."""
    return (
        q.device.type == "cpu" and q.dtype == torch.float32 and body.dtype == torch.float32 and body.device.type == "cpu"
        and not (torch.is_grad_enabled() and q.requires_grad) and len(body._parent) <= MAX_FRAMES and body.L <= MAX_PARTS
        and available()
    )  # fmt: skip


def _tree(body):
    """The body's constant kinematic tables, as the C library takes them (cached per model; its shape's lengths are read
    at every call, since :meth:`~mocap_torch.body.BodyModel.set_shape` changes them in place)."""
    tree = _bodies.get(body)
    if tree is None:
        i32 = lambda x: torch.tensor(x, dtype=torch.int32)  # noqa: E731
        ax = body._axes  # (F, 3) float64, each frame's joint axis
        x, y, z = ax.unbind(-1)
        zero = torch.zeros_like(x)
        K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(-1, 3, 3)
        R0 = body._off_R  # (F, 3, 3) float64
        A = torch.stack([R0, R0 @ K, R0 @ K @ K], 1).to(torch.float32).reshape(-1, 27).contiguous()
        pdir = (R0 @ ax[..., None])[..., 0].to(torch.float32).contiguous()
        tree = (
            i32(body._parent), i32([_KINDS[k] for k in body._kind]), i32(body._dof), A, pdir,
            body.part_link.to(torch.int32).contiguous(), body.marker_link.to(torch.int32).contiguous(),
        )  # fmt: skip
        _bodies[body] = tree
    return tree


def _camera_table(cameras) -> torch.Tensor:
    """``(V, 23)`` float32: R, t, fx, skew, cx, fy, cy, the five distortion coefficients, (fx + fy) / 2 (lattice.c's ``cam``).

    Kept on the (frozen) :class:`~mocap_torch.cameras.Cameras` it was made of, until one of its tensors is
    replaced or changed in place: built anew it took 150 us of a 300 us call of 50 particles."""
    key = tuple((x.data_ptr(), x._version) for x in (cameras.K, cameras.dist, cameras.R, cameras.t))
    cached = cameras.__dict__.get("_native_table")
    if cached is not None and cached[0] == key:
        return cached[1]
    K = cameras.K.to(torch.float32)
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])  # as project_parts computes it
    intr = torch.stack([K[:, 0, 0], K[:, 0, 1], K[:, 0, 2], K[:, 1, 1], K[:, 1, 2]], -1)
    table = torch.cat([cameras.R.to(torch.float32).reshape(-1, 9), cameras.t.to(torch.float32), intr, cameras.dist.to(torch.float32), f[:, None]], -1).contiguous()
    object.__setattr__(cameras, "_native_table", (key, table))
    return table


def _poses(body, q: torch.Tensor, cameras, min_depth: float, capsules: bool, joints: bool):
    """One call of lattice.c's ``mocap_pose_capsules``: the capsules and validity, and the joints, of those asked for (else None)."""
    lib = _required()
    parent, kind, dof, A, pdir, part_link, marker_link = _tree(body)
    P, L, J = q.shape[0], body.L, body.J
    V = len(cameras) if capsules else 0
    stride = -(-max(P, 1) // 16) * 16  # whole tiles of lattice.c's B = 16 particles: the lanes past P read zeros
    qt = torch.nn.functional.pad(q.detach().t(), (0, stride - P)).contiguous()  # (D, stride); pad by 0 returns the transposed view
    cos, sin = torch.cos(qt), torch.sin(qt)
    off_t = body.off_t.to(torch.float32).contiguous()
    pts = body.part_pts.to(torch.float32).contiguous()
    radii = body.radii.to(torch.float32).contiguous()
    markers = body.marker_pts.to(torch.float32).contiguous()
    cam = _camera_table(cameras) if capsules else None
    caps = torch.empty(8, V, L, P, dtype=torch.float32) if capsules else None
    valid = torch.empty(V, L, P, dtype=torch.bool) if capsules else None
    out = torch.empty(P, J, 3, dtype=torch.float32) if joints else None
    ptr = lambda x: None if x is None else x.data_ptr()  # noqa: E731
    if P:
        rc = lib.mocap_pose_capsules(
            qt.data_ptr(), cos.data_ptr(), sin.data_ptr(), P, stride, len(body._parent), parent.data_ptr(), kind.data_ptr(), dof.data_ptr(),
            A.data_ptr(), off_t.data_ptr(), pdir.data_ptr(), L, part_link.data_ptr(), pts.data_ptr(), radii.data_ptr(), V, ptr(cam),
            float(min_depth), J, marker_link.data_ptr(), markers.data_ptr(), int(torch.get_num_threads()), ptr(caps), ptr(valid), ptr(out),
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"native pose kernel failed ({rc})")
    return (Capsules(*caps.unbind(0)) if capsules else None), valid, out


def pose_capsules_native(body, q: torch.Tensor, cameras, min_depth: float = 0.1) -> tuple[Capsules, torch.Tensor]:
    """Poses ``(P, D)`` -> their parts' :class:`~mocap_torch.scores.kernel.Capsules` (each ``(V, L, P)``) and validity ``(V, L, P)``,
    by the C library: ``body(q).axes`` through :func:`~mocap_torch.render.raster.project_parts` and ``Capsules.from_projection``
    in one pass, equal to them to float32 rounding (``tests/test_kernel.py``)."""
    caps, valid, _ = _poses(body, q, cameras, min_depth, True, False)
    return caps, valid


def pose_joints_native(body, q: torch.Tensor) -> torch.Tensor:
    """Poses ``(P, D)`` -> :meth:`~mocap_torch.body.BodyModel.joints` ``(P, J, 3)`` by the C library (float32 rounding apart)."""
    return _poses(body, q, None, 0.1, False, True)[2]


_chains: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def reach_native(body, q: torch.Tensor, joint: int, dofs: tuple[int, ...], target: torch.Tensor, iterations: int = 6, damping: float = 1e-3) -> torch.Tensor:
    """:meth:`~mocap_torch.body.BodyModel.reach` by the C library: the same steps, per pose, in double (the
    poses agree with the tensor path's to rounding, ``tests/test_kernel.py``). The tensor path took 3.6 ms for
    32 poses, some 2,500 small torch operations; this takes a few microseconds a pose.
    Poses that :func:`supports_poses` does not take go to the tensor path."""
    if not supports_poses(body, q) or not 1 <= len(dofs) <= 3:
        return body.reach(q, joint, dofs, target, iterations, damping)
    lib = _required()
    _, kind, dof, A, pdir, _, _ = _tree(body)
    per = _chains.setdefault(body, {})
    key = (int(joint), tuple(int(d) for d in dofs))
    if key not in per:
        chain, slot, sign = body.reach_chain(joint, dofs)
        i32 = lambda x: torch.tensor(x, dtype=torch.int32)  # noqa: E731
        per[key] = (i32(chain), i32(key[1]), i32(slot), int(sign))
    chain, d, slot, sign = per[key]
    axes = per.get("axes")
    if axes is None:
        axes = per["axes"] = body._axes.to(torch.float32).contiguous()
        per["limits"] = (body.lower.to(torch.float32).contiguous(), body.upper.to(torch.float32).contiguous())
    lower, upper = per["limits"]
    out = body.clamp(q.detach()).to(torch.float32).contiguous().clone()
    goal = target.detach().to(torch.float32).contiguous()
    off_t = body.off_t.to(torch.float32).contiguous()
    marker = body.marker_pts[joint].to(torch.float32).contiguous()
    N, D = out.shape
    if N:
        rc = lib.mocap_reach(
            out.data_ptr(), N, D, goal.data_ptr(), kind.data_ptr(), dof.data_ptr(), A.data_ptr(), off_t.data_ptr(), pdir.data_ptr(),
            axes.data_ptr(), len(chain), chain.data_ptr(), marker.data_ptr(), len(d), d.data_ptr(), slot.data_ptr(), lower.data_ptr(),
            upper.data_ptr(), int(sign), int(iterations), float(damping), 1,
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"native reach failed ({rc})")
    return out
