"""A run killed outright keeps its frames: ``trajectory.trc`` is checkpointed while tracking (issue #15, item 5).

SIGINT, SIGTERM and SIGHUP are caught and the frames done written (test_track.py);
SIGKILL (the out-of-memory killer, a cluster's time limit, a machine that stops)
cannot be, so the run rewrites the trajectory atomically every
``output.checkpoint_s`` seconds and a kill leaves the last one whole.
"""

import os
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from mocap_torch.capture import read_trc
from mocap_torch.synth import cached_scene

FRAMES = 90  # long enough to be killed mid-run once a checkpoint holds 8 frames (the tests' cached 90-frame scene)


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="no SIGKILL")
def test_sigkill_keeps_a_valid_trajectory(tmp_path):
    scene = cached_scene(preset="home", frames=FRAMES, seed=0)
    out = tmp_path / "run"
    p = subprocess.Popen(
        ["mocap-track", f"capture.path={scene}", f"hydra.run.dir={out}", "output.overlay_every=0", "output.plots=false",
         "output.checkpoint_s=0.5", "body.shape=none", "filter.refine=none"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=dict(os.environ, HYDRA_FULL_ERROR="0"),
    )  # fmt: skip
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(c) for c in iter(lambda: p.stderr.read1(4096), b"")], daemon=True)
    reader.start()
    deadline = time.monotonic() + 240
    done = written = 0
    while time.monotonic() < deadline and p.poll() is None:
        counts = [int(n) for n in re.findall(rb"(\d+)/%d \[" % FRAMES, bytes(err))]
        done = max(counts, default=0)
        # the checkpoint on disk, whole (written atomically); a fixed wait after the 8th frame raced the run's pace on a loaded machine
        trc = out / "trajectory.trc"
        written = read_trc(trc).n_frames if done >= 8 and trc.is_file() else 0
        if written >= 8:
            break
        time.sleep(0.05)
    assert p.poll() is None and written >= 8, ("the run ended before it could be killed", done, written, bytes(err)[-2000:])
    p.send_signal(signal.SIGKILL)  # at any moment: perhaps while the next checkpoint is being written
    assert p.wait(timeout=60) == -signal.SIGKILL
    reader.join(timeout=10)
    assert not (out / "run.json").exists()  # it never got to the end
    trc = read_trc(out / "trajectory.trc")  # whole: every checkpoint is written atomically
    assert 8 <= trc.n_frames < FRAMES and np.isfinite(trc.xyz).all(), trc.n_frames
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, trc.n_frames + 1))
    assert trc.names[0] == "Pelvis" and trc.rate == pytest.approx(30.0)
