#!/usr/bin/env python
"""Search or scores? The fused score of the truth's pose against the tracker's estimate, per frame (issue #13).

    python scripts/truth_scores.py RUN_DIR [--every 5]

``RUN_DIR`` is a ``mocap-track`` run folder with ground truth (an accuracy-suite
run: ``outputs/suite/<label>/<scene>-<body>``). For every ``--every``-th frame
it fits the run's body (its fitted shape, ``body_shape.json``) to the truth's
joints by inverse kinematics (the *truth pose*, the best the model can do), and
scores both that pose and the run's estimate with the run's likelihood on the
frame's own maps:

- ``ik cm``: the truth pose's mean joint error (the representation floor);
- ``est cm``: the estimate's;
- ``flip``: the estimate's heading error (degrees, from the hip line), and ``turn``: the
  objective of the estimate refined as the tracker refines it less that of the estimate
  turned around and refined (positive: the turned pose explains the frame better), and ``exch``
  the same for the estimate with its legs exchanged (:meth:`~mocap_torch.body.BodyModel.legs_exchanged`);
- ``d score``: the fused log score of the truth pose less the estimate's. Positive: the
  scores prefer the truth and the filter did not find it (a search failure);
  negative: the scores prefer the wrong pose (a failure of the scores or the model).

With ``--true-shape`` the truth pose is fitted and scored with the subject's true
segment lengths (from the ground truth) instead of the run's: whether the right body
would explain the images better than what the tracker found with its own.

The last line sums up the frames where the estimate is more than 10 cm off.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hydra import compose, initialize_config_dir  # noqa: E402

from mocap_torch.body import read_shape  # noqa: E402
from mocap_torch.capture import load_capture, read_trc  # noqa: E402
from mocap_torch.config import register, validate  # noqa: E402
from mocap_torch.paths import config_dir  # noqa: E402
from mocap_torch.refine import refine_poses  # noqa: E402
from mocap_torch.track import plan  # noqa: E402
from mocap_torch.tracker import Tracker  # noqa: E402


def fit_to_joints(body, q0: torch.Tensor, target: torch.Tensor, idx: list[int], steps: int = 300) -> torch.Tensor:
    """Poses ``(F, D)`` whose joints ``idx`` are nearest ``target (F, J, 3)``, from ``q0``, within the joint limits."""
    q = q0.clone().requires_grad_(True)
    opt = torch.optim.Adam([q], lr=0.03)
    for i in range(steps):
        opt.zero_grad()
        loss = ((body.joints(q)[:, idx] - target) ** 2).sum(-1).mean()
        loss.backward()
        opt.step()
        with torch.no_grad():
            q.copy_(body.clamp(q))
        if i == steps // 2:
            for g in opt.param_groups:
                g["lr"] = 0.01
    return q.detach()


def rebuild(run_dir: Path, extra=()):
    """A ``mocap-track`` run folder as it ran: ``(cfg, capture, reduce, make_tracker)``.

    The run's overrides (plus ``extra``) composed again, its capture and decoding
    reduction, and a function that builds a fresh tracker with the run's fitted body
    shape (``body_shape.json``).
    """
    run = json.loads((run_dir / "run.json").read_text())
    overrides = [a for a in run["command"][1:] if "=" in a and not a.startswith(("hydra.", "output."))] + list(extra)
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose(config_name="track", overrides=overrides)
    capture = load_capture(cfg.capture.path)
    settings, reduce = plan(cfg, validate(cfg), capture)  # the run's processing sizes, its frames decoded as it decodes them

    def make_tracker() -> Tracker:
        tracker = Tracker.build(
            settings, capture.cameras(reduce=reduce), capture.fps, height=capture.scene.subject_height,
            background=capture.background(reduce=reduce), obstacles=capture.scene.obstacles, seed=int(cfg.seed),
        )  # fmt: skip
        if (run_dir / "body_shape.json").is_file():
            tracker.body.set_shape(read_shape(run_dir / "body_shape.json", tracker.body))
        return tracker

    return cfg, capture, reduce, make_tracker


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("overrides", nargs="*", help="mocap-track overrides added to the run's")
    ap.add_argument("--true-shape", action="store_true", help="fit and score the truth pose with the true segment lengths")
    args = ap.parse_args(argv)
    cfg, capture, reduce, make_tracker = rebuild(args.run, args.overrides)
    tracker = make_tracker()
    body, lik = tracker.body, tracker.likelihood
    with open(args.run / "states.csv") as f:
        rows = [r for r in csv.DictReader(f) if r.get("trajectory", "raw") == "raw"]
    dof_names = [n for n in rows[0] if n not in ("frame", "time")][: body.D]
    truth = read_trc(Path(cfg.capture.path) / "ground_truth.trc")
    names = [n for n in body.joint_names if n in truth.names]
    idx = [body.joint_names.index(n) for n in names]
    tcol = [list(truth.names).index(n) for n in names]
    frames = [int(r["frame"]) for r in rows][:: args.every]
    by_frame = {int(r["frame"]): r for r in rows}
    est = torch.tensor([[float(by_frame[f][n]) for n in dof_names] for f in frames], dtype=body.dtype)
    tgt = torch.tensor(truth.xyz[frames][:, tcol], dtype=body.dtype)
    err = lambda q, k: 100 * (body.joints(q[k : k + 1])[0, idx] - tgt[k]).norm(dim=-1)  # noqa: E731
    q_ik = fit_to_joints(body, est, tgt, idx)
    est_shape = true_shape = None
    if args.true_shape:  # the truth pose fitted, and later scored, with the true segment lengths
        from mocap_torch.synth.retarget import segment_lengths

        true = segment_lengths(list(truth.names), truth.xyz)
        true["trunk"] = true.get("pelvis_to_neck", true.get("trunk"))
        est_shape, model = dict(body.shape), body.segment_lengths()
        true_shape = {**est_shape, **{k: est_shape[k] * true[k] / model[k] for k in model if k in true and k in est_shape}}
        print("true shape factors:", {k: round(v, 3) for k, v in true_shape.items()})
        body.set_shape(true_shape)
        q_ik = fit_to_joints(body, q_ik, tgt, idx)
    with torch.no_grad():
        floor = [float(err(q_ik, k).mean()) for k in range(len(frames))]
    if est_shape is not None:
        body.set_shape(est_shape)
    print(f"{'frame':>5} {'ik cm':>6} {'est cm':>6} {'est LAnk':>8} {'flip':>5} {'turn':>7} {'exch':>7} {'d score':>8} {'d P':>7} {'d C':>7}")
    li, ri = names.index("LHip"), names.index("RHip")

    def hip_angle(j):
        v = j[li, :2] - j[ri, :2]
        return float(torch.atan2(v[1], v[0]))

    out = []
    for k, f in enumerate(frames):
        batch = next(iter(capture.frames(start=f, stop=f + 1, masks=True, reduce=reduce)))
        maps = tracker.maps(batch.images, batch.masks, batch.present, f)
        q2 = torch.stack([q_ik[k], est[k]])
        with torch.no_grad():
            s = lik.scores(q2, maps, use_orientation=False)
            if true_shape is not None:  # the estimate with the run's body, the truth with the true one
                body.set_shape(true_shape)
                st = lik.scores(q2, maps, use_orientation=False)
                s = {n: torch.stack([st[n][0], s[n][1]]) for n in s}
                body.set_shape(est_shape)
        T = lik.temperatures
        dP = float((s["P"][0] - s["P"][1]).sum() / T["P"]) if "P" in s else float("nan")
        dC = float((s["C"][0] - s["C"][1]).sum() / T["C"]) if "C" in s else float("nan")
        d = sum(float((v[0] - v[1]).sum()) / T[n] for n, v in s.items())  # the fused log weight's difference
        e_est = err(est, k)
        la = names.index("LAnkle")
        je = body.joints(est[k : k + 1])[0, idx]
        flip = abs((hip_angle(je) - hip_angle(tgt[k]) + np.pi) % (2 * np.pi) - np.pi) * 180 / np.pi
        cands = torch.stack([est[k], body.turned_around(est[k]), body.legs_exchanged(est[k])])
        r = tracker.filter.settings.refinement
        _, obj = refine_poses(lik, cands, maps, tracker.filter.step_size, r)
        turn, exch = float(obj[0] - obj[1]), float(obj[0] - obj[2])
        out.append((floor[k], float(e_est.mean()), d, float(e_est[la])))
        print(f"{f:5d} {floor[k]:6.1f} {float(e_est.mean()):6.1f} {float(e_est[la]):8.1f} {flip:5.0f} {turn:7.2f} {exch:7.2f} {d:8.2f} {dP:7.2f} {dC:7.2f}")
    a = np.array(out)
    bad = a[:, 1] > 10
    if bad.any():
        print(
            f"frames with the estimate > 10 cm off: {int(bad.sum())} of {len(a)}; the truth pose scores higher on "
            f"{int((a[bad, 2] > 0).sum())} of them (search failures), lower on {int((a[bad, 2] <= 0).sum())} (the scores prefer the wrong pose)"
        )
    print(f"mean floor {a[:, 0].mean():.1f} cm, mean estimate {a[:, 1].mean():.1f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
