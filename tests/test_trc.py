"""TRC: round trip, the header variants of Pose2Sim and OpenSim, errors, fuzzing."""

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mocap_torch.capture import Trc, read_trc, write_trc
from mocap_torch.errors import CaptureError

NAMES = ["Pelvis", "LHip", "LKnee"]


def sample_trc(F=5, rate=30.0) -> Trc:
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(F, len(NAMES), 3))
    xyz[1, 2] = np.nan
    if F > 3:
        xyz[3, 0] = np.nan
    return Trc(NAMES, xyz, rate)


def test_round_trip(tmp_path):
    trc = sample_trc()
    path = tmp_path / "ground_truth.trc"
    write_trc(path, trc)
    back = read_trc(path)
    assert back.names == NAMES and back.rate == 30.0 and back.units == "m"
    np.testing.assert_array_equal(back.frame_numbers, np.arange(1, 6))
    np.testing.assert_allclose(back.times, np.arange(5) / 30.0, atol=1e-6)
    np.testing.assert_array_equal(np.isnan(back.xyz), np.isnan(trc.xyz))
    np.testing.assert_array_equal(back.xyz[~np.isnan(back.xyz)], trc.xyz[~np.isnan(trc.xyz)])  # full precision
    assert not list(tmp_path.glob(".*.tmp*"))  # atomic write leaves no temp file


def test_written_layout(tmp_path):
    path = tmp_path / "ground_truth.trc"
    write_trc(path, sample_trc(F=2))
    lines = path.read_text().split("\n")
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\tground_truth.trc"
    assert lines[1] == "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"
    assert lines[2] == "30.00\t30.00\t2\t3\tm\t30.00\t1\t2"
    assert lines[3] == "Frame#\tTime\tPelvis\t\t\tLHip\t\t\tLKnee\t\t"
    assert lines[4] == "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3"
    assert lines[5] == ""
    assert lines[6].startswith("1\t0.000000\t")
    assert lines[7].startswith("2\t0.033333\t") and lines[7].split("\t")[8:11] == ["", "", ""]  # NaN marker


def test_select_and_index():
    trc = sample_trc()
    assert trc.index("LKnee") == 2
    sub = trc.select(["LKnee", "Pelvis"])
    assert sub.names == ["LKnee", "Pelvis"]
    np.testing.assert_array_equal(sub.xyz[:, 1], trc.xyz[:, 0])
    with pytest.raises(KeyError, match="Nose"):
        trc.index("Nose")
    with pytest.raises(KeyError):
        trc.select(["Pelvis", "Nose"])


# Pose2Sim: no blank line before the data, trailing tabs on the names row, frames from 0
POSE2SIM = (
    "PathFileType\t4\t(X/Y/Z)\tdemo_0-100_filt_butterworth.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "60\t60\t3\t2\tm\t60\t0\t3\n"
    "Frame#\tTime\tHip\t\t\tRKnee\t\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
    "0\t0.0\t0.1\t0.2\t0.3\t0.4\t0.5\t0.6\n"
    "1\t0.016666666666666666\t0.11\t0.21\t0.31\t\t\t\n"
    "2\t0.03333333333333333\t0.12\t0.22\t0.32\t0.42\t0.52\t0.62\n"
)

# OpenSim: mm, blank line, a 'PathFileType 4 (X/Y/Z) name' variant, trailing tabs on data rows
OPENSIM = (
    "PathFileType\t4\t(X/Y/Z)\tC:\\data\\walk.trc\t\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\t\n"
    "100.00\t100.00\t2\t2\tmm\t100.00\t1\t2\t\n"
    "Frame#\tTime\tHip\t\t\tRKnee\t\t\t\t\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n"
    "\n"
    "1\t0.00000\t100.0\t200.0\t300.0\t400.0\t500.0\t600.0\t\n"
    "2\t0.01000\t101.0\t201.0\t301.0\t401.0\t501.0\t601.0\t\n"
)

# old-style: runs of spaces, no Orig* keys, cm, Windows line ends, "Frame #"
SPACES = (
    "PathFileType  4  (X/Y/Z)  walk.trc\r\n"
    "DataRate CameraRate NumFrames NumMarkers Units\r\n"
    "50   50   2   2   cm\r\n"
    "Frame #   Time   Hip      RKnee\r\n"
    "          X1  Y1  Z1  X2  Y2  Z2\r\n"
    "\r\n"
    "1   0.00   10   20   30   40   50   60\r\n"
    "2   0.02   11   21   31   41   51   61\r\n"
)


def test_pose2sim_variant(tmp_path):
    p = tmp_path / "a.trc"
    p.write_text(POSE2SIM)
    t = read_trc(p)
    assert t.names == ["Hip", "RKnee"] and t.rate == 60.0 and t.xyz.shape == (3, 2, 3)
    np.testing.assert_array_equal(t.frame_numbers, [0, 1, 2])
    assert np.isnan(t.xyz[1, 1]).all() and not np.isnan(t.xyz[1, 0]).any()
    np.testing.assert_allclose(t.xyz[2, 1], [0.42, 0.52, 0.62])


def test_opensim_variant_mm(tmp_path):
    p = tmp_path / "b.trc"
    p.write_text(OPENSIM)
    t = read_trc(p)
    assert t.units == "m" and t.rate == 100.0
    np.testing.assert_allclose(t.xyz[1, 1], [0.401, 0.501, 0.601])
    raw = read_trc(p, to_metres=False)
    assert raw.units == "mm"
    np.testing.assert_allclose(raw.xyz[1, 1], [401.0, 501.0, 601.0])


def test_spaces_variant_cm(tmp_path):
    p = tmp_path / "c.trc"
    p.write_bytes(SPACES.encode())
    t = read_trc(p)
    assert t.names == ["Hip", "RKnee"] and t.rate == 50.0
    np.testing.assert_allclose(t.xyz[0], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])


@pytest.mark.parametrize(
    "text, match",
    [
        ("hello\nworld\n", r"bad\.trc: line 1: not a TRC header"),
        (POSE2SIM.replace("60\t60\t3", "abc\t60\t3"), r"bad\.trc: line 3: .*DataRate"),
        (POSE2SIM.replace("Frame#\tTime", "Foo\tBar"), r"bad\.trc: line 4: expected the 'Frame#"),
        (POSE2SIM.replace("\t2\tm\t", "\t5\tm\t"), r"bad\.trc: line 4: header NumMarkers is 5"),
        (POSE2SIM.replace("0.22", "x.22"), r"bad\.trc: line 8: coordinate 2 of marker 'Hip' is not a number"),
        (POSE2SIM.replace("0.52\t0.62", "0.52\t0.62\t9\t9"), r"bad\.trc: line 8: 10 fields"),
        (POSE2SIM.replace("\tm\t", "\tfurlong\t"), r"bad\.trc: line 3: unknown units 'furlong'"),
        (POSE2SIM.replace("60\t60\t3", "60\t60\t9"), r"bad\.trc: .*NumFrames is 9 but the file has only 3"),
        (POSE2SIM.replace("\n2\t0.0333", "\n2.5\t0.0333"), r"bad\.trc: line 8: frame number '2.5'"),
        ("", r"bad\.trc: line 1"),
    ],
)
def test_broken(tmp_path, text, match):
    p = tmp_path / "bad.trc"
    p.write_text(text)
    with pytest.raises(CaptureError, match=match) as e:
        read_trc(p)
    assert e.value.path == p and str(e.value).startswith(str(p))


def test_missing_file(tmp_path):
    with pytest.raises(CaptureError, match="nope.trc: file not found"):
        read_trc(tmp_path / "nope.trc")


def _check_parse_or_capture_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.trc"
        p.write_bytes(data)
        try:
            t = read_trc(p)
        except CaptureError as e:
            assert str(e).startswith(str(p))
        else:
            assert t.xyz.shape == (len(t.frame_numbers), len(t.names), 3)
            assert not np.isinf(t.xyz).any() and math.isfinite(t.rate) and t.rate > 0


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_fuzz_random_bytes(data):
    _check_parse_or_capture_error(data)


VALID = [POSE2SIM.encode(), OPENSIM.encode(), SPACES.encode()]


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(VALID),
    st.lists(st.tuples(st.floats(0, 1), st.integers(0, 3), st.binary(max_size=4)), min_size=1, max_size=6),
)
def test_fuzz_mutated(base, edits):
    data = bytearray(base)
    for pos, op, chunk in edits:
        i = int(pos * len(data))
        if op == 0:  # insert
            data[i:i] = chunk
        elif op == 1:  # delete
            del data[i : i + 1 + len(chunk)]
        elif op == 2:  # replace
            data[i : i + len(chunk)] = chunk
        else:  # swap in a separator or a digit
            data[i:i] = [b"\t", b"\n", b" ", b"1", b"-", b"e", b"nan"][len(chunk) % 7]
    _check_parse_or_capture_error(bytes(data))
