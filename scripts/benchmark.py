#!/usr/bin/env python
"""Speed of mocap_torch: likelihood throughput, tracking frame rate, scaling, memory.

    python scripts/benchmark.py                       # everything, a table on stdout
    python scripts/benchmark.py --json bench.json     # and the figures as JSON
    python scripts/benchmark.py --only likelihood --eager

Sections:

- likelihood: particle-camera evaluations per second of P + C, whole body, the
  ``full`` model, on ``../shared/data/sequenceB_1`` (four real 640x480 images
  and masks; observation maps precomputed at half resolution), for 1,000,
  4,000 and 20,000 particles, with 1 and 2 CPU threads (and CUDA when there is
  one); by the C lattice kernel (``native``, the tracker's default on CPU:
  ``likelihood.native``), by the tensor path torch.compile'd (``compiled``)
  and, with ``--eager``, eager too; the parts summed as the paper and the C++
  reference do (``union=False``) and their union (``union=True``, the
  tracker's default).
- tracking: frames per second end to end (PNG decoding and observations
  included) on the default scene at 640x480 input, PCO + Ad (50) and PCO + Sd
  (200), with 1 and 2 torch threads: over the whole run (the first frame's
  search and torch.compile's warm-up included) and after the first 10 frames,
  and the split of a frame's time by stage; and each configuration as a user
  sees it (``fps_user``): the whole ``mocap-track`` command, default outputs,
  on a scene of the accuracy suite with furniture (``--user-scene``,
  F1-cmu131-start), its wall time less that of a 1-frame run, ``--user-runs``
  times (``fps_user_runs``; ``fps_user`` is their median).
- scaling: how the default likelihood's time grows with particles, cameras, image size.
- memory: peak resident memory of tracking runs of growing length.

Every figure is measured here, on this machine, and printed with it.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

from mocap_torch import bookkeeping

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "sequenceB_1"


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "python": platform.python_version(),
        "load_average": os.getloadavg()[0],
        "git_commit": bookkeeping.git_commit(),  # of the mocap_torch measured (a checkout's own with PYTHONPATH)
    }


def _time(fn, min_s: float = 1.0, warmup: int = 2, windows: int = 3) -> float:
    """Seconds per call: the fastest of ``windows`` windows of at least ``min_s`` each.

    These machines share their cores with other tenants; the fastest window is
    the figure least disturbed by them (as ``timeit`` advises).
    """
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(windows):
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            if torch.cuda.is_available():
                torch.cuda.synchronize()
            el = time.perf_counter() - t0
            if el >= min_s and n >= 3:
                break
        best = min(best, el / n)
    return best


def _sequence_maps(device, scale=0.5, views=None):
    from mocap_torch.capture import load_capture
    from mocap_torch.observe import ObservationModel
    from mocap_torch.scores import FrameMaps

    cap = load_capture(SHARED)
    obs = ObservationModel(scale=scale)(cap.frame(0, device=device), cap.mask(0, device=device))
    cams = cap.cameras(device=device).scaled(obs.scale)
    maps = FrameMaps.from_observations(obs, cams)
    if views is not None and views != len(cams):
        # more (or fewer) cameras: repeat the four real ones
        idx = [i % len(cams) for i in range(views)]
        c = cams.select(idx)
        maps = FrameMaps(c, maps.silhouette[idx], maps.distance[idx], maps.silhouette_area[idx], maps.max_distance)
    return maps


def _poses(body, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = body.zero_pose(n).cpu()
    q[:, 0], q[:, 1], q[:, 2] = 0.1347, 0.9401, 0.8673
    q = q + 0.05 * torch.randn(n, body.D, generator=g)
    return body.clamp(q.to(body.device))


def bench_likelihood(args) -> list[dict]:
    from mocap_torch.body import load_body
    from mocap_torch.scores import Likelihood

    rows = []
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for device in devices:
        maps = _sequence_maps(device)
        body = load_body("full", device=device)
        # the C kernel (likelihood.native, the tracker's default on CPU), then the tensor path compiled (and eager)
        paths = ([("native", True, True)] if device == "cpu" else []) + [("compiled", True, False)] + ([("eager", False, False)] if args.eager else [])
        for path, compiled, use_native in paths:
            for union in (False, True):
                lik = Likelihood(body, scores="PC", union=union, compile=compiled, native=use_native)
                for threads in ([1, 2] if device == "cpu" else [torch.get_num_threads()]):
                    torch.set_num_threads(threads)
                    for n in args.particles:
                        if union and path == "eager" and n > args.union_max:
                            continue  # eager pair tests of 20,000 particles need ~8 GB
                        q = _poses(body, n)
                        with torch.no_grad():
                            dt = _time(lambda: lik.scores(q, maps), min_s=args.min_s)
                        row = {
                            "particles": n, "threads": threads, "device": device, "compiled": compiled, "native": use_native, "path": path,
                            "union": union, "evals_per_s": n * len(maps.cameras) / dt, "ms_per_call": dt * 1e3,
                        }  # fmt: skip
                        rows.append(row)
                        print(
                            f"  likelihood {device:4} threads={threads} {path:8} union={union!s:5} "
                            f"P={n:6d}: {row['evals_per_s']:12,.0f} evals/s ({dt * 1e3:8.2f} ms)",
                            flush=True,
                        )
    torch.set_num_threads(args.threads)
    return rows


STAGES = (
    ("frames", "frames: waiting for the PNG decoding threads"),
    ("observations", "observations: silhouettes, edges, distance maps"),
    ("likelihood.kinematics", "kinematics"),
    ("likelihood.projection", "projection of the capsules"),
    ("likelihood.scores", "rendering + scores: the sample lattice and its lookups, one fused kernel"),
    ("diffusion", "resampling and diffusion"),
    ("init", "initialisation search (re-initialisations)"),
    ("refine", "gradient refinement of the estimate (filter.refine)"),
)


def bench_tracking(args) -> list[dict]:
    """End-to-end frame rate of mocap-track on the default scene, by stage."""
    from hydra import compose, initialize_config_dir

    from mocap_torch.config import register
    from mocap_torch.paths import config_dir
    from mocap_torch.track import run

    register()
    rows = []
    user_scene = _suite_scene(args.user_scene) if args.user_runs > 0 else None
    for threads in args.tracking_threads:
        for scores, diffusion, particles in (("PCO", "adaptive", 50), ("PCO", "static", 200)):
            over = [
                f"scores={scores}", f"diffusion={diffusion}", f"diffusion.particles={particles}",
                f"capture.frames={args.frames}", "output.overlay_every=0", "output.plots=false", "output.progress=false",
                f"device.threads={threads}", "likelihood.profile=true", "resume=false", *args.set,
            ]  # fmt: skip
            with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
                cfg = compose(config_name="track", overrides=over)
            out = Path(args.workdir) / f"track_{scores}_{diffusion}_{threads}"
            summary = run(cfg, out)
            info = json.loads((out / "run.json").read_text())
            # the split of a steady frame (after the first 10: the search and torch.compile's warm-up)
            st, n = info["stage_s_steady"], info["steady_frames"]
            split = {k: 1e3 * st.get(k, 0.0) / n for k, _ in STAGES}
            total = 1e3 / (summary["fps_steady"] or summary["fps"])  # fps_steady: None for runs of 10 frames or fewer
            likelihood_rest = 1e3 * st.get("likelihood", 0.0) / n - sum(split[k] for k in split if k.startswith("likelihood."))
            split["likelihood.fusion"] = max(likelihood_rest, 0.0)
            split["other"] = max(total - sum(split.values()), 0.0)
            row = {
                "scores": scores, "diffusion": diffusion, "particles": particles, "threads": threads, "overrides": list(args.set),
                "body_shape_s": info.get("stage_s", {}).get("body_shape"),
                "fps": summary["fps"], "fps_steady": summary.get("fps_steady"), "frames": summary["frames"], "ms_per_frame": split,
                "errors_cm": {j: summary.get("metrics", {}).get("joints_cm", {}).get(j, {}).get("mean") for j in ("Pelvis", "LKnee", "LAnkle")},
            }  # fmt: skip
            rows.append(row)
            print(
                f"  tracking {scores} {diffusion:8} {particles:4d} particles, {threads} thread(s): {summary['fps']:6.1f} frames/s "
                f"over the run, {row['fps_steady'] or float('nan'):6.1f} after the first 10 frames",
                flush=True,
            )
            if args.user_runs > 0:
                u = user_fps(args, user_scene, scores, diffusion, particles, threads)
                runs = u["runs"]
                row.update({
                    "user_scene": u["scene"], "fps_user": statistics.median(r["fps_user"] for r in runs),
                    "fps_user_runs": [r["fps_user"] for r in runs], "cold_1frame_s": u["cold_1frame_s"], "cold_first_frame_s": u["cold_first_frame_s"],
                    "user_runs": runs,
                })  # fmt: skip
                print(
                    f"      as a user sees it on {u['scene']} ({runs[0]['frames']} frames, whole command less a 1-frame run): "
                    + ", ".join(f"{r['fps_user']:.1f}" for r in runs) + " frames/s (the body-shape fit in them: "
                    + ", ".join(f"{r['body_shape_s']:.1f}" for r in runs) + f" s); {runs[0]['reinitialisations']} re-initialisations",
                    flush=True,
                )
                print(  # the figure above falls when the 1-frame command gets faster: the wall times themselves
                    f"      the {runs[0]['frames']}-frame command: " + ", ".join(f"{r['wall_s']:.1f}" for r in runs) + " s of wall time",
                    flush=True,
                )
                print(
                    "      a 1-frame command: " + ", ".join(f"{r['wall_1frame_s']:.1f}" for r in runs) + " s, of which its frame "
                    "(run.json elapsed_s: the search, and torch.compile's warm-up from the cache where a graph is compiled): " + ", ".join(f"{r['first_frame_s']:.1f}" for r in runs) + " s",
                    flush=True,
                )
                print("      overlays (a PNG every 50 frames): " + ", ".join(f"{r['overlays_ms_per_frame']:.1f}" for r in runs) + " ms a frame on average", flush=True)
                print(f"      cold (empty inductor and mocap_torch caches): {u['cold_1frame_s']:.1f} s, of which its frame {u['cold_first_frame_s']:.1f} s", flush=True)
            if row["body_shape_s"]:
                print(f"      {row['body_shape_s']:7.2f} s before tracking: the body shape fit (body.shape; 0 with none or a FILE)", flush=True)
            print(f"      {total:7.2f} ms per steady frame:", flush=True)
            for k, label in STAGES + (("likelihood.fusion", "softmax fusion and the rest of the likelihood call"), ("other", "other (estimate, fit, outputs, Python)")):
                print(f"      {split[k]:7.2f} ms/frame  {label}", flush=True)
    return rows


def _suite_scene(name: str) -> Path:
    """A scene of ``scripts/accuracy_suite.py`` by name (generated into its cache if missing), or a capture folder."""
    if Path(name).expanduser().is_dir():
        return Path(name).expanduser()
    import importlib.util

    spec = importlib.util.spec_from_file_location("accuracy_suite", ROOT / "scripts" / "accuracy_suite.py")
    suite = importlib.util.module_from_spec(spec)
    sys.modules["accuracy_suite"] = suite  # its dataclasses look themselves up there
    spec.loader.exec_module(suite)
    match = [s for s in suite.SCENES if s.name == name or s.name.startswith(name + "-")]
    if len(match) != 1:
        raise SystemExit(f"benchmark: --user-scene {name!r} is neither a folder nor one suite scene ({', '.join(s.name for s in suite.SCENES)})")
    path, what, _ = suite.generate(match[0], ROOT.parent / "shared", ROOT.parent / "shared" / "tools" / "foreign_scene", 150, 2)
    if path is None:
        raise SystemExit(f"benchmark: suite scene {name}: {what}")
    return path


def _wall(cmd: list[str], log: Path, env: dict | None = None) -> float:
    """Wall time of a whole command (seconds), its output to ``log``; it must succeed."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"benchmark: {' '.join(cmd)} exited {r.returncode}; see {log}")
    return dt


def user_fps(args, scene: Path, scores: str, diffusion: str, particles: int, threads: int) -> dict:
    """Frames/s as a user sees them: the whole ``mocap-track`` command's wall time on ``scene``, less that of
    a 1-frame run, over the frames between; ``args.user_runs`` pairs, each its own figure.

    The commands are run as a user types them (default outputs: overlays every
    50 frames, plots, the body-shape fit), with the inductor cache warm (a
    first run warms it and is not counted). ``body_shape_s`` is run.json's
    time of the shape fit, which a 1-frame run does not do; it holds the
    tracking of the capture's first 2 s (and torch.compile's warm-up where a graph is compiled), so it is
    stated beside the figure, not taken out of it.
    """
    # the console command, as a user types it (its entry point starts the decoding process before the
    # imports, mocap_torch._warm); `python -m mocap_torch.track` where it is not installed beside this Python
    script = Path(sys.executable).with_name("mocap-track")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "mocap_torch.track"]
    base = [
        *command, f"capture.path={scene}", f"scores={scores}", f"diffusion={diffusion}",
        f"diffusion.particles={particles}", f"device.threads={threads}", "resume=false", *args.set,
    ]  # fmt: skip
    work = Path(args.workdir) / f"user_{scene.name}_{scores}_{diffusion}_{threads}"
    n = args.user_frames

    def one(k: int, nframes: int, tag: str, env: dict | None = None) -> tuple[float, dict]:
        out = work / f"{tag}{k}"
        wall = _wall([*base, f"capture.frames={nframes}", f"hydra.run.dir={out}"], work / f"{tag}{k}.log", env)
        info = json.loads((out / "run.json").read_text())
        with open(out / "states.csv") as fh:
            info["reinitialisations"] = sum(int(r["reinitialised"]) for r in csv.DictReader(fh))
        return wall, info

    work.mkdir(parents=True, exist_ok=True)
    # a cold start, as on a fresh machine: empty inductor and mocap_torch caches (the C kernel is built again)
    cold = work / "cold-caches"
    shutil.rmtree(cold, ignore_errors=True)
    cold_env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cold / "inductor"), "MOCAP_TORCH_CACHE": str(cold / "mocap_torch")}
    cold_s, cold_info = one(0, 1, "cold", cold_env)
    shutil.rmtree(cold, ignore_errors=True)
    one(0, 1, "warm")  # fills the usual inductor cache for this config
    runs = []
    for k in range(args.user_runs):
        w1, info1 = one(k, 1, "one")
        wn, info = one(k, n, "run")
        frames = int(info["frames"][1] - info["frames"][0])
        shape = float(info.get("stage_s", {}).get("body_shape") or 0.0)
        runs.append({
            "wall_s": wn, "wall_1frame_s": w1, "first_frame_s": info1.get("elapsed_s"), "frames": frames, "body_shape_s": shape,
            "fps_user": (frames - 1) / max(wn - w1, 1e-9),
            "fps_steady": info.get("fps_steady"), "reinitialisations": info.get("reinitialisations"),
            "overlays_ms_per_frame": 1e3 * float(info.get("stage_s", {}).get("overlays", 0.0)) / max(frames, 1),
            "stage_s": info.get("stage_s"),
        })  # fmt: skip
    return {"scene": scene.name, "runs": runs, "cold_1frame_s": cold_s, "cold_first_frame_s": cold_info.get("elapsed_s")}


def bench_scaling(args) -> list[dict]:
    from mocap_torch.body import load_body
    from mocap_torch.scores import Likelihood

    rows = []
    torch.set_num_threads(args.threads)
    body = load_body("full")
    lik = Likelihood(body, scores="PC", compile=True, union=True, native=True)  # the tracker's defaults
    base = _sequence_maps("cpu")

    def one(kind, value, maps, n):
        q = _poses(body, n)
        with torch.no_grad():
            dt = _time(lambda: lik.scores(q, maps), min_s=args.min_s / 2)
        rows.append({"axis": kind, "value": value, "particles": n, "cameras": len(maps.cameras), "ms": dt * 1e3})
        evals = n * len(maps.cameras) / dt
        rows[-1]["evals_per_s"] = evals
        print(f"  scaling {kind:9} {value!s:>9}: {dt * 1e3:9.2f} ms  ({evals:12,.0f} evals/s)", flush=True)

    for n in (50, 200, 1000, 4000, 20000):  # noqa: B007
        one("particles", n, base, n)
    for v in (1, 2, 4, 8):
        one("cameras", v, _sequence_maps("cpu", views=v), 1000)
    for scale, label in ((0.25, "160x120"), (0.5, "320x240"), (1.0, "640x480"), (2.0, "1280x960")):
        if scale <= 1.0:
            maps = _sequence_maps("cpu", scale=scale)
        else:  # upsample the full-resolution maps
            from mocap_torch.scores import FrameMaps

            m = _sequence_maps("cpu", scale=1.0)
            up = lambda x: torch.nn.functional.interpolate(x, scale_factor=2, mode="nearest")  # noqa: E731
            maps = FrameMaps(m.cameras.scaled(2.0), up(m.silhouette), up(m.distance) * 2, m.silhouette_area * 4, m.max_distance * 2)
        one("image", label, maps, 1000)
    return rows


def bench_memory(args) -> list[dict]:
    """Peak resident memory of tracking runs of growing length (separate processes).

    Read from ``VmHWM`` of ``/proc/self/status``, which starts anew at exec;
    ``ru_maxrss`` would carry over this benchmark's own peak into the child.
    """
    rows = []
    for frames in args.memory_frames:
        code = (
            "import resource, sys\n"
            "from hydra import compose, initialize_config_dir\n"
            "from mocap_torch.config import register\n"
            "from mocap_torch.paths import config_dir\n"
            "from mocap_torch.track import run\n"
            "register()\n"
            "with initialize_config_dir(config_dir=str(config_dir()), version_base='1.3'):\n"
            f"    cfg = compose(config_name='track', overrides=['capture.frames={frames}', 'output.overlay_every=0', 'output.plots=false', 'output.progress=false'])\n"
            f"run(cfg, sys.argv[1])\n"
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')]\n"
            "print('PEAK_KB', int(hwm[0].split()[1]) if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
        )
        out = Path(args.workdir) / f"memory_{frames}"
        r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True)
        peak = next((int(line.split()[1]) for line in r.stdout.splitlines() if line.startswith("PEAK_KB")), None)
        rows.append({"frames": frames, "peak_mb": None if peak is None else peak / 1024})
        print(f"  memory {frames:5d} frames: peak {rows[-1]['peak_mb'] or float('nan'):.0f} MB", flush=True)
        if peak is None:
            print(r.stderr[-2000:])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--only", nargs="+", choices=["likelihood", "tracking", "scaling", "memory"])
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 4000, 20000])
    ap.add_argument("--eager", action="store_true", help="also measure the eager (not compiled) likelihood")
    ap.add_argument("--tracking-threads", type=int, nargs="+", default=[1, 2], help="torch threads of the tracking runs")
    ap.add_argument("--union-max", type=int, default=4000, help="largest particle count measured with likelihood.union (slow)")
    ap.add_argument("--threads", type=int, default=2, help="CPU threads for tracking and scaling")
    ap.add_argument("--frames", type=int, default=150, help="frames of the default scene to track")
    ap.add_argument("--memory-frames", type=int, nargs="+", default=[60, 300])
    ap.add_argument("--min-s", type=float, default=1.5, help="seconds per likelihood measurement")
    ap.add_argument("--workdir", default="/tmp/mocap_torch_benchmark")
    ap.add_argument("--user-scene", default="F1-cmu131-start", help="capture folder, or accuracy-suite scene, of the user-visible frame rate (default F1-cmu131-start: furniture, a walk among it)")
    ap.add_argument("--user-runs", type=int, default=3, help="user-visible measurements per tracking row (whole commands; 0 skips them)")
    ap.add_argument("--user-frames", type=int, default=150, help="frames of the user-visible runs")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="mocap-track overrides of the tracking runs (e.g. filter.refine=none)")
    args = ap.parse_args(argv)
    from mocap_torch.scores import allow_recompiles

    allow_recompiles()  # many likelihoods (bodies, selections, map sizes) in this one process
    Path(args.workdir).mkdir(parents=True, exist_ok=True)
    if not SHARED.is_dir() and (args.only is None or {"likelihood", "scaling"} & set(args.only)):
        print(f"benchmark: {SHARED} not found (the likelihood and scaling sections need sequenceB_1)", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    result = {"machine": machine()}
    print("machine: " + ", ".join(f"{k}={v}" for k, v in result["machine"].items()), flush=True)
    todo = args.only or ["likelihood", "tracking", "scaling", "memory"]
    if "likelihood" in todo:
        print("likelihood throughput (full model, P + C, sequenceB_1, 4 cameras at 320x240; union=False is the paper's summed P, union=True the default):")
        result["likelihood"] = bench_likelihood(args)
    if "tracking" in todo:
        print("tracking (default scene, 640x480 input):")
        result["tracking"] = bench_tracking(args)
    if "scaling" in todo:
        print(f"scaling (full model, P + C, compiled, union of parts, {args.threads} threads; 1,000 particles unless the particles vary):")
        result["scaling"] = bench_scaling(args)
    if "memory" in todo:
        print("memory (default run, PCO + Ad 50):")
        result["memory"] = bench_memory(args)
    result["machine"]["load_average_end"] = os.getloadavg()[0]
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
