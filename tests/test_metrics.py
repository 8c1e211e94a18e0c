"""metrics.recovery_times on hand-made Pelvis error series with known answers.

The contract (the docstrings of ``mocap_torch.metrics``): for each occlusion interval
``[start, end)``, the seconds from ``end`` until the error stays under ``threshold`` for
``hold`` consecutive frames; ``None`` if that never happens.
"""

import numpy as np
import pytest

from mocap_torch.capture import Occlusion
from mocap_torch.metrics import recovery_times

HIGH, LOW = 30.0, 2.0  # cm: lost, tracked (threshold 10)


def series(n, low_runs=()):
    """``n`` frames of error HIGH, LOW on each ``[a, b)`` of ``low_runs``."""
    e = np.full(n, HIGH)
    for a, b in low_runs:
        e[a:b] = LOW
    return e


def test_one_interval():
    e = series(40, [(0, 10), (23, 40)])  # lost from 10, tracked again from frame 23
    assert recovery_times(e, [(10, 20)], fps=10.0) == [pytest.approx(0.3)]  # (23 - 20) / 10


def test_several_intervals_each_from_its_own_end():
    e = series(60, [(0, 5), (12, 30), (45, 60)])
    got = recovery_times(e, [(5, 10), (30, 40)], fps=10.0)
    assert got == [pytest.approx(0.2), pytest.approx(0.5)]  # 12 - 10, 45 - 40


def test_occlusion_objects_and_tuples_alike():
    e = series(40, [(23, 40)])
    assert recovery_times(e, [Occlusion(10, 20)], fps=10.0) == recovery_times(e, [(10, 20)], fps=10.0)


def test_never_recovering_is_none():
    e = series(50, [(0, 10)])
    assert recovery_times(e, [(10, 20)], fps=30.0) == [None]


def test_no_occlusion_no_recovery_times():
    assert recovery_times(series(20, [(0, 20)]), [], fps=30.0) == []


def test_a_dip_shorter_than_hold_does_not_count():
    # under the threshold for 4 frames (21-24), lost again, then for good from 30
    e = series(50, [(21, 25), (30, 50)])
    assert recovery_times(e, [(10, 20)], fps=10.0, hold=5) == [pytest.approx(1.0)]  # 30 - 20
    assert recovery_times(e, [(10, 20)], fps=10.0, hold=4) == [pytest.approx(0.1)]  # the dip is long enough now
    assert recovery_times(e, [(10, 20)], fps=10.0, hold=1) == [pytest.approx(0.1)]


def test_under_means_strictly_under_and_unknown_is_not_under():
    e = series(40, [(25, 40)])
    e[20:25] = 10.0  # at the threshold: not under it
    assert recovery_times(e, [(10, 20)], fps=10.0) == [pytest.approx(0.5)]
    e[20:25] = LOW
    e[22] = np.nan  # an unknown error breaks the run
    assert recovery_times(e, [(10, 20)], fps=10.0) == [pytest.approx(0.3)]  # from 23


def test_recovery_exactly_at_the_interval_end_is_zero():
    e = series(40, [(20, 40)])  # the first frame after [10, 20) is already tracked
    assert recovery_times(e, [(10, 20)], fps=30.0) == [0.0]
    # tracked during the occlusion too: still counted from its end, not before
    assert recovery_times(series(40, [(0, 40)]), [(10, 20)], fps=30.0) == [0.0]


def test_an_interval_at_the_end_of_the_series():
    e = series(30, [(0, 10)])
    assert recovery_times(e, [(10, 30)], fps=30.0) == [None]  # nothing after it
    e = series(30, [(27, 30)])
    assert recovery_times(e, [(10, 27)], fps=30.0, hold=5) == [None]  # 3 frames left: too few to hold 5
    e = series(30, [(25, 30)])
    assert recovery_times(e, [(10, 25)], fps=30.0, hold=5) == [0.0]  # exactly 5 frames left, all tracked


def test_fps_scales_frames_to_seconds():
    e = series(60, [(26, 60)])  # 6 frames after the end of [10, 20)
    assert recovery_times(e, [(10, 20)], fps=30.0) == [pytest.approx(0.2)]
    assert recovery_times(e, [(10, 20)], fps=60.0) == [pytest.approx(0.1)]
    assert recovery_times(e, [(10, 20)], fps=1.0) == [pytest.approx(6.0)]


def test_threshold_is_a_parameter():
    e = np.full(40, 15.0)
    e[25:] = 8.0
    assert recovery_times(e, [(10, 20)], fps=10.0, threshold=20.0) == [0.0]
    assert recovery_times(e, [(10, 20)], fps=10.0) == [pytest.approx(0.5)]
    assert recovery_times(e, [(10, 20)], fps=10.0, threshold=5.0) == [None]


def test_suite_bias_counts_the_frames_facing_away(tmp_path):
    """scripts/suite_bias.py's ``away``: the share of frames whose hip line is turned more than 90
    degrees from the truth's (a front/back confusion), ``away0`` the first frame's; swapped legs alone
    (the same hips) do not count."""
    import importlib.util
    from pathlib import Path

    from mocap_torch.capture import Trc, write_trc

    spec = importlib.util.spec_from_file_location("suite_bias", Path(__file__).resolve().parents[1] / "scripts" / "suite_bias.py")
    bias = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bias)
    names = ["Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle"]
    rng = np.random.default_rng(0)
    F = 20
    base = np.array([[0, 0, 1.0], [0, 0.1, 1.0], [0, -0.1, 1.0], [0.05, 0.1, 0.5], [0.05, -0.1, 0.5], [0, 0.1, 0.1], [0, -0.1, 0.1]])
    truth = base[None] + rng.normal(0, 0.01, (F, len(names), 3)) + np.linspace(0, 1, F)[:, None, None] * np.array([1.0, 0, 0])
    est = truth.copy()
    turned = np.zeros(F, dtype=bool)
    turned[[0, 3, 4, 5, 11]] = True  # these frames: turned by 180 degrees about the vertical through the pelvis
    p = truth[:, :1, :2]
    est[turned, :, :2] = 2 * p[turned] - truth[turned, :, :2]
    est[7] = truth[7][[0, 1, 2, 4, 3, 6, 5]]  # legs exchanged, hips kept: not facing away
    write_trc(tmp_path / "truth.trc", Trc(names, truth, 30.0))
    (tmp_path / "run").mkdir()
    write_trc(tmp_path / "run" / "trajectory.trc", Trc(names, est, 30.0))
    r = bias.run_bias(tmp_path / "run", tmp_path / "truth.trc")
    assert r["away"] == pytest.approx(5 / F)
    assert r["away0"] is True
    assert r["swap"] >= 1 / F  # frame 7's legs (and the turned frames') nearer the truth exchanged
    # each frame's kind: the turned ones away, frame 7 exchanged, the rest on the truth
    kinds = r["kinds"]
    assert np.flatnonzero(kinds == "away").tolist() == [0, 3, 4, 5, 11] and kinds[7] == "exchanged"
    assert (np.delete(kinds, [0, 3, 4, 5, 7, 11]) == "on").all()
    # the truth walks 1 m in 20 frames at 30 fps: it never stands, so no jitter is measured
    assert r["still_speeds"].size == 0
    # standing, with the estimate's pelvis 15 cm aside on one frame: 0.9 m/s over the 5 frames around it
    still = np.repeat(truth[:1], F, axis=0)
    est = still.copy()
    est[12, :, 0] += 0.15
    write_trc(tmp_path / "truth.trc", Trc(names, still, 30.0))
    write_trc(tmp_path / "run" / "trajectory.trc", Trc(names, est, 30.0))
    v = bias.run_bias(tmp_path / "run", tmp_path / "truth.trc")["still_speeds"]
    assert v.size == F - 5 and int((v > 0.6).sum()) == 2 and float(v.max()) == pytest.approx(0.15 * 30 / 5)


def test_suite_bias_sees_a_pelvis_that_trails_on_the_way_back(tmp_path):
    """scripts/suite_bias.py's ``trail``: on the frames the run took from the way back (``start_frames_taken``)
    an estimate that is the truth one frame later is closest to that frame's truth; after it, where the
    estimate is the truth, closest at its own frame."""
    import importlib.util
    import json
    from pathlib import Path

    from mocap_torch.capture import Trc, write_trc

    spec = importlib.util.spec_from_file_location("suite_bias", Path(__file__).resolve().parents[1] / "scripts" / "suite_bias.py")
    bias = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bias)
    names = ["Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle"]
    F, n = 30, 12
    base = np.array([[0, 0, 1.0], [0, 0.1, 1.0], [0, -0.1, 1.0], [0.05, 0.1, 0.5], [0.05, -0.1, 0.5], [0, 0.1, 0.1], [0, -0.1, 0.1]])
    truth = base[None] + np.linspace(0, 1.2, F)[:, None, None] * np.array([1.0, 0, 0])  # 1.2 m in 30 frames
    est = truth.copy()
    est[:n] = truth[1 : n + 1]  # the way back trails: frame i where the subject is at i + 1
    write_trc(tmp_path / "truth.trc", Trc(names, truth, 30.0))
    (tmp_path / "run").mkdir()
    write_trc(tmp_path / "run" / "trajectory.trc", Trc(names, est, 30.0))
    (tmp_path / "run" / "run.json").write_text(json.dumps({"start_frames_taken": n}))
    t = bias.run_bias(tmp_path / "run", tmp_path / "truth.trc")["trail"]
    later, own, earlier = (float(x.mean()) for x in t["back"])
    assert later < 1e-6 and own == pytest.approx(1.2 / (F - 1)) and earlier == pytest.approx(2.4 / (F - 1))
    later, own, earlier = (float(x.mean()) for x in t["after"])
    assert own < 1e-6 and later == pytest.approx(1.2 / (F - 1)) and earlier == pytest.approx(1.2 / (F - 1))
