"""A hop and a wide step, real motion capture, tracked with the default config (issue #13).

Short captures (1 s) of mocap-synth on the clips in ``tests/data/bvh``, with
their own seeds, heights and proportions (not the accuracy suite's scenes),
tracked end to end by ``mocap-track`` with ``body=full`` (paper8 has no hip
abduction, which both motions need). The bounds are the errors stated in the
README for such motions, with room for the chaos of one short run; a tracker
that loses a leg (the failure the issue names: the free leg of a hop tracked
straight, a straddle tracked closed) is 25-50 cm off and fails them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

CLIPS = Path(__file__).parent / "data" / "bvh"
CMU_UNITS = 0.056444  # metres per unit of the CMU BVH files
FRAMES = 30

# (clip, generation overrides, bounds on the mean 3D error in cm)
CASES = {
    "hop": (
        "cmu_132_24_hop_left_foot",
        {"seed": 31, "motion.height": 1.68, "body.thigh_scale": 0.95, "preset": "open"},
        {"Pelvis": 12.0, "LKnee": 15.0, "LAnkle": 20.0},
    ),
    "wide_step": (
        "cmu_83_63_wide_sidestep",
        {"seed": 32, "motion.height": 1.82, "body.shin_scale": 1.05, "preset": "open"},
        {"Pelvis": 12.0, "LKnee": 15.0, "LAnkle": 20.0},
    ),
}


def _generate(clip: str, overrides: dict, out: Path) -> Path:
    args = [f"out={out}", f"motion.bvh={CLIPS / (clip + '.bvh')}", f"motion.units={CMU_UNITS}", f"frames={FRAMES}"]
    args += [f"{k}={v}" for k, v in overrides.items()]
    r = subprocess.run([sys.executable, "-m", "mocap_torch.synth.cli", *args], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_real_motion_is_tracked_within_the_stated_error(case, tmp_path):
    clip, overrides, bounds = CASES[case]
    scene = _generate(clip, overrides, tmp_path / "scene")
    out = tmp_path / "run"
    r = subprocess.run(
        ["mocap-track", f"capture.path={scene}", "body=full", f"hydra.run.dir={out}", "output.overlay_every=0", "output.plots=false", "output.progress=false"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    print(r.stdout)
    m = json.loads((out / "metrics.json").read_text())
    got = {j: m["joints_cm"][j]["mean"] for j in bounds}
    assert m["frames"] == FRAMES
    for j, bound in bounds.items():
        assert got[j] <= bound, (case, got)
