"""Time ``mocap-track`` end to end on a video capture, as a user sees it (issue #15, item 4).

    python scripts/bench_rig.py encode PNG_CAPTURE OUT [--narrow cam1,cam2] [--crf 20] [--qualisys]
    python scripts/bench_rig.py time CAPTURE [overrides ...]

``encode`` turns a PNG capture (e.g. ``mocap-synth out=DIR width=1088 height=1920 fps=60
frames=100``) into a video-only one (libx264, yuv420p; no background/, no masks/),
the cameras named in ``--narrow`` cropped by 8 px at the right as the issue's recording had
them (their calibration left as it was); with ``--qualisys`` the folder is as a lab hands it over:
the calibration as a Qualisys ``session.qca.txt`` (no ``calibration.toml``, no ``scene.toml``),
the truth kept as ``ground_truth.trc``. ``time`` runs ``mocap-track`` on it twice, one frame
and all of them, and prints the frames per second of the difference (the start-up, the
background estimate and the calibration check cancel out) and the full run's ``stage_s``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image


def write_qualisys(path: Path, cameras) -> None:
    """The calibration as Qualisys Track Manager exports it (``.qca.txt``): each camera's centre in
    mm, its axes (x right, y up, z back) in the world by column, intrinsics in 1/64 pixels."""
    import torch

    from mocap_torch.cameras import rodrigues

    sub = 64.0
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<calibration source="session.qca" type="regular">', "  <cameras>"]
    for c in cameras:
        R = rodrigues(torch.tensor(c.rotation, dtype=torch.float64)).numpy()
        C = -R.T @ np.asarray(c.translation, dtype=np.float64) * 1000.0
        Q = R.T @ np.diag([1.0, -1.0, -1.0])
        r = " ".join(f'r{i + 1}{j + 1}="{float(Q[j, i])!r}"' for i in range(3) for j in range(3))
        K, d = np.asarray(c.matrix, dtype=np.float64), [float(v) for v in c.distortions] + [0.0] * (5 - len(c.distortions))
        w, h = int(c.size[0]), int(c.size[1])
        lines += [
            f'    <camera active="1" avg-residual="0.4" serial="{c.name}" model="Miqus Video" viewrotation="0">',
            f'      <fov_video left="0" top="0" right="{w - 1}" bottom="{h - 1}"/>',
            f'      <transform x="{float(C[0])!r}" y="{float(C[1])!r}" z="{float(C[2])!r}" {r}/>',
            f'      <intrinsic focallength="6.0" sensorMinU="0" sensorMaxU="{w * sub - 1!r}" sensorMinV="0" sensorMaxV="{h * sub - 1!r}" '
            f'focalLengthU="{float(K[0, 0]) * sub!r}" focalLengthV="{float(K[1, 1]) * sub!r}" centerPointU="{float(K[0, 2]) * sub!r}" '
            f'centerPointV="{float(K[1, 2]) * sub!r}" skew="{float(K[0, 1]) * sub!r}" radialDistortion1="{d[0]!r}" radialDistortion2="{d[1]!r}" radialDistortion3="{d[4]!r}" '
            f'tangentalDistortion1="{d[2]!r}" tangentalDistortion2="{d[3]!r}"/>',
            "    </camera>",
        ]
    path.write_text("\n".join(lines + ["  </cameras>", "</calibration>", ""]))


def encode(src: Path, out: Path, narrow: set[str], crf: int, preset: str, qualisys: bool = False) -> None:
    import av

    from mocap_torch.capture import load_capture

    cap = load_capture(src, validate_images=False)
    fps = cap.fps
    (out / "videos").mkdir(parents=True, exist_ok=False)
    # as recorded: the calibration in another tool's format, no scene.toml; the truth kept as the reference
    for name in ("ground_truth.trc",) if qualisys else ("calibration.toml", "scene.toml", "ground_truth.trc"):
        if (src / name).is_file():
            shutil.copy(src / name, out / name)
    if qualisys:
        write_qualisys(out / "session.qca.txt", cap.calibrations)
    for cam in cap.camera_names:
        frames = sorted((src / "images" / cam).glob("*.png"))
        with av.open(str(out / "videos" / f"{cam}.mp4"), "w") as c:
            s = c.add_stream("libx264", rate=round(fps))
            with Image.open(frames[0]) as im:
                w, h = im.size
            s.width, s.height = (w - 8 if cam in narrow else w), h
            s.pix_fmt = "yuv420p"
            s.options = {"crf": str(crf), "preset": preset}
            for p in frames:
                with Image.open(p) as im:
                    rgb = np.asarray(im.convert("RGB"))[:, : s.width]
                for pk in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")):
                    c.mux(pk)
            for pk in s.encode():
                c.mux(pk)
        print(f"{cam}: {s.width}x{s.height}, {len(frames)} frames at {fps:g} frames/s")


def _track(capture: Path, run_dir: Path, overrides: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, the decoding process included) of one ``mocap-track``."""
    cmd = ["mocap-track", f"capture.path={capture}", f"hydra.run.dir={run_dir}", "output.progress=false", *overrides]
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    r1, t1 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    return t1 - t0, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def time_runs(capture: Path, overrides: list[str]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        one, cpu_one = _track(capture, Path(tmp) / "one", [*overrides, "capture.frames=1"])
        full_dir = Path(tmp) / "full"
        full, cpu_full = _track(capture, full_dir, overrides)
        info = json.loads((full_dir / "run.json").read_text())
    n = info["frames"][1] - info["frames"][0]
    stage = {k: round(v, 2) for k, v in info["stage_s"].items()}
    print(f"machine: {_cpu_name()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"1 frame: {one:.1f} s; {n} frames: {full:.1f} s; end to end {(n - 1) / (full - one):.1f} frames/s "
          f"(tracked {info['fps']:.1f} frames/s, steady {info['fps_steady'] or 0:.1f}, elapsed {info['elapsed_s']:.1f} s)")
    print(f"CPU: {cpu_one:.1f} s and {cpu_full:.1f} s: {1e3 * (cpu_full - cpu_one) / (n - 1):.0f} ms of CPU per frame")
    print(f"stage_s: {stage}")
    print("ms per frame: " + ", ".join(f"{k} {1e3 * v / n:.1f}" for k, v in stage.items() if k != "body_shape"))
    if info.get("person_model"):
        pm = info["person_model"]
        print(f"person model: found {100 * pm['found_rate']:.0f} % of the views, used {100 * (pm['used_rate'] or 0):.0f} %, {pm['seconds']:.1f} s before tracking")
    if "overlays" in stage:
        print(f"overlays: {100 * stage['overlays'] / full:.0f} % of the run's wall time")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("encode")
    e.add_argument("src", type=Path)
    e.add_argument("out", type=Path)
    e.add_argument("--narrow", default="")
    e.add_argument("--crf", type=int, default=20)
    e.add_argument("--preset", default="medium")
    e.add_argument("--qualisys", action="store_true", help="as recorded: session.qca.txt instead of calibration.toml, no scene.toml")
    t = sub.add_parser("time")
    t.add_argument("capture", type=Path)
    t.add_argument("overrides", nargs="*")
    a = p.parse_args()
    if a.cmd == "encode":
        encode(a.src, a.out, {n for n in a.narrow.split(",") if n}, a.crf, a.preset, a.qualisys)
    else:
        time_runs(a.capture, a.overrides)


if __name__ == "__main__":
    sys.exit(main())
