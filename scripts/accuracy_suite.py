#!/usr/bin/env python
"""The held-out accuracy suite (issue #13): scenes nobody tuned to, tracked with one config.

    python scripts/accuracy_suite.py                               # generate what is missing, track, report
    python scripts/accuracy_suite.py --body paper8 --jobs 2 --label before
    python scripts/accuracy_suite.py --label before -- diffusion=static   # overrides for mocap-track after --
    python scripts/accuracy_suite.py --list                        # the scene table, nothing run
    python scripts/accuracy_suite.py --label before --report-only --json suite.json --markdown suite.md
    python scripts/accuracy_suite.py --body full --label oracle --true-shape     # each subject's true lengths as a body_shape.json

Scenes (:data:`SCENES`): capture folders from the independent generator
``../shared/tools/foreign_scene`` (its own renderer, body, cameras and
furniture) and from ``mocap-synth`` on real motion capture (CMU, Xia styled
walks, the clips in ``tests/data/bvh``), with girth, height, bone proportions,
furniture and seeds spread; plus our default scene (the procedural walk), which
is reported apart. They are generated on first use into
``$MOCAP_TORCH_CACHE/suite/<name>-<hash of the generation arguments>`` (default
``~/.cache/mocap_torch/suite``), never into the repository.

Every scene is tracked with the same config, ``mocap-track capture.path=SCENE
body=B`` plus the overrides after ``--``, into ``outputs/suite/<label>/<scene>-<body>/``;
a rerun with the same label reuses the complete runs (mocap-track's own
``resume``). The report gives per scene the mean and max 3D error of Pelvis,
LKnee and LAnkle, the recovery time after each occlusion, the MPJPE over all
the joints the model reports, and frames per second; then the held-out scenes'
overall row (mean of the per-scene means, max of the maxes, worst recovery),
the worst scene (by LAnkle mean) and the issue's bars.

``paper8`` is judged only on the scenes its 8 degrees of freedom can follow
(:func:`paper8_floor`, :data:`PAPER8_FLOOR_SHARE`); the full body on all of them.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Iterable, Optional

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
CMU_UNITS = 0.056444  # metres per unit of the CMU (and Xia) BVH files
FPS = 30.0
KEY_JOINTS = ("Pelvis", "LKnee", "LAnkle")

# The bars (cm, s): paper8 must meet them on every scene it is judged on; the full body's are its goal.
BARS = {
    "paper8": {"Pelvis": 8.0, "LKnee": 9.0, "LAnkle": 11.1, "recovery_s": 0.52},
    "full": {"Pelvis": 4.0, "LKnee": 4.5, "LAnkle": 5.5},
}

# --------------------------------------------------------------------------------------------- scenes


@dataclass(frozen=True)
class SceneSpec:
    """One scene of the suite.

    ``motion`` is a path with ``{shared}`` / ``{repo}`` placeholders; ``start`` is in seconds into
    the BVH (converted to a source frame for foreign_scene); ``frames`` None takes the suite's
    ``--frames``, capped at what the motion holds from ``start``. ``obstacles``: ``home`` or ``none``
    for foreign_scene (its own furniture search), the preset ``home`` (furnished) or ``open`` for
    mocap-synth. ``height`` (``motion.height``) and ``proportions`` (``body.<bone>_scale``) are
    mocap-synth's; foreign_scene draws the BVH's own skeleton, so only its girth varies.
    ``hide_start``: mocap-synth adds a cabinet between the subject's first position and two
    cameras, so that the subject is partly hidden on the first frame.
    """

    name: str
    generator: str  # foreign | synth | default
    motion: Optional[str] = None
    what: str = ""  # what the motion holds
    units: float = CMU_UNITS
    start: float = 0.0
    frames: Optional[int] = None
    seed: int = 0
    girth: float = 1.0
    obstacles: str = "home"
    height: Optional[float] = None
    proportions: dict = field(default_factory=dict)
    hide_start: bool = False

    def motion_path(self, shared: Path) -> Optional[Path]:
        if not self.motion:
            return None
        return Path(self.motion.format(shared=shared, repo=REPO))


CMU131 = "{shared}/data/cmu/131_01.bvh"
XIA = "{shared}/data/xia/%s.bvh"
CLIPS = "{repo}/tests/data/bvh/%s.bvh"

SCENES: tuple[SceneSpec, ...] = (
    # ---- foreign_scene: its own body on the BVH's skeleton; girth, furniture, seed and motion vary
    SceneSpec("F1-cmu131-start", "foreign", CMU131, "CMU 131_01 from rest: start, first steps, a side step", start=0.0, seed=1, girth=1.0, obstacles="home"),
    SceneSpec("F2-cmu131-walk", "foreign", CMU131, "CMU 131_01 4-9 s: walk with turns, stop, side steps", start=3.5, seed=2, girth=1.25, obstacles="none"),
    SceneSpec("F3-xia-angry", "foreign", XIA % "angry_13_000", "Xia angry walk (fast, wide)", seed=3, girth=0.85, obstacles="home"),
    SceneSpec("F4-xia-sexy", "foreign", XIA % "sexy_01_000", "Xia 'sexy' walk (crossing steps)", seed=4, girth=1.15, obstacles="none"),
    SceneSpec("F5-cmu132-hop", "foreign", CLIPS % "cmu_132_24_hop_left_foot", "CMU 132_24: hopping on the left leg, right knee bent", seed=5, girth=0.95,
              obstacles="home"),
    SceneSpec("F6-cmu83-sidestep", "foreign", CLIPS % "cmu_83_63_wide_sidestep", "CMU 83_63: a wide side step, ankles 1 m apart, deep straddle", seed=6,
              girth=1.3, obstacles="none"),
    # ---- mocap-synth on real motion: height, bone proportions, girth, furniture and seed vary
    SceneSpec("S1-cmu131-start", "synth", CMU131, "CMU 131_01 0-5 s: start, side steps, walk", start=0.0, seed=11, girth=0.9, obstacles="home",
              height=1.62, proportions={"thigh": 1.08, "shin": 0.95}),
    SceneSpec("S2-cmu131-walk", "synth", CMU131, "CMU 131_01 3.3-8.3 s: walk, turn, stop, side steps", start=3.3, seed=12, girth=1.2, obstacles="open",
              height=1.90, proportions={"torso": 0.92, "upper_arm": 1.1, "forearm": 1.05}),
    SceneSpec("S3-xia-depressed", "synth", XIA % "depressed_13_000", "Xia depressed walk (slow, bent)", seed=13, girth=0.8, obstacles="home",
              height=1.52, proportions={"shin": 1.1, "forearm": 0.9}),
    SceneSpec("S4-xia-old", "synth", XIA % "old_13_000", "Xia old-man walk (knees out)", seed=14, girth=1.3, obstacles="open",
              height=1.78, proportions={"thigh": 0.9, "hip_width": 1.1}, hide_start=True),
    SceneSpec("S5-cmu132-hop", "synth", CLIPS % "cmu_132_24_hop_left_foot", "CMU 132_24: hopping on the left leg, right knee bent", seed=15, girth=1.1,
              obstacles="home", height=1.95, proportions={"thigh": 1.05, "shin": 1.05, "torso": 0.9}),
    SceneSpec("S6-cmu83-sidestep", "synth", CLIPS % "cmu_83_63_wide_sidestep", "CMU 83_63: a wide side step, ankles 1 m apart, deep straddle", seed=16,
              girth=0.95, obstacles="open", height=1.70, proportions={"shoulder_width": 1.1, "upper_arm": 0.92, "thigh": 0.95}),
    SceneSpec("S7-cmu131-walkseg", "synth", CMU131, "CMU 131_01 4.3-6.3 s: the straight walk between its side steps", start=4.3, frames=60, seed=18,
              girth=1.05, obstacles="home", height=1.75, proportions={"torso": 1.08, "hip_width": 0.9}),
    # ---- the default scene: our procedural walk, reported apart from the held-out scenes
    SceneSpec("D0-default", "default", None, "the default scene: procedural walk among furniture (mocap_torch.synth.default_scene)"),
)

PROPORTION_KEYS = {  # SceneSpec.proportions key -> mocap-synth option
    "thigh": "body.thigh_scale",
    "shin": "body.shin_scale",
    "torso": "body.torso_scale",
    "upper_arm": "body.upper_arm_scale",
    "forearm": "body.forearm_scale",
    "hip_width": "body.hip_scale",
    "shoulder_width": "body.shoulder_scale",
}


def check_scene_table(scenes: Iterable[SceneSpec] = SCENES) -> list[str]:
    """What is wrong with the table against the issue (empty when nothing): counts, ranges, names."""
    scenes = list(scenes)
    problems = []
    names = [s.name for s in scenes]
    if len(set(names)) != len(names):
        problems.append(f"scene names repeat: {names}")
    held = [s for s in scenes if s.generator != "default"]
    for kind in ("foreign", "synth"):
        n = sum(s.generator == kind for s in held)
        if n < 6:
            problems.append(f"{n} {kind} scenes, the issue asks for at least 6")
    if sum(s.generator == "default" for s in scenes) != 1:
        problems.append("the default scene must be in the table once")
    for s in scenes:
        if s.generator not in ("foreign", "synth", "default"):
            problems.append(f"{s.name}: unknown generator {s.generator!r}")
        if s.generator != "default" and not s.motion:
            problems.append(f"{s.name}: a held-out scene needs a motion file")
        if not 0.8 <= s.girth <= 1.3:
            problems.append(f"{s.name}: girth {s.girth} outside 0.8-1.3")
        if s.generator == "foreign":
            if s.obstacles not in ("home", "none"):
                problems.append(f"{s.name}: foreign obstacles must be home|none")
            if s.height is not None or s.proportions or s.hide_start:
                problems.append(f"{s.name}: foreign_scene draws the BVH's own skeleton (no height/proportions/hide_start)")
        if s.generator == "synth":
            if s.obstacles not in ("home", "open"):
                problems.append(f"{s.name}: synth obstacles (preset) must be home|open")
            if s.height is None or not 1.5 <= s.height <= 1.95:
                problems.append(f"{s.name}: height {s.height} outside 1.5-1.95 m")
            for k, v in s.proportions.items():
                if k not in PROPORTION_KEYS:
                    problems.append(f"{s.name}: unknown proportion {k!r}")
                elif not 0.9 <= v <= 1.1:
                    problems.append(f"{s.name}: {k} factor {v} outside 0.9-1.1")
    seeds = [s.seed for s in held]
    if len(set(seeds)) != len(seeds):
        problems.append("held-out scenes should each have their own seed")
    return problems


# --------------------------------------------------------------------------------------------- paper8 eligibility
#
# paper8 has the torso's x, y, z and heading, and the flexion of both hips and both knees: each
# leg moves in the vertical plane through its hip joint along the heading (its "sagittal plane"),
# the hips sit level at +-half the hip width from the pelvis, and the flexions are bounded by the
# URDF's limits. A knee or an ankle outside that plane (hip abduction, a side step, a cross-over,
# a wide stance, knees turned out), or beyond the limits, is a distance that no paper8 pose can
# close: its representation floor. Per frame the heading is chosen to make the floor smallest
# (least squares over both knees and both ankles), with the subject's own hip width, so the floor
# is what the 8 degrees of freedom cannot do, not what a wrong body size costs.
#
# A scene is judged for paper8 when the mean floor over its frames of each knee and each ankle
# (the worse side) is at most PAPER8_FLOOR_SHARE of the bar for that joint (LKnee 9.0 cm,
# LAnkle 11.1 cm, the paper's own errors): at least half of the bar is left to the tracking. Past
# that, the scene measures mostly the model's missing degrees of freedom, whatever the tracker
# does. (The right side is held to the left's bars: a right leg outside the model spoils the
# silhouette fit of the whole body.) The bound comes from the bars and the model, chosen before
# any scene was tracked.
PAPER8_FLOOR_SHARE = 0.5
PAPER8_HIP_FLEX = (-0.6, 2.0)  # rad, paper8.urdf lhip_flex/rhip_flex limits
PAPER8_KNEE_FLEX = (0.0, 2.5)  # rad, paper8.urdf lknee/rknee limits
PAPER8_HEADINGS = np.radians(np.arange(-45.0, 45.5, 1.0))  # searched around the hip line's own heading


def _beyond(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0)


def paper8_floor(names: list[str], xyz: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame representation floor (metres) of ``LKnee, LAnkle, RKnee, RAnkle`` for paper8.

    Args:
        names, xyz: ground-truth joints ``(F, J, 3)`` (metres, Z up) with at least the pelvis,
            hips, knees and ankles.

    Returns:
        ``{joint: (F,)}``: the distance of the joint from the closest point paper8 can put it
        at, with the heading that makes the four floors smallest: the out-of-plane distance,
        and, where the true (in-plane) hip or knee flexion is beyond the URDF's limits, the
        chord that the limit leaves (``2 L sin(excess / 2)``, combined in quadrature).
    """
    J = {n: np.asarray(xyz[:, names.index(n)], dtype=np.float64) for n in ("Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle")}
    P = J["Pelvis"]
    hips = J["LHip"] - J["RHip"]
    w = np.linalg.norm(hips, axis=1)
    th0 = np.arctan2(hips[:, 1], hips[:, 0])  # direction of the subject's left, horizontal
    th = th0[:, None] + PAPER8_HEADINGS[None, :]  # (F, A)
    left = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], -1)  # (F, A, 3)
    lat = {}
    for s, sg in (("L", 1.0), ("R", -1.0)):
        hip = P[:, None] + sg * 0.5 * w[:, None, None] * left
        for j in ("Knee", "Ankle"):
            lat[s + j] = np.abs(((J[s + j][:, None] - hip) * left).sum(-1))  # (F, A)
    cost = sum(v**2 for v in lat.values())
    best = cost.argmin(1)
    rows = np.arange(len(best))
    up = np.array([0.0, 0.0, 1.0])
    out = {}
    for s in "LR":
        l_best = left[rows, best]  # (F, 3)
        fwd = np.cross(l_best, up)
        thigh = J[s + "Knee"] - J[s + "Hip"]
        shin = J[s + "Ankle"] - J[s + "Knee"]

        def flex(v):  # in-plane angle from straight down, forward positive
            return np.arctan2((v * fwd).sum(1), -(v * up).sum(1))

        hip_flex = flex(thigh)
        knee_flex = hip_flex - flex(shin)
        L_thigh, L_shin = np.linalg.norm(thigh, axis=1), np.linalg.norm(shin, axis=1)
        knee_chord = 2 * L_thigh * np.sin(0.5 * np.minimum(_beyond(hip_flex, *PAPER8_HIP_FLEX), math.pi))
        ankle_chord = 2 * L_shin * np.sin(0.5 * np.minimum(_beyond(knee_flex, *PAPER8_KNEE_FLEX), math.pi))
        out[s + "Knee"] = np.hypot(lat[s + "Knee"][rows, best], knee_chord)
        out[s + "Ankle"] = np.hypot(lat[s + "Ankle"][rows, best], np.hypot(knee_chord, ankle_chord))
    return out


def paper8_eligibility(names: list[str], xyz: np.ndarray) -> dict:
    """The criterion's values for a scene's ground truth: mean floors (cm), their limits, and the verdict."""
    fl = paper8_floor(names, xyz)
    knee = max(float(np.nanmean(fl["LKnee"])), float(np.nanmean(fl["RKnee"]))) * 100
    ankle = max(float(np.nanmean(fl["LAnkle"])), float(np.nanmean(fl["RAnkle"]))) * 100
    lim_knee = PAPER8_FLOOR_SHARE * BARS["paper8"]["LKnee"]
    lim_ankle = PAPER8_FLOOR_SHARE * BARS["paper8"]["LAnkle"]
    P, N = xyz[:, names.index("Pelvis")], xyz[:, names.index("Neck")] if "Neck" in names else None
    lean = None
    if N is not None:
        v = N - P
        lean = float(np.degrees(np.percentile(np.arccos(np.clip(v[:, 2] / np.linalg.norm(v, axis=1), -1, 1)), 95)))
    return {
        "knee_floor_cm": knee,
        "ankle_floor_cm": ankle,
        "knee_limit_cm": lim_knee,
        "ankle_limit_cm": lim_ankle,
        "frames_over_10cm": float(np.mean(np.max(np.stack(list(fl.values())), 0) > 0.10)),
        "torso_lean_p95_deg": lean,
        "eligible": bool(knee <= lim_knee and ankle <= lim_ankle),
    }


# --------------------------------------------------------------------------------------------- generation


def cache_root() -> Path:
    root = os.environ.get("MOCAP_TORCH_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "mocap_torch") / "suite"


def bvh_info(path: Path) -> tuple[int, float]:
    """(frames, frame time) from a BVH's MOTION header."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        frames = dt = None
        for line in fh:
            low = line.strip().lower()
            if low.startswith("frames:"):
                frames = int(low.split(":", 1)[1])
            elif low.startswith("frame time:"):
                dt = float(low.split(":", 1)[1])
                break
    if frames is None or not dt:
        raise ValueError(f"{path}: no 'Frames:'/'Frame Time:' in its MOTION header")
    return frames, dt


def scene_frames(spec: SceneSpec, shared: Path, frames: int) -> int:
    """The scene's length at 30 fps: the asked-for frames, capped at what the motion holds from ``start``."""
    n = spec.frames or frames
    path = spec.motion_path(shared)
    if path is None:
        return n
    nf, dt = bvh_info(path)
    if spec.generator == "foreign":
        step = max(1, int(round(1.0 / dt / FPS)))
        first = int(round(spec.start / dt))
        available = len(range(first, nf, step))
    else:
        available = int(math.floor(((nf - 1) * dt - spec.start) * FPS + 1e-9)) + 1
    return max(1, min(n, available))


def _synth_overrides(spec: SceneSpec, shared: Path, frames: int) -> dict:
    o = {
        "motion.bvh": str(spec.motion_path(shared)),
        "motion.units": spec.units,
        "motion.start": spec.start,
        "frames": frames,
        "seed": spec.seed,
        "preset": spec.obstacles,
        "body.girth": spec.girth,
    }
    if spec.height is not None:
        o["motion.height"] = spec.height
    for k, v in sorted(spec.proportions.items()):
        o[PROPORTION_KEYS[k]] = v
    if spec.hide_start:
        o["obstacles"] = _hiding_obstacles(o)
    return o


def _hiding_obstacles(o: dict) -> list[dict]:
    """The preset's furniture plus a 1.3 m bookcase 0.55 m from the subject's first position, on the side of
    the two cameras that see it from closest, so that its legs and hips are hidden from them at frame 0."""
    from mocap_torch.synth import build_scene, get_preset

    scene = build_scene({k: v for k, v in o.items() if k != "obstacles"})
    p0 = scene.motion.joint("Pelvis")[0, :2]
    cams = np.stack([np.asarray(c.translation) for c in scene.calibrations])
    R = [np.asarray(c.rotation) for c in scene.calibrations]
    import torch

    from mocap_torch.cameras import rodrigues

    centres = np.stack([-(rodrigues(torch.tensor(r, dtype=torch.float64)).numpy().T @ t) for r, t in zip(R, cams)])
    d = np.linalg.norm(centres[:, :2] - p0, axis=1)
    near = np.argsort(d)[:2]
    toward = centres[near, :2].mean(0) - p0
    toward /= np.linalg.norm(toward)
    c = p0 + 0.55 * toward
    yaw = math.atan2(toward[1], toward[0])
    obstacles = [asdict(ob) for ob in get_preset(o["preset"]).obstacles]
    obstacles.append({"center": [round(float(c[0]), 4), round(float(c[1]), 4), 0.65], "size": [0.45, 1.3, 1.3], "yaw": round(yaw, 4), "style": "bookcase"})
    return obstacles


def _hydra_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in v.items()) + "}"
    return str(v)


def _foreign_args(spec: SceneSpec, shared: Path, foreign: Path, frames: int) -> list[str]:
    path = spec.motion_path(shared)
    _, dt = bvh_info(path)
    return [
        "--bvh", str(path), "--units-m", repr(spec.units), "--frames", str(frames), "--start", str(int(round(spec.start / dt))),
        "--obstacles", spec.obstacles, "--girth", repr(spec.girth), "--seed", str(spec.seed),
    ]  # fmt: skip


def scene_dir(spec: SceneSpec, shared: Path, foreign: Path, frames: int) -> Path:
    """``cache_root() / <name>-<hash>``: the hash covers everything that decides the folder's content."""
    h = hashlib.sha256()
    if spec.generator == "synth":
        from mocap_torch.synth import config_hash, to_config

        h.update(config_hash(to_config(_synth_overrides(spec, shared, frames))).encode())
    elif spec.generator == "foreign":
        h.update(json.dumps(_foreign_args(spec, shared, foreign, frames)).encode())
        for name in ("make_scene.py", "bvh.py", "camera.py", "trc.py"):
            h.update((foreign / name).read_bytes())
        h.update(spec.motion_path(shared).read_bytes())
    else:
        raise ValueError(spec.generator)
    return cache_root() / f"{spec.name}-{h.hexdigest()[:12]}"


def generate(spec: SceneSpec, shared: Path, foreign: Path, frames: int, workers: int) -> tuple[Optional[Path], str, float]:
    """The scene's capture folder, generated if missing: (path or None, what happened, seconds)."""
    t0 = time.perf_counter()
    if spec.generator == "default":
        from mocap_torch.synth import default_scene

        return Path(default_scene()), "default scene (cached by mocap_torch)", time.perf_counter() - t0
    if spec.generator == "foreign" and not (foreign / "make_scene.py").is_file():
        return None, f"skipped: no foreign_scene at {foreign} (--foreign DIR)", 0.0
    n = scene_frames(spec, shared, frames)
    out = scene_dir(spec, shared, foreign, n)
    if (out / "calibration.toml").is_file() and (out / "ground_truth.trc").is_file():
        return out, "cached", 0.0
    out.parent.mkdir(parents=True, exist_ok=True)
    logfile = out.parent / f".{out.name}.log"
    if spec.generator == "foreign":
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
        cmd = [sys.executable, str(foreign / "make_scene.py"), *_foreign_args(spec, shared, foreign, n), "--out", str(tmp), "--workers", str(workers)]
    else:
        tmp = None
        o = _synth_overrides(spec, shared, n)
        cmd = [sys.executable, "-m", "mocap_torch.synth.cli", f"out={out}", *(f"{k}={_hydra_value(v)}" for k, v in o.items())]
    with open(logfile, "w") as fh:
        fh.write(" ".join(cmd) + "\n")
        fh.flush()
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=REPO)
    if r.returncode != 0:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        tail = logfile.read_text().strip().splitlines()[-3:]
        return None, f"FAILED (exit {r.returncode}; {logfile}): " + " | ".join(tail), time.perf_counter() - t0
    if tmp is not None:
        if out.exists():  # made by another run meanwhile
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o777 & ~umask)  # mkdtemp made it private; the finished folder is an ordinary one
            os.replace(tmp, out)
    return out, f"generated, {n} frames", time.perf_counter() - t0


def first_frame_visibility(spec: SceneSpec, path: Path, shared: Path, frames: int) -> Optional[list[float]]:
    """Visible fraction of the subject per camera on the first frame (the generators' own count), if cheap to know."""
    side = path / "suite_first_frame.json"
    if side.is_file():
        return json.loads(side.read_text())
    vis = None
    if (path / "visibility.csv").is_file():  # foreign_scene writes it
        with open(path / "visibility.csv") as fh:
            vis = [float(r["fraction"]) for r in csv.DictReader(fh) if r["frame"] == "0"]
    elif spec.generator == "synth":
        from mocap_torch.synth import build_scene

        fr = build_scene(_synth_overrides(spec, shared, scene_frames(spec, shared, frames))).render(0)
        vis = [float(v / f) if f > 0 else 0.0 for v, f in zip(fr.visible, fr.full)]
    if vis is not None:
        try:
            side.write_text(json.dumps(vis))
        except OSError:
            pass
    return vis


# --------------------------------------------------------------------------------------------- tracking


def track(scene: Path, body: str, run_dir: Path, overrides: list[str], log_dir: Path, frames: Optional[int]) -> tuple[int, float, str]:
    """Run mocap-track on one scene; (exit code, seconds, log file)."""
    cmd = [
        sys.executable, "-m", "mocap_torch.track", f"capture.path={scene}", f"body={body}", f"hydra.run.dir={run_dir}",
        "output.overlay_every=0", "output.progress=false", "device.threads=1",
    ]  # fmt: skip
    if frames is not None:
        cmd.append(f"capture.frames={frames}")
    cmd += overrides
    log_dir.mkdir(parents=True, exist_ok=True)
    logfile = log_dir / f"{run_dir.name}.log"
    t0 = time.perf_counter()
    with open(logfile, "a") as fh:  # a rerun (resumed or not) adds to the log of the run it reuses
        fh.write(f"--- {datetime.now().isoformat(timespec='seconds')}\n" + " ".join(cmd) + "\n")
        fh.flush()
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=REPO)
    return r.returncode, time.perf_counter() - t0, str(logfile)


# --------------------------------------------------------------------------------------------- metrics


def mpjpe_mm(errors_csv: Path) -> Optional[float]:
    """Mean over frames and over every joint the run reports of the 3D error, in mm (errors.csv's ``*_cm``)."""
    if not errors_csv.is_file():
        return None
    vals = []
    with open(errors_csv) as fh:
        for row in csv.DictReader(fh):
            for k, v in row.items():
                if k.endswith("_cm") and v not in ("", "nan"):
                    x = float(v)
                    if math.isfinite(x):
                        vals.append(x)
    return float(np.mean(vals)) * 10.0 if vals else None


def run_summary(metrics: dict, mpjpe: Optional[float] = None) -> dict:
    """The suite's numbers of one run from its ``metrics.json`` (see mocap_torch.metrics.evaluate)."""
    jc = metrics.get("joints_cm", {})
    out = {}
    for j in KEY_JOINTS:
        s = jc.get(j) or {}
        out[j] = {"mean": s.get("mean"), "max": s.get("max")}
    rec = metrics.get("recovery_s")
    out["recovery_s"] = list(rec) if rec else []  # [] : the scene has no occlusion
    out["mpjpe_mm"] = mpjpe
    out["fps"] = metrics.get("fps")
    out["fps_steady"] = metrics.get("fps_steady")
    out["frames"] = metrics.get("frames")
    return out


# body_shape.json's segments against the ground truth's (true_segments: the trunk is its pelvis_to_neck)
SHAPE_SEGMENTS = {"thigh": "thigh", "shin": "shin", "trunk": "pelvis_to_neck", "upper_arm": "upper_arm", "forearm": "forearm"}


def shape_summary(path: Path, truth: dict, true_girth: Optional[float] = None) -> Optional[dict]:
    """A run's fitted segment lengths (``body.shape=auto``'s body_shape.json) against the true ones, and the
    table's (the lengths before the fit, scaled by height): ``{segment: {fitted, table, true}}``, ``seconds``;
    and ``girth``: its girth factor, fitted or measured (``body.shape_girth=area``), the table's (scaled with
    the height) and ``true_girth`` (the scene's girth where its subject is the model's own body, else None)."""
    if not path.is_file():
        return None
    d = json.loads(path.read_text())
    out: dict = {"seconds": d.get("seconds"), "segments": {}}
    girth = (d.get("shape") or {}).get("girth")
    if girth is not None:
        table = (d.get("girth_area") or {}).get("given", (d.get("stature_m") or {}).get("scaled", 1.0))
        out["girth"] = {"fitted": girth, "table": table, "true": true_girth}
    for seg, true_name in SHAPE_SEGMENTS.items():
        fitted = (d.get("lengths_m") or {}).get(seg)
        factor = (d.get("shape") or {}).get(seg)
        if fitted is None or true_name not in truth:
            continue
        out["segments"][seg] = {"fitted": fitted, "table": fitted / factor if factor else None, "true": truth[true_name]}
    return out


def shape_overall(rows: dict[str, dict]) -> dict:
    """Per segment over the scenes: mean absolute error (cm) of the fitted and of the table's lengths, and mean signed error."""
    acc: dict = {}
    for r in rows.values():
        for seg, v in ((r.get("body_shape") or {}).get("segments") or {}).items():
            a = acc.setdefault(seg, {"fitted": [], "table": []})
            a["fitted"].append(v["fitted"] - v["true"])
            if v.get("table") is not None:
                a["table"].append(v["table"] - v["true"])
    out = {
        seg: {
            "fitted_abs_cm": 100 * float(np.mean(np.abs(a["fitted"]))), "fitted_bias_cm": 100 * float(np.mean(a["fitted"])),
            "table_abs_cm": 100 * float(np.mean(np.abs(a["table"]))) if a["table"] else None, "scenes": len(a["fitted"]),
        }  # fmt: skip
        for seg, a in acc.items()
    }
    known = [g for g in ((r.get("body_shape") or {}).get("girth") for r in rows.values()) if g and g.get("true") is not None]
    if known:  # a factor, not cm
        out["girth"] = {
            "fitted_abs": float(np.mean([abs(g["fitted"] - g["true"]) for g in known])), "fitted_bias": float(np.mean([g["fitted"] - g["true"] for g in known])),
            "table_abs": float(np.mean([abs(g["table"] - g["true"]) for g in known])), "scenes": len(known),
        }  # fmt: skip
    return out


def _shape_lines(b: dict, markdown: bool) -> list[str]:
    """The body-shape table of one body's runs: per scene fitted / table / true length (cm) of each segment, and its cost."""
    runs = {**b["held_out"], **({b["default_name"]: b["default"]} if b.get("default") else {})}
    runs = {n: r for n, r in runs.items() if r.get("body_shape")}
    if not runs:
        return []
    segs = [k for k in SHAPE_SEGMENTS if any(k in r["body_shape"]["segments"] for r in runs.values())]
    girths = any(r["body_shape"].get("girth") for r in runs.values())
    rows = []
    for n, r in runs.items():
        sh = r["body_shape"]
        cells = [n]
        for k in segs:
            v = sh["segments"].get(k)
            cells.append("-" if v is None else f"{100 * v['fitted']:.1f} / {_f(None if v['table'] is None else 100 * v['table'])} / {100 * v['true']:.1f}")
        if girths:
            g = sh.get("girth")
            cells.append("-" if g is None else f"{g['fitted']:.2f} / {_f(g['table'], 2)} / {_f(g['true'], 2)}")
        cells.append(_f(sh.get("seconds")))
        rows.append(cells)
    ov = shape_overall({n: r for n, r in runs.items() if n in b["held_out"]})
    if ov:
        g = ov.get("girth")
        rows.append(
            ["held-out mean abs error (bias)"]
            + [f"{ov[k]['fitted_abs_cm']:.1f} ({ov[k]['fitted_bias_cm']:+.1f}) / {_f(ov[k]['table_abs_cm'])}" if k in ov else "-" for k in segs]
            + ([f"{g['fitted_abs']:.2f} ({g['fitted_bias']:+.2f}) / {g['table_abs']:.2f} ({g['scenes']} scenes)" if g else "-"] if girths else [])
            + [""]
        )  # fmt: skip
    head = ["scene", *(f"{k} fitted / table / true cm" for k in segs), *(["girth fitted / table / true"] if girths else []), "fit s"]
    return [
        "",
        "body shape (body.shape=auto): each segment's fitted length, the table's (scaled by height) and the truth; the girth factor "
        "(true only where the subject is the model's own body, mocap-synth's and the default scene's)",
        _table([head, *rows], markdown, header=True),
    ]


def worst_recovery(recoveries: Iterable[list]) -> Any:
    """The worst of several scenes' recovery lists: None ("never") if any never recovered, the max otherwise,
    "-" when no scene had an occlusion."""
    allr = [r for rs in recoveries for r in rs]
    if not allr:
        return "-"
    if any(r is None for r in allr):
        return None
    return max(allr)


def overall(rows: dict[str, dict]) -> dict:
    """Over several scenes' run summaries: mean of the per-scene means, max of the maxes, worst recovery."""
    out: dict[str, Any] = {"scenes": len(rows)}
    for j in KEY_JOINTS:
        means = [r[j]["mean"] for r in rows.values() if r[j]["mean"] is not None]
        maxes = [r[j]["max"] for r in rows.values() if r[j]["max"] is not None]
        out[j] = {"mean": float(np.mean(means)) if means else None, "max": float(max(maxes)) if maxes else None}
    out["recovery_s"] = worst_recovery(r["recovery_s"] for r in rows.values())
    mp = [r["mpjpe_mm"] for r in rows.values() if r.get("mpjpe_mm") is not None]
    out["mpjpe_mm"] = float(np.mean(mp)) if mp else None
    fps = [r["fps"] for r in rows.values() if r.get("fps")]
    out["fps"] = float(np.mean(fps)) if fps else None
    if rows:
        key = lambda n: -1.0 if rows[n]["LAnkle"]["mean"] is None else rows[n]["LAnkle"]["mean"]  # noqa: E731
        out["worst_scene"] = max(rows, key=key)
        out["worst_by"] = "LAnkle mean"
    return out


def passes(row: dict, body: str) -> dict:
    """Each of the issue's bars (BARS[body]) met or not by one run (or the overall row); 'pass' for all of them."""
    bars = BARS[body]
    res = {}
    for j in KEY_JOINTS:
        m = row[j]["mean"]
        res[j] = m is not None and m <= bars[j]
    if "recovery_s" in bars:
        rec = row["recovery_s"]
        if rec == "-" or rec == []:
            res["recovery_s"] = True
        elif isinstance(rec, list):
            res["recovery_s"] = all(r is not None and r <= bars["recovery_s"] for r in rec)
        else:
            res["recovery_s"] = rec is not None and rec <= bars["recovery_s"]
    res["pass"] = all(res.values())
    return res


def true_segments(trc_path: Path) -> tuple[dict, list[str], np.ndarray]:
    """The subject's true bone lengths from a ground-truth TRC (median over frames, metres), and its joints."""
    from mocap_torch.capture.trc import read_trc
    from mocap_torch.synth.retarget import segment_lengths

    t = read_trc(trc_path)
    seg = segment_lengths(list(t.names), t.xyz)
    keep = ("thigh", "shin", "pelvis_to_neck", "hip_width", "shoulder_width", "upper_arm", "forearm")
    return {k: round(seg[k], 4) for k in keep if k in seg}, list(t.names), t.xyz


def true_shape_file(d: dict, body: str, out: Path) -> Path:
    """``--true-shape``: a ``body_shape.json`` of scene ``d``'s subject for ``body``: each segment's true length
    (``true_segments_m``) over the table's at the height the tracker takes (``scene.toml``'s), girth 1."""
    import tomllib

    from mocap_torch.body import load_body

    toml = Path(d["path"]) / "scene.toml"
    height = tomllib.loads(toml.read_text()).get("subject", {}).get("height") if toml.is_file() else None
    model = load_body(body, height=height)
    table = model.segment_lengths()
    true = {("trunk" if k == "pelvis_to_neck" else k): v for k, v in (d.get("true_segments_m") or {}).items()}
    shape = {k: true[k] / table[k] for k in table if k in true and k in model.shape_names}
    path = out / "true_shape" / f"{d['name']}-{body}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"model": model.name, "height": model.height, "shape": shape}, indent=2))
    return path


# --------------------------------------------------------------------------------------------- report


def _f(x, nd=1) -> str:
    if x is None:
        return "-"
    return f"{x:.{nd}f}"


def _rec(rec) -> str:
    if rec == "-" or rec == []:
        return "-"
    if isinstance(rec, list):
        return ", ".join("never" if r is None else f"{r:.2f}" for r in rec)
    return "never" if rec is None else f"{rec:.2f}"


COLS = ["scene", "Pelvis mean/max", "LKnee mean/max", "LAnkle mean/max", "recovery s", "MPJPE mm", "fps", "bars"]


def _row_cells(name: str, r: dict, body: str) -> list[str]:
    ok = passes(r, body)
    fails = [k for k, v in ok.items() if k != "pass" and not v]
    return [
        name,
        *(f"{_f(r[j]['mean'])} / {_f(r[j]['max'])}" for j in KEY_JOINTS),
        _rec(r["recovery_s"]),
        _f(r.get("mpjpe_mm"), 0),
        _f(r.get("fps")),
        "pass" if ok["pass"] else "FAIL " + ",".join(fails),
    ]


def _table(rows: list[list[str]], markdown: bool, header: bool = False) -> str:
    """``rows`` under :data:`COLS` (or under the first row, with ``header``) as Markdown or aligned text."""
    cols, rows = (rows[0], rows[1:]) if header else (COLS, rows)
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    w = [max(len(cols[i]), *(len(r[i]) for r in rows)) for i in range(len(cols))]
    fmt = lambda r: "  ".join(c.ljust(w[i]) for i, c in enumerate(r))  # noqa: E731
    return "\n".join([fmt(cols), fmt(["-" * x for x in w]), *map(fmt, rows)])


def report_text(result: dict, markdown: bool = False) -> str:
    """The printed (or Markdown) report of a suite result (:func:`build_result`)."""
    out = []
    h = (lambda s, lvl=2: "#" * lvl + " " + s) if markdown else (lambda s, lvl=2: ("== " if lvl <= 2 else "-- ") + s)
    out.append(h(f"Accuracy suite, label {result['label']} ({result['created']}, commit {result.get('git_commit') or '?'})", 1 if markdown else 2))
    over = " ".join(result.get("overrides") or []) or "none"
    out.append(f"mocap-track overrides: {over}; {result['frames']} frames per scene (fewer where the motion is shorter); errors in cm, MPJPE over all the joints the model reports.")
    out.append("")
    out.append(h("Scenes", 3))
    srows = []
    for s in result["scenes"]:
        e = s.get("paper8") or {}
        vis = s.get("first_frame_visible")
        srows.append(
            [
                s["name"], s["generator"], str(s.get("frames") or "-"), s["what"],
                f"{_f(e.get('knee_floor_cm'))}/{_f(e.get('ankle_floor_cm'))}" + ("" if not e else (" yes" if e.get("eligible") else " no")),
                ("-" if not vis else " ".join(f"{v:.2f}" for v in vis)),
                str(len(s.get("occlusions") or [])),
            ]
        )  # fmt: skip
    scols = ["scene", "generator", "frames", "motion", "paper8 floor knee/ankle cm", "first-frame visible", "occlusions"]
    if markdown:
        out += ["| " + " | ".join(scols) + " |", "| " + " | ".join("---" for _ in scols) + " |", *("| " + " | ".join(r) + " |" for r in srows)]
    else:
        w = [max(len(scols[i]), *(len(r[i]) for r in srows)) for i in range(len(scols))] if srows else [len(c) for c in scols]
        out += ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in [scols, *srows]]
    out.append("")
    out.append(
        f"paper8 is judged where the mean representation floor of each knee and ankle (out of its hip's plane, or beyond the "
        f"URDF limits, best heading per frame) is at most {PAPER8_FLOOR_SHARE:.0%} of the bar: knee <= "
        f"{PAPER8_FLOOR_SHARE * BARS['paper8']['LKnee']:.2f} cm, ankle <= {PAPER8_FLOOR_SHARE * BARS['paper8']['LAnkle']:.2f} cm."
    )
    for body, b in result["bodies"].items():
        out.append("")
        bars = BARS[body]
        bar_text = ", ".join(f"{k} <= {v}" for k, v in bars.items())
        out.append(h(f"{body}: {'issue bars' if body == 'paper8' else 'goal'} {bar_text} (mean cm, recovery s)", 3))
        rows = [_row_cells(n, r, body) for n, r in b["held_out"].items()]
        ov = b.get("overall")
        if ov and ov["scenes"]:
            rows.append(_row_cells(f"OVERALL ({ov['scenes']} held-out)", ov, body))
        if b.get("default"):
            rows.append(_row_cells(f"{b['default_name']} (apart)", b["default"], body))
        out.append(_table(rows, markdown))
        if ov and ov["scenes"]:
            worst = ov.get("worst_scene")
            out.append(f"worst held-out scene by {ov['worst_by']}: {worst} ({_f(b['held_out'][worst]['LAnkle']['mean'])} cm)")
            npass = sum(passes(r, body)["pass"] for r in b["held_out"].values())
            out.append(f"bars met on {npass} of {len(b['held_out'])} held-out scenes" + (" (every one needed)" if body == "paper8" else ""))
        if b.get("excluded"):
            out.append("not judged (paper8 cannot follow): " + ", ".join(b["excluded"]))
        if b.get("missing"):
            out.append("no result: " + ", ".join(b["missing"]))
        out += _shape_lines(b, markdown)
    t = result.get("timings") or {}
    if t:
        out.append("")
        out.append(f"wall time: generation {t.get('generation_s', 0):.0f} s, tracking {t.get('tracking_s', 0):.0f} s")
    return "\n".join(out)


def git_commit() -> Optional[str]:
    """This checkout's commit (``-dirty`` when tracked files changed), without importing the tracker."""
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True, timeout=5)
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def build_result(label: str, frames: int, overrides: list[str], scenes: list[dict], runs: dict, bodies: list[str], timings: dict) -> dict:
    """The suite's JSON: scenes (with eligibility and true segment lengths), per-body per-scene rows, overall rows."""
    res = {
        "label": label,
        "created": datetime.now().isoformat(timespec="seconds"),
        "git_commit": git_commit(),
        "frames": frames,
        "overrides": overrides,
        "bars": BARS,
        "paper8_criterion": {
            "floor_share": PAPER8_FLOOR_SHARE,
            "knee_limit_cm": PAPER8_FLOOR_SHARE * BARS["paper8"]["LKnee"],
            "ankle_limit_cm": PAPER8_FLOOR_SHARE * BARS["paper8"]["LAnkle"],
        },
        "scenes": scenes,
        "bodies": {},
        "timings": timings,
    }
    for body in bodies:
        held, excluded, missing = {}, [], []
        default, default_name = None, None
        for s in scenes:
            r = runs.get(body, {}).get(s["name"])
            if s["generator"] == "default":
                default, default_name = r, s["name"]
                continue
            if body == "paper8" and s.get("paper8") and not s["paper8"]["eligible"]:
                excluded.append(s["name"])
                continue
            if r is None:
                missing.append(s["name"])
                continue
            held[s["name"]] = r
        b = {"held_out": held, "overall": overall(held) if held else None, "shape_overall": shape_overall(held) or None, "default": default, "default_name": default_name, "excluded": excluded, "missing": missing}
        if held:
            b["overall_pass"] = passes(b["overall"], body)
            b["all_scenes_pass"] = all(passes(r, body)["pass"] for r in held.values())
        res["bodies"][body] = b
    return res


# --------------------------------------------------------------------------------------------- main


def parse(argv: list[str]):
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    else:
        extra = []
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter, epilog="Overrides for mocap-track go after '--'.")
    ap.add_argument("--body", default="paper8,full", help="body models to track, comma separated (default paper8,full)")
    ap.add_argument("--frames", type=int, default=150, help="frames per scene at 30 fps (default 150, 5 s; shorter motions give fewer)")
    ap.add_argument("--jobs", type=int, default=2, help="runs (and generations) at a time (default 2, each mocap-track with device.threads=1)")
    ap.add_argument("--label", default=None, help="name of this suite run (default: a timestamp); the same label reuses complete runs")
    ap.add_argument("--out", default=str(REPO / "outputs" / "suite"), help="where the runs go: OUT/<label>/<scene>-<body>/")
    ap.add_argument("--foreign", default=str(SHARED / "tools" / "foreign_scene"), help="the foreign_scene tool's folder")
    ap.add_argument("--shared", default=str(SHARED), help="the shared folder with data/ (default ../shared)")
    ap.add_argument("--only", default=None, help="comma-separated scene names (or prefixes) to run")
    ap.add_argument("--list", action="store_true", help="print the scene table and exit")
    ap.add_argument("--generate-only", action="store_true", help="generate the scenes, track nothing")
    ap.add_argument("--report-only", action="store_true", help="report the runs already in OUT/<label> (needs --label)")
    ap.add_argument("--json", default=None, help="write the results as JSON here (default OUT/<label>/suite.json)")
    ap.add_argument("--markdown", default=None, help="write the report as Markdown here (default OUT/<label>/suite.md)")
    ap.add_argument("--true-shape", action="store_true",
                    help="an oracle: each scene tracked with body.shape=<its subject's true segment lengths over the table's, girth 1> (written beside the runs)")
    args = ap.parse_args(argv)
    args.overrides = extra
    return args


def main(argv: Optional[list[str]] = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    shared, foreign = Path(args.shared), Path(args.foreign)
    bodies = [b.strip() for b in args.body.split(",") if b.strip()]
    for b in bodies:
        if b not in BARS:
            print(f"accuracy_suite: unknown body {b!r}; known: {', '.join(BARS)}", file=sys.stderr)
            return 2
    problems = check_scene_table()
    if problems:
        print("accuracy_suite: the scene table is not what the issue asks for:\n  " + "\n  ".join(problems), file=sys.stderr)
    specs = list(SCENES)
    if args.only:
        want = [w.strip() for w in args.only.split(",")]
        specs = [s for s in specs if any(s.name == w or s.name.startswith(w) for w in want)]
    if args.list:
        for s in specs:
            extra = f" height {s.height}" if s.height else ""
            extra += "".join(f" {k} x{v}" for k, v in s.proportions.items())
            extra += " hidden-at-start" if s.hide_start else ""
            print(f"{s.name:22s} {s.generator:8s} {s.obstacles:5s} seed {s.seed:<3d} girth {s.girth:<4}{extra}  {s.what}")
        return 0
    if args.report_only and not args.label:
        print("accuracy_suite: --report-only needs --label", file=sys.stderr)
        return 2
    label = args.label or datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    out = Path(args.out) / label
    workers = max(1, (os.cpu_count() or 2) // max(1, args.jobs))

    # ---- generation
    t_gen = time.perf_counter()
    paths: dict[str, Path] = {}
    gen_s: dict[str, float] = {}
    if not args.report_only:
        print(f"accuracy_suite: {len(specs)} scenes into {cache_root()}")
    order = sorted(range(len(specs)), key=lambda i: specs[i].generator != "foreign")  # the slow ones first

    def gen(i):
        s = specs[i]
        p, what, dt = generate(s, shared, foreign, args.frames, workers)
        print(f"  [{order.index(i) + 1}/{len(specs)}] {s.name:22s} {s.generator:8s} {what}" + (f" ({dt:.0f} s)" if dt >= 1 else ""), flush=True)
        return s.name, p, dt

    if args.report_only:
        for s in specs:
            try:
                if s.generator == "default":
                    from mocap_torch.synth import default_scene

                    paths[s.name] = Path(default_scene())
                elif s.generator != "foreign" or (foreign / "make_scene.py").is_file():
                    p = scene_dir(s, shared, foreign, scene_frames(s, shared, args.frames))
                    if p.is_dir():
                        paths[s.name] = p
            except (OSError, ValueError):
                pass
    else:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            for name, p, dt in ex.map(gen, order):
                if p is not None:
                    paths[name] = p
                gen_s[name] = round(dt, 1)
    t_gen = time.perf_counter() - t_gen

    # ---- scene facts: true segments, paper8 eligibility, first-frame visibility
    scenes = []
    for s in specs:
        d = {k: v for k, v in asdict(s).items()}
        d["motion"] = str(s.motion_path(shared)) if s.motion else None
        p = paths.get(s.name)
        d["path"] = str(p) if p else None
        if p is not None:
            from mocap_torch.capture import load_capture

            seg, names, xyz = true_segments(p / "ground_truth.trc")
            n = scene_frames(s, shared, args.frames)
            xyz = xyz[:n]
            d["frames"] = int(xyz.shape[0])
            d["true_segments_m"] = seg
            d["paper8"] = paper8_eligibility(names, xyz)
            cap = load_capture(p)
            d["occlusions"] = [[o.start, o.end] for o in cap.scene.occlusions if o.start < n]
            d["subject_height"] = cap.scene.subject_height
            try:
                d["first_frame_visible"] = first_frame_visibility(s, p, shared, args.frames)
            except Exception as e:  # noqa: BLE001 - informational only
                d["first_frame_visible"] = None
                print(f"  {s.name}: first-frame visibility not known ({e})")
        scenes.append(d)
    print()
    for d in scenes:
        e = d.get("paper8")
        if e:
            print(
                f"  {d['name']:22s} paper8 floor knee {e['knee_floor_cm']:.1f} cm (<= {e['knee_limit_cm']:.1f}), ankle "
                f"{e['ankle_floor_cm']:.1f} cm (<= {e['ankle_limit_cm']:.1f}): {'judged' if e['eligible'] else 'not judged'}"
            )
    if args.generate_only:
        return 0

    # ---- tracking
    t_track = time.perf_counter()
    jobs = []
    for body in bodies:
        for d in scenes:
            if d["path"] is None:
                continue
            if body == "paper8" and d.get("paper8") and not d["paper8"]["eligible"]:
                continue  # not judged: not tracked either
            frames = d["frames"] if d["generator"] == "default" else None
            jobs.append((d, body, out / f"{d['name']}-{body}", frames))
    track_s: dict[str, float] = {}
    if not args.report_only:
        print(f"\naccuracy_suite: {len(jobs)} runs into {out} ({args.jobs} at a time)")

        def run(job):
            d, body, run_dir, frames = job
            extra = [f"body.shape={true_shape_file(d, body, out)}"] if args.true_shape else []
            code, dt, logf = track(Path(d["path"]), body, run_dir, args.overrides + extra, out / "logs", frames)
            status = "ok" if code == 0 else f"FAILED (exit {code}, {logf})"
            print(f"  {run_dir.name:30s} {status} ({dt:.0f} s)", flush=True)
            return run_dir.name, dt

        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            for name, dt in ex.map(run, jobs):
                track_s[name] = round(dt, 1)
    t_track = time.perf_counter() - t_track

    # ---- collect and report
    runs: dict[str, dict] = {b: {} for b in bodies}
    for d, body, run_dir, _ in jobs:
        m = run_dir / "metrics.json"
        if m.is_file():
            runs[body][d["name"]] = run_summary(json.loads(m.read_text()), mpjpe_mm(run_dir / "errors.csv"))
            true_girth = d.get("girth") if d.get("generator") in ("synth", "default") else None  # foreign_scene's body is not ours
            shape = shape_summary(run_dir / "body_shape.json", d.get("true_segments_m") or {}, true_girth)
            if shape:
                runs[body][d["name"]]["body_shape"] = shape
    timings = {"generation_s": round(t_gen, 1), "tracking_s": round(t_track, 1), "generation_per_scene_s": gen_s, "tracking_per_run_s": track_s}
    previous = out / "suite.json"
    if args.report_only and previous.is_file():  # the runs' own overrides, commit and timings, not this report's
        prev = json.loads(previous.read_text())
        if not args.overrides and prev.get("overrides"):
            args.overrides = list(prev["overrides"])
        timings = prev.get("timings") or timings
    said = args.overrides + (["body.shape=<the true lengths, --true-shape>"] if args.true_shape else [])
    result = build_result(label, args.frames, said, scenes, runs, bodies, timings)
    if args.report_only and previous.is_file():
        result["git_commit"] = prev.get("git_commit", result["git_commit"])
        result["created"] = prev.get("created", result["created"])
    text = report_text(result)
    print("\n" + text)
    out.mkdir(parents=True, exist_ok=True)
    js = Path(args.json) if args.json else out / "suite.json"
    md = Path(args.markdown) if args.markdown else out / "suite.md"
    js.write_text(json.dumps(result, indent=1, default=float) + "\n")
    md.write_text(report_text(result, markdown=True) + "\n")
    print(f"\nwritten: {js}, {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
