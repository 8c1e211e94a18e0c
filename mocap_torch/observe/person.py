"""A person model that ships inside its wheel: per camera, the subject's silhouette and 2D joints.

The model is MediaPipe's BlazePose (``pose_landmark_full.tflite`` with its
segmentation output, and ``pose_detection.tflite``), which the mediapipe
0.10.14 wheel ships (Apache-2.0) and runs offline through its legacy
``solutions`` API: nothing is downloaded at run time. It is an optional extra,
``pip install -e ".[person]"``; without it the tracker runs as before and
asking for it fails with :class:`PersonModelMissing` saying how to install it.

Per capture the model runs once, before tracking, with a progress bar
(:func:`person_detections`): one BlazePose per camera in video mode (it
tracks one person from frame to frame and runs its detector only when it
lost them), on the full-resolution frames (it crops the person itself, so the
input size hardly matters). Per frame and camera it keeps

- the 33 landmarks ``(u, v, confidence)`` in input pixels (confidence is the
  model's visibility; NaN where it found nobody), and
- the segmentation mask at the observation's processing resolution,
  thresholded at 0.5 and cut to the connected components that touch the
  detected person's keypoint box: another person beside them is not kept.

They are cached as ``person.npz`` in the run folder and under
``$MOCAP_TORCH_CACHE/person/``, keyed by the detector (name, version, model
file hash), the processing size, the frame range and the content of every
image or video file read; a rerun with the same inputs reuses them without
running the model.

Only the tracked subject counts: the tracker keeps a camera's detection only
while it agrees with the body it tracks (:func:`agrees_with_estimate`).

How the detector's joints map to ours (:data:`JOINT_MAP`): the detector marks
where a joint looks to be on the body's outline, not the joint centre. Its
hips sit on the skin of the hip, wider than our hip joint centres (and, on our
scenes, 2-4 % of the body's height off in image height), so LHip/RHip count
half; their mid-point is close to our Pelvis (1-4 % of the height) and counts
fully. Its shoulders are wider than our shoulder joints: half weight; their
mid-point is our Neck, the midpoint of our shoulder joints (1.6-2.5 % off, measured
when our Neck still sat 5 cm above them). Knees and ankles count fully (4-8 %).
Elbows and wrists are the least sure (10-14 %): half weight. Its nose and ears
are 10-15 % of the height below our Head (the top of the head), with no offset
that holds as the head turns: Head is not used.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = [
    "PersonModelMissing", "person_model_available", "require_person_model", "BlazePose", "PersonDetections",
    "person_detections", "JOINT_MAP", "DETECTOR_LANDMARKS", "map_keypoints", "agrees_with_estimate", "consistent_views", "restrict_to_person",
]  # fmt: skip

log = logging.getLogger("mocap_torch.person")

MEDIAPIPE_VERSION = "0.10.14"
INSTALL_HINT = 'pip install -e ".[person]"  (mediapipe==0.10.14, which ships the BlazePose model in its wheel)'

# BlazePose's 33 landmarks (mediapipe PoseLandmark order); left/right are the subject's own
DETECTOR_LANDMARKS = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)  # fmt: skip

# our joint -> (detector landmarks averaged, weight); see the module docstring for why
JOINT_MAP: dict[str, tuple[tuple[int, ...], float]] = {
    "Pelvis": ((23, 24), 1.0),
    "LHip": ((23,), 0.5),
    "RHip": ((24,), 0.5),
    "LKnee": ((25,), 1.0),
    "RKnee": ((26,), 1.0),
    "LAnkle": ((27,), 1.0),
    "RAnkle": ((28,), 1.0),
    "Neck": ((11, 12), 1.0),
    "LShoulder": ((11,), 0.5),
    "RShoulder": ((12,), 0.5),
    "LElbow": ((13,), 0.5),
    "RElbow": ((14,), 0.5),
    "LWrist": ((15,), 0.5),
    "RWrist": ((16,), 0.5),
}
MIN_CONFIDENCE = 0.5  # landmarks the model is less sure of than this are left out
CORE = (11, 12, 23, 24)  # shoulders and hips: the keypoint box, and agreement with the estimate


class PersonModelMissing(ImportError):
    """The person model's optional extra is not installed."""


def person_model_available() -> bool:
    """mediapipe's legacy pose solution can be imported (the ``person`` extra is installed)."""
    try:
        _import_pose()
    except PersonModelMissing:
        return False
    return True


def _import_pose():
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from mediapipe.python.solutions import pose  # noqa: PLC0415
    except Exception as e:  # ImportError, or a broken install (protobuf, numpy ABI)
        raise PersonModelMissing(f"the person model needs mediapipe ({type(e).__name__}: {e}); install it with {INSTALL_HINT}") from None
    return pose


def require_person_model(what: str = "the person model") -> None:
    """Raise :class:`PersonModelMissing` naming ``what`` and the install command when the extra is missing."""
    if not person_model_available():
        raise PersonModelMissing(f"{what} needs the optional person model; install it with {INSTALL_HINT}")


def _quiet_native_logs() -> None:
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


class BlazePose:
    """MediaPipe BlazePose (full) with segmentation, one video-mode tracker per camera.

    ``__call__(v, image)`` takes camera ``v``'s frame as ``(H, W, 3)`` uint8 RGB
    and returns ``(landmarks (33, 3) [u, v, visibility] in pixels, or None; mask
    (H, W) float32 in [0, 1], or None)``. Cameras keep their own tracking state,
    so call each camera's frames in order.
    """

    name = "mediapipe-blazepose-full"

    def __init__(self, cameras: int) -> None:
        _quiet_native_logs()
        pose = _import_pose()
        import mediapipe  # noqa: PLC0415

        self.version = str(getattr(mediapipe, "__version__", "?"))
        self._trackers = [pose.Pose(static_image_mode=False, model_complexity=1, enable_segmentation=True) for _ in range(cameras)]
        self.fingerprint = f"{self.name}-{self.version}-{_model_hash()}"

    def __call__(self, v: int, image: np.ndarray):
        H, W = image.shape[:2]
        r = self._trackers[v].process(np.ascontiguousarray(image))
        if r.pose_landmarks is None:
            return None, None
        # mediapipe's normalised coordinates put 0 at the image's left edge; pixel (0, 0) is the top-left pixel's centre
        lm = np.array([[p.x * W - 0.5, p.y * H - 0.5, p.visibility] for p in r.pose_landmarks.landmark], dtype=np.float32)
        mask = None if r.segmentation_mask is None else np.asarray(r.segmentation_mask, dtype=np.float32)
        return lm, mask

    def close(self) -> None:
        for t in self._trackers:
            t.close()


def _model_hash() -> str:
    """A short hash of the shipped model files (a changed wheel invalidates the cache)."""
    try:
        import mediapipe  # noqa: PLC0415

        root = Path(mediapipe.__file__).parent / "modules"
        h = hashlib.blake2b(digest_size=6)
        for rel in ("pose_landmark/pose_landmark_full.tflite", "pose_detection/pose_detection.tflite"):
            h.update((root / rel).read_bytes())
        return h.hexdigest()
    except Exception:  # noqa: BLE001
        return "unknown"


# ----------------------------------------------------------------------------- per-frame results
def keypoint_box(lm: np.ndarray, min_conf: float = MIN_CONFIDENCE) -> tuple[float, float, float, float] | None:
    """``(u0, v0, u1, v1)`` of the confident landmarks (all when none is), None for no landmarks."""
    if lm is None or not np.isfinite(lm[:, :2]).all():
        return None
    ok = lm[:, 2] >= min_conf
    pts = lm[ok, :2] if ok.sum() >= 2 else lm[:, :2]
    return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


def restrict_to_person(mask: np.ndarray, box, scale: float, margin: float = 0.15) -> np.ndarray:
    """The connected components of ``mask (h, w) bool`` that touch ``box`` (input pixels, scaled by ``scale``), enlarged by ``margin`` of its size."""
    if box is None or not mask.any():
        return mask
    from scipy import ndimage  # noqa: PLC0415

    h, w = mask.shape
    u0, v0, u1, v1 = (c * scale for c in box)
    mu, mv = margin * (u1 - u0) + 2, margin * (v1 - v0) + 2
    c0, r0 = max(int(np.floor(u0 - mu)), 0), max(int(np.floor(v0 - mv)), 0)
    c1, r1 = min(int(np.ceil(u1 + mu)), w - 1), min(int(np.ceil(v1 + mv)), h - 1)
    labels, n = ndimage.label(mask)
    if n <= 1:
        return mask
    inside = np.unique(labels[r0 : r1 + 1, c0 : c1 + 1])
    inside = inside[inside > 0]
    return np.isin(labels, inside)


@dataclass
class PersonDetections:
    """The person model's results for frames ``start .. start + F - 1`` of a capture.

    Attributes:
        start: the first frame.
        keypoints: ``(F, V, 33, 3)`` float32 ``(u, v, confidence)`` in input pixels, NaN where nobody was found.
        masks: ``(F, V, h, w)`` bool, at the processing size ``size``.
        size: ``(w, h)`` of the masks.
        detector: the detector's fingerprint (name, version, model hash).
        key: the cache key (detector, size, frames, file contents).
    """

    start: int
    keypoints: np.ndarray
    masks: np.ndarray
    size: tuple[int, int]
    detector: str
    key: str = ""

    @property
    def frames(self) -> int:
        return self.keypoints.shape[0]

    @property
    def found(self) -> np.ndarray:
        """``(F, V)`` bool: the model found somebody."""
        return np.isfinite(self.keypoints[..., 0]).all(-1)

    def covers(self, i: int) -> bool:
        return self.start <= i < self.start + self.frames

    def frame(self, i: int, device=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Frame ``i``: keypoints ``(V, 33, 3)``, masks ``(V, 1, h, w)`` float, found ``(V,)`` bool."""
        k = i - self.start
        kp = torch.from_numpy(self.keypoints[k]).to(device)
        m = torch.from_numpy(self.masks[k][:, None].astype(np.float32)).to(device)
        return kp, m, torch.from_numpy(self.found[k]).to(device)

    def detection_rate(self) -> float:
        return float(self.found.mean()) if self.found.size else 0.0

    def reduced(self, k: int) -> "PersonDetections":
        """The same detections with the keypoints in the pixels of frames read ``k`` times smaller
        (``Capture.frames(reduce=k)``, as a video capture is decoded for a small processing scale);
        the detector ran on the full-size frames, and the masks are at the processing size already."""
        if k == 1:
            return self
        kp = self.keypoints.copy()
        kp[..., :2] /= float(k)
        return dataclasses.replace(self, keypoints=kp)

    def save(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"start": self.start, "size": list(self.size), "detector": self.detector, "key": self.key, "mask_shape": list(self.masks.shape)}
        buf = io.BytesIO()
        np.savez_compressed(buf, keypoints=self.keypoints, masks=np.packbits(self.masks.reshape(-1)), meta=np.array(json.dumps(meta)))
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> "PersonDetections":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            shape = tuple(meta["mask_shape"])
            masks = np.unpackbits(z["masks"], count=int(np.prod(shape))).reshape(shape).astype(bool)
            return cls(int(meta["start"]), z["keypoints"].astype(np.float32), masks, tuple(meta["size"]), meta["detector"], meta["key"])


# ----------------------------------------------------------------------------- once per capture, cached
CACHE_NAME = "person.npz"


def _files_hash(capture, start: int, stop: int) -> str:
    """Hash of the content of every file the frames are read from (images, or the whole videos)."""
    h = hashlib.blake2b(digest_size=16)
    seen = set()
    for v in range(len(capture.camera_names)):
        for i in range(start, stop):
            p = capture.image_path(v, i)
            if p is None or p in seen:
                h.update(f"{v}:{i}:-".encode())
                continue
            seen.add(p)
            h.update(f"{v}:{i}:{p.name}".encode())
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
    return h.hexdigest()


def cache_key(capture, size: tuple[int, int], start: int, stop: int, detector: str) -> str:
    h = hashlib.blake2b(digest_size=12)
    h.update(json.dumps([detector, list(size), start, stop, list(capture.camera_names), _files_hash(capture, start, stop)]).encode())
    return h.hexdigest()


def _shared_cache() -> Path:
    from ..paths import cache_dir  # noqa: PLC0415

    return cache_dir() / "person"


def person_detections(
    capture,
    size: tuple[int, int],
    start: int = 0,
    stop: int | None = None,
    run_dir: str | os.PathLike | None = None,
    detector=None,
    progress: bool = True,
    shared_cache: bool = True,
) -> PersonDetections:
    """The person model over frames ``[start, stop)`` of ``capture``, from the cache or computed (with a progress bar) and cached.

    Args:
        capture: a :class:`~mocap_torch.capture.Capture`.
        size: ``(w, h)`` the masks are kept at (the observation's processing size).
        run_dir: where ``person.npz`` is written (and first looked for).
        detector: a callable like :class:`BlazePose` (built when None; it needs the ``person`` extra).
        shared_cache: also look in, and write to, ``$MOCAP_TORCH_CACHE/person/<key>.npz``.
    """
    stop = capture.n_frames if stop is None else min(int(stop), capture.n_frames)
    if detector is None:
        detector = BlazePose(len(capture.camera_names))
    key = cache_key(capture, size, start, stop, detector.fingerprint)
    places = ([Path(run_dir) / CACHE_NAME] if run_dir is not None else []) + ([_shared_cache() / f"{key}.npz"] if shared_cache else [])
    for p in places:
        if p.is_file():
            try:
                d = PersonDetections.load(p)
            except Exception as e:  # noqa: BLE001
                log.warning("person model cache %s unreadable (%s): recomputing", p, e)
                continue
            if d.key == key:
                log.info("person model: reusing %s (%d frames, found the subject in %.0f %% of the views)", p, d.frames, 100 * d.detection_rate())
                for q in places:
                    if q != p and not q.is_file():
                        d.save(q)
                return d
    d = _detect(capture, size, start, stop, detector, progress)
    d.key = key
    for p in places:
        d.save(p)
    log.info("person model: %d frames, found the subject in %.0f %% of the views; cached in %s", d.frames, 100 * d.detection_rate(), places[0] if places else "-")
    return d


def _detect(capture, size, start, stop, detector, progress) -> PersonDetections:
    from tqdm import tqdm  # noqa: PLC0415

    from .resize import processing_size, resize_masks  # noqa: PLC0415

    V = len(capture.camera_names)
    W, H = capture.image_size
    scale = size[0] / W
    # a rig of several sizes: each camera's image fills the top-left of the padded batch, and its
    # mask the top-left of the padded maps, at the one scale (as the observation pads them)
    own = [(int(w), int(h)) for w, h in capture.image_sizes]
    small_size = [processing_size(w, h, scale)[0] for w, h in own]
    F = stop - start
    kps = np.full((F, V, 33, 3), np.nan, dtype=np.float32)
    masks = np.zeros((F, V, size[1], size[0]), dtype=bool)
    bar = tqdm(capture.frames(start=start, stop=stop, masks=False), total=F, desc="person model", unit="frame", disable=not progress, file=sys.stderr)
    for batch in bar:
        k = batch.index - start
        imgs = (batch.images.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()
        if imgs.shape[-1] == 1:
            imgs = np.repeat(imgs, 3, -1)
        for v in range(V):
            if batch.present is not None and not bool(batch.present[v]):
                continue
            (w, h), (pw, ph) = own[v], small_size[v]
            lm, m = detector(v, np.ascontiguousarray(imgs[v, :h, :w]))
            if lm is None:
                continue
            kps[k, v] = lm
            if m is not None:
                small = resize_masks(torch.from_numpy(np.array(m, dtype=np.float32))[None, None], (pw, ph))[0, 0].numpy() > 0.5  # a writable copy
                masks[k, v, :ph, :pw] = restrict_to_person(small, keypoint_box(lm), scale)
    bar.close()
    return PersonDetections(start, kps, masks, tuple(size), detector.fingerprint)


# ----------------------------------------------------------------------------- what the tracker uses
def map_keypoints(landmarks: torch.Tensor, joint_names, scale: float, min_conf: float = MIN_CONFIDENCE) -> tuple[torch.Tensor, torch.Tensor]:
    """Detector landmarks ``(V, 33, 3)`` (input pixels) -> our joints ``(V, J, 3)`` ``(u, v, weight)`` at ``scale``, and a size ``(V,)``.

    A joint's weight is its :data:`JOINT_MAP` weight times the least confidence
    of the landmarks it averages (0 below ``min_conf``, for a joint we do not
    map, and for a camera where nobody was found). The size is the height of
    the confident keypoints' box (processing pixels): the scale of K's distances.
    """
    V = landmarks.shape[0]
    out = torch.zeros(V, len(joint_names), 3, dtype=torch.float32, device=landmarks.device)
    lm = torch.nan_to_num(landmarks.float(), nan=0.0)
    found = torch.isfinite(landmarks[..., 0]).all(-1)  # (V,)
    for j, name in enumerate(joint_names):
        m = JOINT_MAP.get(name)
        if m is None:
            continue
        idx, w = m
        pts = lm[:, list(idx)]
        conf = pts[..., 2].amin(-1)
        out[:, j, :2] = pts[..., :2].mean(1) * scale
        out[:, j, 2] = torch.where(conf >= min_conf, conf * w, torch.zeros_like(conf)) * found
    core = lm[:, list(CORE) + [25, 26, 27, 28]]
    ok = core[..., 2] >= min_conf
    vv = core[..., 1]
    hi = torch.where(ok, vv, torch.full_like(vv, -1e9)).amax(-1)
    lo = torch.where(ok, vv, torch.full_like(vv, 1e9)).amin(-1)
    size = ((hi - lo) * scale).clamp_min(1.0)
    size = torch.where(ok.sum(-1) >= 2, size, torch.ones_like(size))
    return out, size


def _core_mid(landmarks: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The mid-point ``(V, 2)`` of each detection's confident shoulders and hips, and whether it has one ``(V,)``."""
    core = landmarks[:, list(CORE)]
    ok = (core[..., 2] >= MIN_CONFIDENCE) & torch.isfinite(core[..., 0])
    okf = ok.to(core.dtype)
    mid = (torch.nan_to_num(core[..., :2]) * okf[..., None]).sum(1) / okf.sum(1, keepdim=True).clamp_min(1.0)
    return mid, ok.any(1)


def consistent_views(landmarks: torch.Tensor, cameras, tol: float = 0.3) -> torch.Tensor:
    """``(V,)`` bool: the cameras whose detection is of the person most cameras agree on.

    With no estimate yet (the first frame, a re-initialisation) each camera's
    detector follows whom it likes best: a bystander near one camera is that
    camera's largest person. The rays through the detections' torso mid-points
    (:func:`_core_mid`) are met pairwise; the point of the pair that the most
    other rays pass within ``tol`` metres of (ties: the closer pair) is the
    subject, and the cameras whose rays pass near it are kept. Fewer than three
    detections, or no two cameras that agree: every detection is kept (nothing
    to tell them apart by). ``cameras`` in the landmarks' pixels.
    """
    mid, ok = _core_mid(landmarks)
    idx = ok.nonzero()[:, 0].tolist()
    if len(idx) < 3:
        return ok
    o, d = cameras.rays(mid.to(cameras.dtype))  # (V, 3), (V, 3)
    best, keep = (0, math.inf), ok
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            i, j = idx[a], idx[b]
            # the mid-point of the two rays' closest approach
            w0 = o[i] - o[j]
            aa, bb, cc, dd, ee = d[i] @ d[i], d[i] @ d[j], d[j] @ d[j], d[i] @ w0, d[j] @ w0
            den = aa * cc - bb * bb
            if float(den) < 1e-9:
                continue
            si, sj = (bb * ee - cc * dd) / den, (aa * ee - bb * dd) / den
            if float(si) <= 0 or float(sj) <= 0:
                continue
            pi, pj = o[i] + si * d[i], o[j] + sj * d[j]
            gap = float((pi - pj).norm())
            if gap > tol:
                continue
            X = 0.5 * (pi + pj)
            v = X - o  # (V, 3): distance of X from each camera's ray
            dist = (v - (v * d).sum(-1, keepdim=True) * d).norm(dim=-1)
            inliers = ok & (dist <= tol) & ((v * d).sum(-1) > 0)
            score = (int(inliers.sum()), -gap)
            if score > best:
                best, keep = score, inliers
    return keep if best[0] >= 2 else ok


def agrees_with_estimate(landmarks: torch.Tensor, projected: torch.Tensor, factor: float = 0.5) -> torch.Tensor:
    """``(V,)`` bool: each camera's detection is of the tracked subject.

    The rule: the mid-point of the detection's confident shoulders and hips
    lies within ``factor`` times the estimate's projected height (its joints'
    box) of the mid-point of the same joints' projections of the previous
    estimate. ``landmarks (V, 33, 3)`` and ``projected (V, J, 2)`` (the
    estimate's joints, the same pixels). A camera where nobody was found is False.
    """
    mid, ok = _core_mid(landmarks)
    centre = projected.mean(1)
    height = (projected[..., 1].amax(1) - projected[..., 1].amin(1)).clamp_min(1.0)
    return ok & ((mid - centre).norm(dim=-1) <= factor * height)
