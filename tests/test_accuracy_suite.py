"""The accuracy suite's own logic (scripts/accuracy_suite.py): the scene table, paper8's eligibility, the aggregation.

Nothing is generated or tracked here: small synthetic poses and metrics dicts only.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def suite():
    spec = importlib.util.spec_from_file_location("accuracy_suite", ROOT / "scripts" / "accuracy_suite.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["accuracy_suite"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("accuracy_suite", None)


# --------------------------------------------------------------------------- the scene table


def test_scene_table_is_what_the_issue_asks(suite):
    S = suite.SCENES
    assert suite.check_scene_table(S) == []
    held = [s for s in S if s.generator != "default"]
    foreign = [s for s in held if s.generator == "foreign"]
    synth = [s for s in held if s.generator == "synth"]
    assert len(foreign) >= 6 and len(synth) >= 6 and len(held) >= 12
    assert sum(s.generator == "default" for s in S) == 1
    girths = [s.girth for s in held]
    assert min(girths) <= 0.85 and max(girths) >= 1.25
    heights = [s.height for s in synth]
    assert min(heights) <= 1.55 and max(heights) >= 1.9
    factors = [v for s in synth for v in s.proportions.values()]
    assert min(factors) <= 0.92 and max(factors) >= 1.08
    assert sum(bool(s.proportions) for s in synth) == len(synth)  # every synth subject has its own proportions
    furnished = sum(s.obstacles == "home" for s in held)
    assert 0.3 * len(held) <= furnished <= 0.7 * len(held)
    assert any(s.hide_start for s in held)
    motions = {Path(s.motion).stem for s in held}
    assert {"131_01", "angry_13_000", "depressed_13_000", "old_13_000", "sexy_01_000"} <= motions
    starts_131 = {s.start for s in held if s.motion.endswith("131_01.bvh")}
    assert len(starts_131) >= 3
    assert len({s.seed for s in held}) == len(held)
    for s in held:  # the clips shipped with the repository are there
        if "{repo}" in s.motion:
            assert s.motion_path(ROOT.parent / "shared").is_file(), s.motion


def test_scene_table_check_catches_what_is_wrong(suite):
    S = list(suite.SCENES)
    few = [s for s in S if s.generator != "foreign"] + [s for s in S if s.generator == "foreign"][:5]
    assert any("foreign scenes" in p for p in suite.check_scene_table(few))
    synth = next(s for s in S if s.generator == "synth")
    bad = [replace(synth, name="X1", girth=1.5, height=2.1, proportions={"thigh": 1.3, "elbow": 1.0})] + S
    probs = " ".join(suite.check_scene_table(bad))
    for what in ("girth 1.5", "height 2.1", "thigh factor 1.3", "unknown proportion 'elbow'"):
        assert what in probs
    foreign = next(s for s in S if s.generator == "foreign")
    assert any("own skeleton" in p for p in suite.check_scene_table([replace(foreign, name="X2", height=1.7)] + S))


def test_scene_frames_capped_by_the_motion(suite, tmp_path):
    bvh = tmp_path / "m.bvh"
    bvh.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 121\nFrame Time: 0.00833333333333\n" + "0 0 0\n" * 121)
    spec = suite.SceneSpec("T", "synth", str(bvh), height=1.7)
    assert suite.scene_frames(spec, tmp_path, 150) == 31  # 1 s at 30 fps
    assert suite.scene_frames(replace(spec, start=0.5), tmp_path, 150) == 16
    assert suite.scene_frames(replace(spec, generator="foreign"), tmp_path, 150) == 31  # every 4th of 121
    assert suite.scene_frames(spec, tmp_path, 10) == 10
    assert suite.scene_frames(suite.SceneSpec("D", "default"), tmp_path, 150) == 150


# --------------------------------------------------------------------------- paper8 eligibility

NAMES = ["Pelvis", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "Neck"]


def _pose(F=20, l_ankle_dy=0.0, l_knee_dy=0.0, knee_bend_deg=0.0, heading_deg=0.0):
    """Standing straight, facing +x rotated by heading; the left ankle/knee moved sideways (towards the left) if asked."""
    h = math.radians(heading_deg)
    fwd, left = np.array([math.cos(h), math.sin(h), 0.0]), np.array([-math.sin(h), math.cos(h), 0.0])
    P = np.array([2.0, 3.0, 0.9])
    J = {"Pelvis": P, "LHip": P + 0.09 * left, "RHip": P - 0.09 * left, "Neck": P + np.array([0, 0, 0.5])}
    for s, sg in (("L", 1), ("R", -1)):
        hip = J[s + "Hip"]
        J[s + "Knee"] = hip - np.array([0, 0, 0.43])
        b = math.radians(knee_bend_deg)
        J[s + "Ankle"] = J[s + "Knee"] + 0.43 * (-math.sin(b) * fwd - math.cos(b) * np.array([0, 0, 1.0]))
    J["LAnkle"] = J["LAnkle"] + l_ankle_dy * left
    J["LKnee"] = J["LKnee"] + l_knee_dy * left
    return np.tile(np.stack([J[n] for n in NAMES])[None], (F, 1, 1))


def test_paper8_floor_zero_for_what_paper8_can_do(suite):
    for heading in (0.0, 37.0, -120.0):
        fl = suite.paper8_floor(NAMES, _pose(heading_deg=heading, knee_bend_deg=60.0))
        assert max(float(v.max()) for v in fl.values()) < 1e-6
    e = suite.paper8_eligibility(NAMES, _pose(knee_bend_deg=30.0))
    assert e["eligible"] and e["knee_floor_cm"] < 1e-3 and e["ankle_floor_cm"] < 1e-3


def test_paper8_floor_sees_a_foot_out_of_the_plane(suite):
    fl = suite.paper8_floor(NAMES, _pose(l_ankle_dy=0.25))
    assert 0.15 < float(fl["LAnkle"].mean()) <= 0.25 + 1e-9  # the best heading takes a little of it
    e = suite.paper8_eligibility(NAMES, _pose(l_ankle_dy=0.25))
    assert not e["eligible"] and e["ankle_floor_cm"] > e["ankle_limit_cm"]
    assert e["frames_over_10cm"] == 1.0
    # a small offset, as in a normal walk's narrow steps, stays judged
    assert suite.paper8_eligibility(NAMES, _pose(l_ankle_dy=-0.04))["eligible"]


def test_paper8_floor_sees_flexion_beyond_the_urdf(suite):
    # knee bent backwards by 30 degrees (hyperextension): paper8's knee stops at 0
    fl = suite.paper8_floor(NAMES, _pose(knee_bend_deg=-30.0))
    chord = 2 * 0.43 * math.sin(math.radians(30.0) / 2)
    assert float(fl["LAnkle"].mean()) == pytest.approx(chord, rel=1e-3)
    assert float(fl["LKnee"].mean()) < 1e-6


def test_paper8_limits_come_from_the_bars(suite):
    assert suite.PAPER8_FLOOR_SHARE * suite.BARS["paper8"]["LKnee"] == pytest.approx(4.5)
    assert suite.PAPER8_FLOOR_SHARE * suite.BARS["paper8"]["LAnkle"] == pytest.approx(5.55)


# --------------------------------------------------------------------------- metrics and aggregation


def _metrics(p, k, a, rec, pmax=None, fps=10.0):
    jc = {"Pelvis": {"mean": p, "max": pmax or 2 * p}, "LKnee": {"mean": k, "max": 2 * k}, "LAnkle": {"mean": a, "max": 3 * a}}
    return {"joints_cm": jc, "pixels": {}, "recovery_s": rec, "fps": fps, "fps_steady": fps + 1, "frames": 30}


def test_run_summary_and_overall(suite):
    rows = {
        "A": suite.run_summary(_metrics(5.0, 6.0, 8.0, [0.2]), 55.0),
        "B": suite.run_summary(_metrics(7.0, 10.0, 12.0, [0.4, 0.1], pmax=30.0), 80.0),
        "C": suite.run_summary(_metrics(3.0, 4.0, 6.0, []), None),
    }
    assert rows["C"]["recovery_s"] == [] and rows["A"]["mpjpe_mm"] == 55.0
    ov = suite.overall(rows)
    assert ov["scenes"] == 3
    assert ov["Pelvis"]["mean"] == pytest.approx(5.0) and ov["Pelvis"]["max"] == pytest.approx(30.0)
    assert ov["LAnkle"]["mean"] == pytest.approx(26.0 / 3) and ov["LAnkle"]["max"] == pytest.approx(36.0)
    assert ov["recovery_s"] == pytest.approx(0.4)
    assert ov["mpjpe_mm"] == pytest.approx(67.5)  # scenes without a value are left out
    assert ov["worst_scene"] == "B" and ov["worst_by"] == "LAnkle mean"
    rows["D"] = suite.run_summary(_metrics(1.0, 1.0, 1.0, [None, 0.1]), 10.0)
    assert suite.overall(rows)["recovery_s"] is None  # never recovered dominates
    assert suite.worst_recovery([[], []]) == "-"


def test_bars(suite):
    ok = suite.run_summary(_metrics(7.9, 9.0, 11.0, [0.5]))
    assert suite.passes(ok, "paper8")["pass"]
    slow = suite.run_summary(_metrics(7.9, 9.0, 11.0, [0.6]))
    res = suite.passes(slow, "paper8")
    assert not res["pass"] and not res["recovery_s"] and res["Pelvis"]
    never = suite.run_summary(_metrics(1.0, 1.0, 1.0, [None]))
    assert not suite.passes(never, "paper8")["pass"]
    assert suite.passes(suite.run_summary(_metrics(1.0, 1.0, 1.0, [])), "paper8")["pass"]  # no occlusion: nothing to recover from
    full = suite.passes(suite.run_summary(_metrics(3.9, 4.6, 5.0, [9.0])), "full")
    assert full["Pelvis"] and not full["LKnee"] and full["LAnkle"] and "recovery_s" not in full and not full["pass"]


def test_mpjpe_from_errors_csv(suite, tmp_path):
    p = tmp_path / "errors.csv"
    p.write_text("frame,Pelvis_cm,LKnee_cm,Pelvis_px,LKnee_px\n0,1.000,3.000,9.0,9.0\n1,2.000,nan,9.0,9.0\n")
    assert suite.mpjpe_mm(p) == pytest.approx(20.0)  # mean of 1, 3, 2 cm over the known (frame, joint) pairs
    assert suite.mpjpe_mm(tmp_path / "missing.csv") is None


def test_result_report_and_json(suite):
    scenes = [
        {"name": "F1", "generator": "foreign", "what": "walk", "frames": 30, "paper8": {"knee_floor_cm": 1.0, "ankle_floor_cm": 2.0, "eligible": True}},
        {"name": "S1", "generator": "synth", "what": "hop", "frames": 30, "paper8": {"knee_floor_cm": 5.0, "ankle_floor_cm": 9.0, "eligible": False}},
        {"name": "D0", "generator": "default", "what": "default", "frames": 30, "paper8": {"knee_floor_cm": 1.0, "ankle_floor_cm": 2.0, "eligible": True}},
    ]
    runs = {
        "paper8": {"F1": suite.run_summary(_metrics(5.0, 6.0, 8.0, [0.2])), "D0": suite.run_summary(_metrics(4.0, 5.0, 7.0, [0.3]))},
        "full": {"F1": suite.run_summary(_metrics(5.0, 6.0, 8.0, [0.2])), "S1": suite.run_summary(_metrics(6.0, 7.0, 9.0, []))},
    }
    res = suite.build_result("t", 30, ["diffusion=static"], scenes, runs, ["paper8", "full"], {"generation_s": 1.0, "tracking_s": 2.0})
    p8, full = res["bodies"]["paper8"], res["bodies"]["full"]
    assert list(p8["held_out"]) == ["F1"] and p8["excluded"] == ["S1"] and p8["default_name"] == "D0"
    assert p8["all_scenes_pass"] and p8["overall"]["scenes"] == 1
    assert set(full["held_out"]) == {"F1", "S1"} and full["default"] is None and not full["all_scenes_pass"]
    json.dumps(res, default=float)
    text = suite.report_text(res)
    md = suite.report_text(res, markdown=True)
    assert "OVERALL (1 held-out)" in text and "D0 (apart)" in text and "not judged" in text and "worst held-out scene" in text
    assert md.startswith("# Accuracy suite") and "| scene |" in md


def test_command_line(suite):
    a = suite.parse(["--body", "paper8", "--frames", "60", "--label", "x", "--", "diffusion=static", "seed=3"])
    assert a.body == "paper8" and a.frames == 60 and a.label == "x" and a.overrides == ["diffusion=static", "seed=3"]
    assert suite.parse([]).overrides == [] and suite.parse([]).jobs == 2
    assert suite.main(["--list"]) == 0
    assert suite.main(["--body", "paper9", "--list"]) == 2


def test_true_shape_file_holds_the_truths_lengths(suite, tmp_path):
    """``--true-shape``: the body file's factors give the model the subject's true lengths at scene.toml's height."""
    from mocap_torch.body import load_body, read_shape

    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / "scene.toml").write_text("fps = 30.0\n\n[subject]\nheight = 1.6\n")
    true = {"thigh": 0.44, "shin": 0.41, "pelvis_to_neck": 0.40, "hip_width": 0.16, "upper_arm": 0.27}
    d = {"name": "X1", "path": str(scene), "true_segments_m": true}
    path = suite.true_shape_file(d, "full", tmp_path / "out")
    body = load_body("full", height=1.6)
    body.set_shape(read_shape(path, body))
    got = body.segment_lengths()
    for k, v in true.items():
        assert got["trunk" if k == "pelvis_to_neck" else k] == pytest.approx(v, rel=1e-4), k
    assert body.shape["girth"] == 1.0 and body.shape["forearm"] == 1.0  # not given: the table's
    assert suite.parse(["--true-shape"]).true_shape and not suite.parse([]).true_shape


def test_the_shape_table_reports_the_girth_against_a_known_truth(suite, tmp_path):
    """The girth factor of body_shape.json (measured: ``girth_area``) beside the table's and, where the subject is
    the model's own body, the scene's; the overall row counts only the scenes with a truth."""
    p = tmp_path / "body_shape.json"
    rec = {"shape": {"thigh": 1.1, "shin": 1.1, "girth": 1.22}, "lengths_m": {"thigh": 0.44, "shin": 0.44}, "seconds": 3.0,
           "girth_area": {"given": 1.05, "measured": 1.22, "area_ratio": 0.86}}  # fmt: skip
    p.write_text(json.dumps(rec))
    truth = {"thigh": 0.45, "shin": 0.43}
    known, foreign = suite.shape_summary(p, truth, 1.2), suite.shape_summary(p, truth, None)
    assert known["girth"] == {"fitted": 1.22, "table": 1.05, "true": 1.2} and foreign["girth"]["true"] is None
    ov = suite.shape_overall({"S2": {"body_shape": known}, "F1": {"body_shape": foreign}})
    assert ov["girth"]["scenes"] == 1 and ov["girth"]["fitted_abs"] == pytest.approx(0.02) and ov["girth"]["table_abs"] == pytest.approx(0.15)
    text = "\n".join(suite._shape_lines({"held_out": {"S2": {"body_shape": known}, "F1": {"body_shape": foreign}}}, markdown=True))
    assert "girth fitted / table / true" in text and "1.22 / 1.05 / 1.20" in text and "1.22 / 1.05 / -" in text and "(1 scenes)" in text
    rec.pop("girth_area")
    p.write_text(json.dumps(rec))
    assert suite.shape_summary(p, truth, None)["girth"]["table"] == 1.0  # nothing measured, nothing scaled: the table's


def test_suite_compare_counts_scenes_per_draw_and_over_draws(tmp_path):
    """scripts/suite_compare.py: per draw the means and on how many scenes the MPJPE got
    lower or higher; over the draws the mean of the draws' means and the summed counts."""
    spec = importlib.util.spec_from_file_location("suite_compare", ROOT / "scripts" / "suite_compare.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def label(name, mpjpe, ankle):
        held = {f"S{i}": {"Pelvis": {"mean": 5.0}, "LKnee": {"mean": 6.0}, "LAnkle": {"mean": a}, "mpjpe_mm": m} for i, (m, a) in enumerate(zip(mpjpe, ankle))}
        (tmp_path / name).mkdir()
        (tmp_path / name / "suite.json").write_text(json.dumps({"bodies": {"full": {"held_out": held}, "paper8": {"held_out": {}}}}))
        return tmp_path / name

    pairs = [
        (label("a0", [100, 200, 300], [10, 20, 30]), label("b0", [90, 210, 100], [9, 22, 12])),  # one scene much better, one worse
        (label("a1", [100, 100, 100], [10, 10, 10]), label("b1", [100, 120, 130], [10, 12, 13])),  # same on one, worse on two
    ]
    r = mod.compare(pairs)
    assert set(r) == {"full"}  # paper8: no scene in both
    d0, d1 = r["full"]["draws"]
    assert (d0["lower"], d0["higher"], d0["median_mm"]) == (2, 1, -10.0)
    assert d0["mean_base"]["mpjpe_mm"] == pytest.approx(200.0) and d0["mean_other"]["LAnkle"] == pytest.approx(43 / 3)
    assert (d1["lower"], d1["higher"], d1["median_mm"]) == (0, 2, 20.0)
    o = r["full"]["overall"]
    assert (o["lower"], o["higher"], o["scenes"]) == (2, 3, 6)
    assert o["mean_other"]["mpjpe_mm"] == pytest.approx((400 / 3 + 350 / 3) / 2)
    assert mod.main([str(p) for p in pairs[0]]) == 0
    with pytest.raises(SystemExit):
        mod.main([str(pairs[0][0])])  # not a pair
