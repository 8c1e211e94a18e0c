"""``mocap-report`` writes every file atomically: each one is renamed into place whole, none is left half-written."""

import os

import pytest

from mocap_torch.capture import _io
from mocap_torch.report import build_report

from test_experiments import _fake_job


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "sweep"
    for dname in ("adaptive", "static"):
        _fake_job(root / dname, [f"diffusion={dname}", "seed=0"], pelvis_px=9, lankle_px=12, pelvis_cm=8, fps=10)
    return root


def test_every_file_is_renamed_into_place(sweep, tmp_path, monkeypatch):
    replaced = []
    real_replace = os.replace
    monkeypatch.setattr(_io.os, "replace", lambda src, dst: replaced.append(os.fspath(dst)) or real_replace(src, dst))
    out = tmp_path / "report"
    build_report([sweep], out)
    written = sorted(p.name for p in out.iterdir())
    assert "report.md" in written and "jobs.csv" in written and "errors_default.png" in written
    assert sorted(os.path.basename(p) for p in replaced) == written  # no file written in place, no temporary left


def test_a_failed_write_keeps_the_previous_report(sweep, tmp_path, monkeypatch):
    out = tmp_path / "report"
    build_report([sweep], out, plots=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(_io.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        build_report([sweep], out, plots=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old files, whole; no temporaries
