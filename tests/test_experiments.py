"""Hydra experiments: every config composes and validates; real sweeps on the joblib, submitit
and Optuna plugins; resume; and the paper's tables built from sweeps (real and fabricated)."""

import csv
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf
from omegaconf.errors import InterpolationResolutionError

from mocap_torch.config import ConfigError, TrackConfig, register, validate
from mocap_torch.scores import Temperatures
from mocap_torch.paths import config_dir
from mocap_torch.report import PAPER, build_report, main as report_main
from mocap_torch.synth import cached_scene
from mocap_torch.track import config_hash

CONF = config_dir()
ROOT = Path(__file__).resolve().parents[1]
GROUPS = sorted(p.name for p in CONF.iterdir() if p.is_dir() and p.name not in ("experiment", "hydra"))
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
# a tiny scene and a few particles: each job runs in seconds
TINY = ["capture=synthetic", "capture.preset=home", "capture.scene_frames=12", "diffusion.particles=10",
        "output.overlay_every=0", "output.plots=false", "output.progress=false", "device.threads=1", "body.shape=none", "filter.refine=none"]  # fmt: skip


def _compose(overrides=(), hydra=False):
    register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="track", overrides=list(overrides), return_hydra_config=hydra)


def _run(args, cwd, timeout=240):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.run([sys.executable, "-m", "mocap_torch.track", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"mocap-track failed ({p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-5000:]}"
    return p.stdout + p.stderr


@pytest.fixture(scope="module")
def tiny_scene():
    """Generate the tiny scene once, before parallel jobs ask for it."""
    return cached_scene(preset="home", frames=12, seed=0)


# ----------------------------------------------------------------- composition


def test_groups_found():
    assert {"capture", "body", "scores", "diffusion", "device"} <= set(GROUPS)
    assert {"paper_ablation", "occlusion_recovery", "temperature_sweep", "temperature_search"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("group", GROUPS)
def test_every_group_option_composes_and_validates(group):
    options = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
    assert options
    for opt in options:
        extra = ["capture.path=/some/capture"] if (group, opt) == ("capture", "folder") else []
        cfg = _compose([f"{group}={opt}", *extra])
        validate(cfg)
        if hasattr(cfg[group], "name"):
            assert cfg[group].name == opt, (group, opt)


def _sweep_jobs(params: dict) -> list[list[str]]:
    """The override lists of every job of a basic sweep (as Hydra's BasicSweeper expands it)."""
    parser = OverridesParser.create()
    axes = []
    for o in parser.parse_overrides([f"{k}={v}" for k, v in params.items()]):
        vals = list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.get_value_element_as_str()]
        axes.append([f"{o.get_key_element()}={v}" for v in vals])
    return [list(c) for c in itertools.product(*axes)]


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes_and_every_job_validates(name):
    text = (CONF / "experiment" / f"{name}.yaml").read_text()
    assert text.startswith("# @package _global_"), "an experiment is a set of global overrides"
    raw = yaml.safe_load(text)
    # overrides only: the shared sweep settings (conf/sweep.yaml), group overrides in the defaults list,
    # and keys the schema (or hydra) knows
    defaults = raw.get("defaults", [])
    assert defaults[0] == "/sweep", "every experiment takes the shared sweep settings"
    assert all(isinstance(d, dict) and all(k.startswith("override /") for k in d) for d in defaults[1:])
    assert set(raw) - {"defaults", "hydra"} <= set(TrackConfig.__dataclass_fields__)
    cfg = _compose([f"experiment={name}"], hydra=True)
    validate(cfg)
    h = cfg.hydra
    assert h.mode.name == "MULTIRUN"
    assert h.sweep.dir == f"outputs/sweeps/{name}", "a fixed sweep folder, so that a rerun resumes"
    params = OmegaConf.to_container(h.sweeper.params)
    assert params
    if "optuna" in h.sweeper._target_.lower():
        assert h.sweeper.direction == "minimize" and h.sweeper.n_trials > 0
        assert set(params) == {"temperatures.P", "temperatures.C", "temperatures.O"}
        for k in ("P", "C", "O"):  # each searched interval holds the default
            lo, hi = (float(x) for x in str(params[f"temperatures.{k}"]).split("interval(")[1].rstrip(")").split(","))
            assert lo < getattr(Temperatures(), k) < hi
        return
    jobs = _sweep_jobs(params)
    expected = {"paper_ablation": 18, "occlusion_recovery": 6, "temperature_sweep": 27, "keypoint_ablation": 8}[name]
    assert len(jobs) == expected
    for job in jobs:  # compose and validate each job exactly as the sweep will run it
        validate(_compose([f"experiment={name}", *job]))
    if name == "paper_ablation":
        assert {tuple(sorted(j)) for j in jobs} >= {("diffusion=static", "scores=PO", "seed=2")}
    if name == "occlusion_recovery":
        assert cfg.capture.preset == "occlusion" and cfg.scores.name == "PCO"
    if name == "temperature_sweep":  # three values around each default, the default in the middle
        for k in ("P", "C", "O"):
            vals = sorted(float(v) for v in str(params[f"temperatures.{k}"]).split(","))
            assert len(vals) == 3 and vals[1] == getattr(Temperatures(), k) and vals[0] < vals[1] < vals[2]


def test_experiment_choice_and_typos():
    # experiment=X (track.yaml lists `experiment: null`), command-line overrides win over the file
    cfg = _compose(["experiment=paper_ablation", "seed=7", "body=full"])
    assert cfg.seed == 7 and cfg.body.name == "full"
    with pytest.raises(MissingConfigException, match="paper_ablation"):  # a typo lists the experiments
        _compose(["experiment=paper_ablaton"])


def test_bad_values_rejected_with_the_allowed_ones():
    for override, key, allowed in (
        ("diffusion.scheme=bogus", "diffusion.scheme", "systematic"),
        ("capture.preset=moon", "capture.preset", "occlusion"),
        ("device=cuda", None, None),
    ):
        cfg = _compose([override])
        if key is None:
            validate(cfg)
            continue
        with pytest.raises(ConfigError) as e:
            validate(cfg)
        assert key in str(e.value) and allowed in str(e.value) and "choose one of" in str(e.value)
    with pytest.raises(MissingConfigException, match="PCO"):  # an unknown option of a group lists the options
        _compose(["scores=XYZ"])


def test_launcher_configs_compose(monkeypatch):
    for launcher, target in (("joblib", "JoblibLauncher"), ("submitit_local", "LocalLauncher"), ("submitit_slurm", "SlurmLauncher")):
        cfg = _compose(["experiment=paper_ablation", f"hydra/launcher={launcher}"], hydra=True)
        assert cfg.hydra.launcher._target_.endswith(target)
    cfg = _compose(["experiment=paper_ablation", "hydra/launcher=cluster", "hydra.launcher.partition=gpu"], hydra=True)
    la = cfg.hydra.launcher
    assert la._target_.endswith("SlurmLauncher") and la.partition == "gpu" and la.gpus_per_node == 1 and la.timeout_min > 0
    monkeypatch.delenv("SBATCH_PARTITION", raising=False)
    cfg = _compose(["hydra/launcher=cluster"], hydra=True)
    with pytest.raises(InterpolationResolutionError, match="SBATCH_PARTITION"):  # the partition is required
        cfg.hydra.launcher.partition
    monkeypatch.setenv("SBATCH_PARTITION", "long")
    assert _compose(["hydra/launcher=cluster"], hydra=True).hydra.launcher.partition == "long"


# ----------------------------------------------------------------- real sweeps


def _mtimes(folders):
    return {str(f / n): (f / n).stat().st_mtime_ns for f in folders for n in ("trajectory.trc", "metrics.json", "run.json", "errors.csv")}


def test_joblib_sweep_resume_and_report(tiny_scene, tmp_path):
    sweep = tmp_path / "ablation"
    args = ["experiment=paper_ablation", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}",
            *TINY, "capture.frames=6", "seed=0", "scores=PCO"]  # fmt: skip
    log = _run(args, tmp_path)
    assert "Joblib" in log
    jobs = sorted(p.parent.parent for p in sweep.glob("*/.hydra/config.yaml"))
    assert len(jobs) == 2, log  # diffusion adaptive, static
    for job in jobs:
        for n in ("trajectory.trc", "states.csv", "metrics.json", "errors.csv", "run.json", ".hydra/overrides.yaml", ".hydra/hydra.yaml"):
            assert (job / n).is_file(), (job, n)
        # every run records its full config, seed, version and commit
        conf = OmegaConf.load(job / ".hydra" / "config.yaml")
        info = json.loads((job / "run.json").read_text())
        assert info["complete"] and info["seed"] == conf.seed == 0 and info["version"] and "git_commit" in info
        assert info["config_hash"] == config_hash(conf) and info["threads"] == 1
        assert conf.capture.frames == 6 and conf.scores.name == "PCO"
        assert json.loads((job / "metrics.json").read_text())["frames"] == 6
    assert {OmegaConf.load(j / ".hydra/config.yaml").diffusion.name for j in jobs} == {"adaptive", "static"}
    assert "seed=0" in jobs[0].name and "scores=PCO" in jobs[0].name and "experiment" not in jobs[0].name

    before = _mtimes(jobs)
    log = _run(args, tmp_path)  # the same sweep again: both jobs skipped, their results untouched
    assert log.count("skipped") == 2, log
    assert _mtimes(jobs) == before

    out = tmp_path / "report"
    assert report_main([str(sweep), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "Table I" in md and "Table II" in md and "Table III" in md
    assert "| PCO |" in md and "| PC | - | - |" in md  # PC was not run: dashes
    assert "all 2 jobs of the sweep have a folder" in md and "Every job folder found is complete" in md
    assert "0.1.0" in md  # the version, read from run.json
    with open(out / "table1.csv") as fh:
        rows = {(r["scores"], r["diffusion"]): r for r in csv.DictReader(fh)}
    assert int(rows["PCO", "adaptive"]["runs"]) == 1 and float(rows["PCO", "adaptive"]["mean"]) > 0
    assert rows["PC", "static"]["mean"] == "" and float(rows["PCO", "adaptive"]["paper_mean"]) == 8.2
    assert (out / "errors_home_12f_frames_0_5.png").is_file() and (out / "error_over_time_home_12f_frames_0_5.png").is_file()


def test_submitit_local_sweep(tiny_scene, tmp_path):
    sweep = tmp_path / "sub"
    log = _run(["-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5", f"hydra.sweep.dir={sweep}",
                *TINY, "capture.frames=4", "seed=0,1"], tmp_path)  # fmt: skip
    assert "Submitit 'local'" in log
    for n in ("0", "1"):
        info = json.loads((sweep / n / "run.json").read_text())
        assert info["complete"] and info["seed"] == int(n)
        assert (sweep / n / "metrics.json").is_file()
    assert any((sweep / ".submitit").iterdir())


def test_optuna_search_minimises_the_pelvis_error(tiny_scene, tmp_path):
    sweep = tmp_path / "search"
    _run(["experiment=temperature_search", "hydra.sweeper.n_trials=2", "hydra.sweeper.n_jobs=1", f"hydra.sweep.dir={sweep}",
          *TINY, "capture.frames=3"], tmp_path)  # fmt: skip
    res = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert set(res["best_params"]) == {"temperatures.P", "temperatures.C", "temperatures.O"}
    pelvis = [json.loads((sweep / n / "metrics.json").read_text())["joints_cm"]["Pelvis"]["mean"] for n in ("0", "1")]
    assert res["best_value"] == pytest.approx(min(pelvis))  # the task function returned the mean Pelvis error


# ----------------------------------------------------------------- tables from fabricated sweeps


def _fake_job(folder: Path, overrides, pelvis_px, lankle_px, pelvis_cm, fps, recovery=(), complete=True, write_run=True):
    cfg = _compose(overrides)
    folder.mkdir(parents=True)
    (folder / ".hydra").mkdir()
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")
    (folder / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
    F = 10
    joints = {"Pelvis": (pelvis_cm, pelvis_px), "LKnee": (pelvis_cm + 1, pelvis_px + 1), "LAnkle": (pelvis_cm + 3, lankle_px)}
    metrics = {
        "joints_cm": {j: {"mean": cm, "max": 2 * cm} for j, (cm, _) in joints.items()},
        "pixels": {j: {"mean": px, "max": 2 * px} for j, (_, px) in joints.items()},
        "recovery_s": list(recovery), "fps": fps, "frames": F, "occlusions": [[3, 5]] if recovery else [],
    }  # fmt: skip
    (folder / "metrics.json").write_text(json.dumps(metrics))
    with open(folder / "errors.csv", "w") as fh:
        fh.write("frame,Pelvis_cm,LKnee_cm,LAnkle_cm,Pelvis_px,LKnee_px,LAnkle_px\n")
        for i in range(F):
            fh.write(f"{i},{pelvis_cm + i * 0.1},{pelvis_cm},{pelvis_cm},{pelvis_px},{pelvis_px},{lankle_px}\n")
    with open(folder / "states.csv", "w") as fh:
        fh.write("frame,time,tx\n" + "".join(f"{i},{i / 30:.6f},0\n" for i in range(F)))
    if write_run:
        info = {"version": "0.1.0", "git_commit": "abc123", "seed": int(cfg.seed), "device": "cpu", "torch": "2", "threads": 1,
                "frames": [0, F], "fps": fps, "stage_s": {"likelihood": 0.5, "observations": 0.2}, "complete": complete,
                "config_hash": config_hash(cfg)}  # fmt: skip
        (folder / "run.json").write_text(json.dumps(info))


def test_tables_from_fabricated_sweeps(tmp_path):
    abl, occ = tmp_path / "paper_ablation", tmp_path / "occlusion_recovery"
    px = {"PCO": 8.0, "PC": 12.0, "PO": 13.0}
    fps = {"PCO": 10.0, "PC": 12.5, "PO": 12.5}  # 100 vs 80 ms/frame: C costs +25 % over PO
    for sc, (dname, dl), seed in itertools.product(px, (("adaptive", 0.0), ("static", 4.0)), (0, 1)):
        if (sc, dname) == ("PC", "static"):
            continue  # a missing cell
        base = px[sc] + dl
        _fake_job(abl / f"{sc}-{dname}-{seed}", [f"scores={sc}", f"diffusion={dname}", f"seed={seed}"],
                  pelvis_px=base + 2 * seed, lankle_px=base + 5, pelvis_cm=base - 1, fps=fps[sc])  # fmt: skip
    _fake_job(abl / "PO-static-2", ["scores=PO", "diffusion=static", "seed=2"], 1, 1, 1, 1, write_run=False)  # unfinished
    _fake_job(abl / "PO-static-3", ["scores=PO", "diffusion=static", "seed=3"], 1, 1, 1, 1, complete=False)  # interrupted
    occl = ["capture=synthetic", "capture.preset=occlusion"]
    for dname, rec in (("adaptive", ([0.4, 0.6], [0.5, None])), ("static", ([2.0, 2.2], [None, None]))):
        for seed, r in enumerate(rec):
            _fake_job(occ / f"{dname}-{seed}", [*occl, f"diffusion={dname}", f"seed={seed}"], 9, 12, 8, 10, recovery=r)

    out = tmp_path / "paper"
    summary = build_report([abl, occ], out)
    assert summary["complete"] == 14 and len(summary["incomplete"]) == 2
    md = (out / "report.md").read_text()
    assert md.index("## Scene: default") < md.index("## Scene: occlusion")  # the ablation first
    default = md[md.index("## Scene: default") : md.index("## Scene: occlusion")]
    # Table I: PCO Ad over seeds 0, 1: Pelvis px 8 and 10 -> 9.0 ± 1.4, max 16 and 20 -> 18.0 ± 2.8
    assert "| PCO | 9.0 ± 1.4 / 18.0 ± 2.8 | 13.0 ± 1.4 / 26.0 ± 2.8 | 8.2 / 15.5 | 12.9 / 26.0 |" in default
    assert "| PC | 13.0 ± 1.4 / 26.0 ± 2.8 | - | 12.8 / 23.9 | 13.2 / 25.3 |" in default  # missing cell: dash
    assert "13.3 / 24.32" in default  # the paper's numbers as published
    # Table II (LAnkle) and Table III (PCO Ad, cm)
    assert "| PCO | 13.0 ± 0.0 / 26.0 ± 0.0 | 17.0 ± 0.0 / 34.0 ± 0.0 | 11.9 / 41.1 | 14.7 / 59.4 |" in default
    assert "| Pelvis | 7.0 ± 0.0 / 14.0 ± 0.0 | 8.0 / 14.8 |" in default
    assert "| LKnee | 8.0 ± 0.0 / 16.0 ± 0.0 | 9.0 / 19.5 |" in default and "| LAnkle | 10.0 ± 0.0 / 20.0 ± 0.0 | 11.1 / 39.9 |" in default
    # cost: ms per frame and the relative cost of adding C
    assert "| PCO Ad | 50 | 100.0 ± 0.0 |" in default and "| PO Sd | 200 | 80.0 ± 0.0 |" in default
    assert "| PCO vs PO | Ad | +25 % | about +15 % |" in default and "| PC vs P | Ad | - |" in default
    # recovery: Ad per run 0.5 and 0.5 -> 0.50 s, 1 of 4 never; Sd 2.10 s (one run), 2 of 4 never; the paper beside
    assert "| occlusion | PCO | 0.50 ± 0.00 s | 2.10 s | 1 of 4 | 2 of 4 | 0.52 s | 2.08 s |" in md
    # incomplete jobs named, with the reason
    assert "paper_ablation/PO-static-2`: not finished" in md and "paper_ablation/PO-static-3`: interrupted" in md
    assert "git_commit: abc123" in md
    for name in ("table1.csv", "table2.csv", "table3.csv", "cost.csv", "recovery.csv", "configurations.csv", "jobs.csv",
                 "errors_default.png", "error_over_time_default.png", "errors_occlusion.png", "error_over_time_occlusion.png"):  # fmt: skip
        assert (out / name).is_file(), name
    with open(out / "table3.csv") as fh:
        t3 = [r for r in csv.DictReader(fh) if r["scene"] == "default"]
    assert [r["joint"] for r in t3] == ["Pelvis", "LKnee", "LAnkle"] and float(t3[0]["paper_mean_cm"]) == PAPER["table3"]["Pelvis"][0]
    with open(out / "jobs.csv") as fh:
        assert sum(r["complete"] == "0" for r in csv.DictReader(fh)) == 2

    # the script with the reproduction's defaults, given other folders
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "paper_tables.py"), str(abl), "--out", str(tmp_path / "p2"), "--no-plots"],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "incomplete: paper_ablation/PO-static-2" in p.stdout and (tmp_path / "p2" / "report.md").is_file()
    assert report_main([str(tmp_path / "nothing_here")]) == 2


def test_ablation_of_refine_and_smoothing_over_suite_scenes(tmp_path):
    """Suite-like runs (two capture folders, paper8): filter alone, + refine with smoothing (whose
    ``raw`` errors are the unsmoothed + refine row); a third scene only one stage covers is left out."""
    for scene in ("sceneA", "sceneB", "sceneC"):
        (tmp_path / "caps" / scene).mkdir(parents=True)
    stages = {
        "filter": (["filter.refine=none"], {"sceneA": 20.0, "sceneB": 30.0, "sceneC": 90.0}),
        "refine": (["output.smooth=butterworth"], {"sceneA": 10.0, "sceneB": 20.0}),
    }
    for label, (over, ankle) in stages.items():
        for scene, cm in ankle.items():
            folder = tmp_path / "suite" / label / scene
            _fake_job(folder, [f"capture.path={tmp_path / 'caps' / scene}", *over], 5, 5, cm - 3, fps=8.0 if label == "filter" else 4.0,
                      recovery=[0.2] if scene == "sceneB" else ())  # fmt: skip
            if label == "refine":  # the smoothed trajectory is the run's; its raw one 2 cm worse in every joint
                m = json.loads((folder / "metrics.json").read_text())
                m["raw"] = {"joints_cm": {j: {"mean": v["mean"] + 2, "max": v["max"]} for j, v in m["joints_cm"].items()}, "recovery_s": [0.4]}
                (folder / "metrics.json").write_text(json.dumps(m))
    out = tmp_path / "report"
    build_report([tmp_path / "suite"], out, plots=False)
    rows = list(csv.DictReader(open(out / "ablation.csv")))
    by = {r["stage"]: r for r in rows}
    assert [r["stage"] for r in rows] == ["filter", "filter + refine", "filter + refine + smooth"]
    assert all(r["body"] == "paper8" and r["scenes"] == "2" for r in rows)  # sceneC, filter alone only, left out
    # LAnkle: filter (20 + 30) / 2; refine raw (12 + 22) / 2; smoothed (10 + 20) / 2
    assert [float(by[s]["lankle_cm"]) for s in ("filter", "filter + refine", "filter + refine + smooth")] == [25.0, 17.0, 15.0]
    assert by["filter"]["worst_scene"] == "sceneB" and float(by["filter"]["lankle_cm_worst"]) == 30.0
    assert float(by["filter"]["recovery_s"]) == 0.2 and float(by["filter + refine"]["recovery_s"]) == 0.4
    assert float(by["filter"]["fps"]) == 8.0 and float(by["filter + refine + smooth"]["fps"]) == 4.0
    # MPJPE: the mean of the joints' means, in mm (Pelvis cm - 3 + 0, + 1, + 3 of the fabricated job: LAnkle - 3 + 4/3)
    assert float(by["filter"]["mpjpe_mm"]) == pytest.approx(10 * (25.0 - 3 + 4 / 3))
    md = (out / "report.md").read_text()
    assert "## Ablation: filter, refinement, smoothing" in md and "| paper8 | PCO Ad 50 | filter + refine + smooth | 2 |" in md


def test_cue_table_compares_k_and_person_silhouettes_over_common_scenes(tmp_path):
    """PCO vs PCOK x background vs person over suite-like runs: each family compares only the scenes
    every row tracked; a scene a row lacks is named; the person model's rates come from run.json."""
    for scene in ("sceneA", "sceneB", "sceneC"):
        (tmp_path / "caps" / scene).mkdir(parents=True)
    rows = {  # label: overrides, pelvis cm per scene
        "pco-bg": ([], {"sceneA": 10.0, "sceneB": 20.0, "sceneC": 30.0}),
        "pcok-bg": (["scores=PCOK", "observe.silhouette=background"], {"sceneA": 8.0, "sceneB": 16.0, "sceneC": 28.0}),
        "pco-person": (["observe.silhouette=person"], {"sceneA": 12.0, "sceneB": 14.0}),  # sceneC not tracked
    }
    for label, (over, pelvis) in rows.items():
        for scene, cm in pelvis.items():
            folder = tmp_path / "suite" / label / scene
            _fake_job(folder, [f"capture.path={tmp_path / 'caps' / scene}", *over], 5, 5, cm, fps=6.0)
            if "person" in label or "pcok" in label:
                info = json.loads((folder / "run.json").read_text())
                info["person_model"] = {"found_rate": 0.8, "used_rate": 0.6, "seconds": 2.0}
                info["stage_s"]["likelihood"] = 0.53 if "pcok" in label else 0.5
                (folder / "run.json").write_text(json.dumps(info))
    out = tmp_path / "report"
    build_report([tmp_path / "suite"], out, plots=False)
    got = {(r["scores"], r["silhouette"]): r for r in csv.DictReader(open(out / "cues.csv"))}
    assert set(got) == {("PCO", "auto"), ("PCOK", "background"), ("PCO", "person")}
    assert all(r["scenes"] == "2" for r in got.values())  # sceneC: the person row lacks it
    assert [float(got[k]["pelvis_cm"]) for k in (("PCO", "auto"), ("PCOK", "background"), ("PCO", "person"))] == [15.0, 12.0, 13.0]
    assert got[("PCO", "person")]["failed_scenes"] == "sceneC" and got[("PCO", "auto")]["failed_scenes"] == ""
    assert float(got[("PCO", "person")]["person_found_rate"]) == 0.8 and float(got[("PCO", "person")]["person_used_rate"]) == 0.6
    assert float(got[("PCOK", "background")]["likelihood_ms_per_frame"]) == pytest.approx(53.0)
    assert float(got[("PCO", "person")]["likelihood_ms_per_frame"]) == pytest.approx(50.0)
    md = (out / "report.md").read_text()
    assert "## Cues: PCO against PCOK, background against person silhouettes" in md
    # the ablation keeps silhouette sources apart: three families of one stage each, so no ablation rows mix them
    abl = list(csv.DictReader(open(out / "ablation.csv")))
    assert len(abl) == 3 and {r["scenes"] for r in abl} == {"3", "2"}


def test_reproduce_script_is_valid_bash():
    script = ROOT / "scripts" / "reproduce_paper.sh"
    assert os.access(script, os.X_OK)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
