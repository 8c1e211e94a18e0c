"""Bad input never crashes: each malformed capture, through the real ``mocap-track``, gives one line naming
the file and the problem on stderr, exit code 2, no traceback, and no run folder.

Plus property-based fuzzing of the readers (PNG frames, scene.toml) that only ever raise CaptureError;
calibration.toml and TRC fuzzing live in test_capture.py and test_trc.py.
"""

import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from mocap_torch.capture import load_capture, read_scene, write_calibration
from mocap_torch.capture.png import _check_png, _read_image
from mocap_torch.errors import CaptureError
from test_capture import H, V, W, make_calibs, write_tiny, write_video, _codec

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _video_base(root: Path) -> None:
    (root / "videos").mkdir(parents=True)
    write_calibration(root / "calibration.toml", make_calibs())
    rng = np.random.default_rng(0)
    codec = _codec("libx264rgb")
    for v in range(V):
        write_video(root / "videos" / f"cam{v + 1}.mp4", rng.integers(0, 256, (3, H, W, 3), dtype=np.uint8), codec)


# case -> (base "images" | "videos", how to break it, the file the message names, what it says)
CASES = {
    "truncated png": ("images", lambda r: _truncate(r / "images/cam1/000001.png"), "images/cam1/000001.png", "truncated PNG"),
    "garbage png": (
        "images",
        lambda r: (r / "images/cam2/000002.png").write_bytes(os.urandom(300)),
        "images/cam2/000002.png",
        "not a PNG file",
    ),
    "truncated mp4": ("videos", lambda r: _truncate(r / "videos/cam2.mp4"), "videos/cam2.mp4", "cannot read the video"),
    "video far off its calibration": (  # a few pixels are padding (issue #15); twice the size is not
        "videos",
        lambda r: write_video(r / "videos/cam2.mp4", np.zeros((3, 2 * H, 2 * W, 3), np.uint8), _codec("libx264rgb")),
        "videos/cam2.mp4",
        "video is 64x48 but calibration.toml says 32x24, more than padding could explain",
    ),
    "image far off its calibration": (
        "images",
        lambda r: Image.fromarray(np.zeros((H, W - 4, 3), np.uint8)).save(r / "images/cam1/000000.png"),
        "images/cam1/000000.png",
        "image of camera 'cam1' is 28x24 but calibration.toml says 32x24, more than padding could explain",
    ),
    "garbage mp4": (
        "videos",
        lambda r: (r / "videos/cam1.mp4").write_bytes(os.urandom(2000)),
        "videos/cam1.mp4",
        "cannot read the video",
    ),
    "calibration not toml": (
        "images",
        lambda r: (r / "calibration.toml").write_text("[cam1\nname = cam1\n"),
        "calibration.toml",
        "not valid TOML",
    ),
    "calibration lacks a key": (
        "images",
        lambda r: _edit(r / "calibration.toml", "rotation = ", "rotashun = "),
        "calibration.toml",
        "camera [cam1]: missing key 'rotation'",
    ),
    "calibration nan": (
        "images",
        lambda r: _edit(r / "calibration.toml", "translation = [0.1, ", "translation = [nan, "),
        "calibration.toml",
        "camera [cam1] key 'translation'[0] is not finite (nan)",
    ),
    "calibration inf": (
        "images",
        lambda r: _edit(r / "calibration.toml", "distortions = [-0.1, ", "distortions = [-inf, "),
        "calibration.toml",
        "camera [cam2] key 'distortions'[0] is not finite (-inf)",
    ),
    "calibration nan in another key": (
        "images",
        lambda r: _edit(r / "calibration.toml", "fisheye = false", "fisheye = false\nerror = nan"),
        "calibration.toml",
        "camera [cam1] key 'error' is not finite (nan)",
    ),
    "scene nan": (
        "images",
        lambda r: (r / "scene.toml").write_text("fps = 30.0\n[[obstacles]]\ncenter = [1.0, nan, 0.5]\nsize = [1.0, 1.0, 1.0]\n"),
        "scene.toml",
        "obstacle 1 key 'center'[1] is not finite (nan)",
    ),
    "scene inf": (
        "images",
        lambda r: (r / "scene.toml").write_text("fps = 30.0\n[subject]\nheight = inf\n"),
        "scene.toml",
        "[subject] height is not finite (inf)",
    ),
    "scene nan in another key": (
        "images",
        lambda r: (r / "scene.toml").write_text("fps = 30.0\n[lighting]\nflicker = [0.1, nan]\n"),
        "scene.toml",
        "key 'lighting.flicker[1]' is not finite (nan)",
    ),
    "trc inf": (
        "images",
        lambda r: (r / "ground_truth.trc").write_text(
            re.sub(r"\n3\t0.066667\t[^\t]+\t", "\n3\t0.066667\tinf\t", (r / "ground_truth.trc").read_text())
        ),
        "ground_truth.trc",
        "line 9: coordinate 1 of marker 'Pelvis' is infinite",
    ),
    "trc nan rate": (
        "images",
        lambda r: _edit(r / "ground_truth.trc", "30.00\t30.00\t3", "nan\tnan\t3"),
        "ground_truth.trc",
        "line 3: header DataRate is not a valid number: 'nan'",
    ),
    "fps zero": ("images", lambda r: (r / "scene.toml").write_text("fps = 0\n"), "scene.toml", "fps must be positive, got 0.0"),
    "fps negative": ("images", lambda r: (r / "scene.toml").write_text("fps = -30.0\n"), "scene.toml", "fps must be positive, got -30.0"),
    "occlusion past the end": (
        "images",
        lambda r: (r / "scene.toml").write_text("fps = 30.0\n[[occlusions]]\nstart = 1\nend = 9\n"),
        "scene.toml",
        "occlusion 1: end=9 is past the capture's 3 frames",
    ),
    "occlusion negative": (
        "images",
        lambda r: (r / "scene.toml").write_text("fps = 30.0\n[[occlusions]]\nstart = -2\nend = 2\n"),
        "scene.toml",
        "occlusion 1: needs 0 <= start < end, got start=-2, end=2",
    ),
    "empty images folder": (
        "images",
        lambda r: [shutil.rmtree(d) for d in (r / "images").iterdir()],
        "images",
        "empty images/ folder",
    ),
    "trc broken header": (
        "images",
        lambda r: _edit(r / "ground_truth.trc", "Frame#\tTime\t", "Frame#\tTome\t"),
        "ground_truth.trc",
        "line 4: expected the 'Frame#  Time  <marker names>' row",
    ),
}


def _cli(capture: Path, out: Path) -> subprocess.CompletedProcess:
    """``mocap-track`` itself, as a user runs it."""
    return subprocess.run(
        ["mocap-track", f"capture.path={capture}", f"hydra.run.dir={out}", "output.progress=false"],
        capture_output=True, text=True, timeout=180, env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )  # fmt: skip


# Many short runs: this file run as a script runs mocap-track's command (mocap_torch.track:main, which the console
# entry mocap_torch._warm:track_main calls once it has started the decoding process)
# once per job, each in its own forked process, so that Python, torch and Hydra start once.
def _fork_cli(args: list, stdout: str, stderr: str) -> int:
    import traceback

    from mocap_torch.track import main

    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: a fresh run with its own Hydra job, stdout, stderr and exit code
        code = 1
        try:
            os.dup2(os.open(stdout, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 1)
            os.dup2(os.open(stderr, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 2)
            sys.argv = ["mocap-track", *args]
            main()
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()  # what the interpreter prints for an uncaught exception
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


@pytest.fixture(scope="module")
def cli_results(tmp_path_factory):
    """Every case through mocap-track's entry point, each run in its own process."""
    import json

    root = tmp_path_factory.mktemp("bad")
    jobs = {}
    for name, (base, breaks, _, _) in CASES.items():
        cap = root / name.replace(" ", "_") / "cap"
        if base == "images":
            write_tiny(cap)
        else:
            _video_base(cap)
        load_capture(cap).close()  # the base is valid: the break is what the CLI reports
        breaks(cap)
        jobs[name] = (cap, cap.parent / "run")
    spec = [
        {"args": [f"capture.path={cap}", f"hydra.run.dir={out}", "output.progress=false"],
         "stdout": str(cap.parent / "stdout.txt"), "stderr": str(cap.parent / "stderr.txt")}
        for cap, out in jobs.values()
    ]  # fmt: skip
    (root / "jobs.json").write_text(json.dumps(spec))
    subprocess.run(
        [sys.executable, __file__, str(root / "jobs.json"), str(root / "codes.json")],
        check=True, timeout=600, env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )  # fmt: skip
    codes = json.loads((root / "codes.json").read_text())
    return {
        name: ((cap, out), subprocess.CompletedProcess([], code, Path(j["stdout"]).read_text(), Path(j["stderr"]).read_text()))
        for (name, (cap, out)), code, j in zip(jobs.items(), codes, spec)
    }


@pytest.mark.parametrize("case", list(CASES))
def test_bad_capture_one_line_exit_2(cli_results, case):
    (cap, out), r = cli_results[case]
    _, _, names, says = CASES[case]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"mocap-track: {cap / names}: "), lines[0]
    assert says in lines[0], lines[0]
    assert not out.exists(), sorted(p.name for p in out.iterdir())  # no run folder left behind


def test_bad_capture_keeps_a_folder_with_other_files(tmp_path):
    """A run folder that held something before is left as it was (only Hydra's own files would be removed)."""
    cap = tmp_path / "cap"
    write_tiny(cap)
    (cap / "scene.toml").write_text("fps = 0\n")
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    r = _cli(cap, out)
    assert r.returncode == 2 and "scene.toml: fps must be positive" in r.stderr
    assert (out / "notes.txt").read_text() == "mine"
    assert not (out / "trajectory.trc").exists() and not (out / "run.json").exists()


# ----------------------------------------------------------------------------- fuzzing the readers
def _png_bytes(w=W, h=H, mode="RGB", seed=0) -> bytes:
    import io

    rng = np.random.default_rng(seed)
    shape = (h, w, 3) if mode == "RGB" else (h, w)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, shape, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


PNGS = [_png_bytes(), _png_bytes(mode="L", seed=1)]


def _png_reads_or_capture_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "000000.png"
        p.write_bytes(data)
        for check in (lambda: _check_png(p, (W, H), "image"), lambda: _read_image(p, (W, H), "image")):
            try:
                arr = check()
            except CaptureError as e:
                assert str(e).startswith(str(p)) and "\n" not in str(e)
            else:
                assert arr is None or arr.shape[:2] == (H, W)


@FUZZ
@given(st.sampled_from(PNGS), st.lists(st.tuples(st.floats(0, 1), st.integers(0, 2), st.binary(min_size=1, max_size=8)), min_size=1, max_size=4))
def test_fuzz_png_mutated(base, edits):
    data = bytearray(base)
    for pos, op, chunk in edits:
        i = int(pos * len(data))
        if op == 0:
            data[i:i] = chunk
        elif op == 1:
            del data[i : i + len(chunk)]
        else:
            data[i : i + len(chunk)] = chunk
    _png_reads_or_capture_error(bytes(data))


@FUZZ
@given(st.binary(max_size=200))
def test_fuzz_png_random_bytes(data):
    _png_reads_or_capture_error(data)


@FUZZ
@given(st.integers(0, 2), st.sampled_from([0.25, 0.5, 0.9, 1.0]), st.binary(min_size=1, max_size=6))
def test_fuzz_frames_of_a_capture(tmp_path_factory, cam_frame, cut, junk):
    """A damaged frame file inside a capture: load_capture raises CaptureError, or the frame streams
    with that camera marked absent; never another exception."""
    root = tmp_path_factory.mktemp("fz") / "cap"
    write_tiny(root)
    p = root / "images" / "cam1" / f"{cam_frame:06d}.png"
    data = p.read_bytes()
    k = int(cut * len(data))
    p.write_bytes(data[:k] + junk + data[k + len(junk) :])
    try:
        cap = load_capture(root)
    except CaptureError as e:
        assert "\n" not in str(e)
        return
    with cap:
        for b in cap.frames():
            assert b.images.shape == (V, 3, H, W) and b.present.shape == (V,)
            assert all(why in ("unreadable", "blank") for _, why in b.dropped)


SCENE_TOKENS = ["", "[", "]", ",", "=", "0", "-1", "nan", "inf", "1e400", '"', "\n", "[[occlusions]]", "start", "end", "fps", "true"]
VALID_SCENE = (
    "fps = 30.0\n[subject]\nheight = 1.7\n\n[[obstacles]]\ncenter = [1.0, 0.5, 0.9]\nsize = [0.6, 1.2, 1.8]\nyaw = 0.3\n\n"
    "[[occlusions]]\nstart = 2\nend = 5\n"
)


@FUZZ
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 2), st.sampled_from(SCENE_TOKENS)), min_size=1, max_size=5))
def test_fuzz_scene(edits):
    data = VALID_SCENE
    for pos, op, tok in edits:
        i = int(pos * len(data))
        if op == 0:
            data = data[:i] + tok + data[i:]
        elif op == 1:
            data = data[:i] + data[i + 1 + len(tok) :]
        else:
            data = data[:i] + tok + data[i + len(tok) :]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "scene.toml"
        p.write_text(data)
        try:
            s = read_scene(p, n_frames=10)
        except CaptureError as e:
            assert str(e).startswith(str(p)) and "\n" not in str(e)
        else:
            assert math.isfinite(s.fps) and s.fps > 0
            assert all(0 <= o.start < o.end <= 10 for o in s.occlusions)
            assert all(math.isfinite(x) for o in s.obstacles for x in (*o.center, *o.size, o.yaw))


if __name__ == "__main__":
    import json

    jobs = json.loads(Path(sys.argv[1]).read_text())
    Path(sys.argv[2]).write_text(json.dumps([_fork_cli(j["args"], j["stdout"], j["stderr"]) for j in jobs]))
