"""Calibration importers (issue 8, item 2): ``mocap-import-calib``."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap_torch.capture.calibration import CameraCalibration, read_calibration, write_calibration
from mocap_torch.importers.cli import main

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SEQ_B = SHARED / "sequenceB_1"


# ----------------------------------------------------------------- helpers
def look_at(C, target=(0.0, 0.0, 1.0)):
    """World -> camera rotation (OpenCV axes) of a camera at C looking at target, Z up."""
    C = np.asarray(C, float)
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def rig():
    """Four known cameras (metres, world -> camera), one with k3 and skew."""
    cams = []
    for i, (a, h) in enumerate([(0.3, 2.5), (1.9, 2.3), (3.4, 2.6), (4.8, 1.2)]):
        C = np.array([4.0 * np.cos(a), 3.5 * np.sin(a), h])
        R = look_at(C, (0.2, -0.1, 1.0))
        t = -R @ C
        K = [[600.0 + 10 * i, 0.5 * (i == 3), 320.0 + i], [0.0, 602.0 + 10 * i, 240.0 - i], [0.0, 0.0, 1.0]]
        dist = [-0.3 + 0.01 * i, 0.12, 0.001 * i, -0.0005, 0.02 if i == 2 else 0.0]
        rvec = cv2.Rodrigues(R)[0].ravel()
        cams.append(
            CameraCalibration(
                name=f"cam{i + 1}",
                size=(640.0, 480.0),
                matrix=K,
                distortions=dist if dist[4] else dist[:4],
                rotation=rvec.tolist(),
                translation=t.tolist(),
            )
        )
    return cams


def R_of(c):
    return cv2.Rodrigues(np.asarray(c.rotation, float))[0]


def assert_same(got, want, tol=1e-6, names=True):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        if names:
            assert g.name == w.name
        np.testing.assert_allclose(g.size, w.size, atol=tol)
        np.testing.assert_allclose(g.matrix, w.matrix, atol=tol)
        gd = list(g.distortions) + [0.0] * (5 - len(g.distortions))
        wd = list(w.distortions) + [0.0] * (5 - len(w.distortions))
        np.testing.assert_allclose(gd, wd, atol=tol)
        np.testing.assert_allclose(R_of(g), R_of(w), atol=tol)
        np.testing.assert_allclose(g.translation, w.translation, atol=tol)


def run(argv, capsys):
    """main(argv) -> (exit code, stdout, stderr)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def convert(files, tmp_path, capsys, *extra):
    out = tmp_path / "out" / "calibration.toml"
    code, so, se = run([*files, "--out", out, *extra], capsys)
    assert code == 0, se
    return read_calibration(out), so


def assert_fails(files, tmp_path, capsys, *extra, naming=None, says=None):
    out = tmp_path / "fail.toml"
    code, so, se = run([*files, "--out", out, *extra], capsys)
    assert code == 2, (so, se)
    lines = se.strip().splitlines()
    assert len(lines) == 1, se
    assert lines[0].startswith("mocap-import-calib: ")
    if naming is not None:
        assert str(naming) in lines[0], lines[0]
    if says is not None:
        assert says in lines[0], lines[0]
    assert "Traceback" not in se
    assert not out.exists()
    return lines[0]


# ----------------------------------------------------------------- Bouguet / sequenceB_1
needs_seqb = pytest.mark.skipif(not (SEQ_B / "parsec" / "CALIB").is_dir(), reason=f"shared data not found at {SEQ_B}")


@needs_seqb
@pytest.mark.parametrize("size", [[], ["--size", "640,480"]])
def test_bouguet_sequenceB_matches_shipped(tmp_path, capsys, size):
    files = [SEQ_B / "parsec" / "CALIB" / f"Camera{i}.cal" for i in range(1, 5)]
    got, out = convert(files, tmp_path, capsys, *size)
    want = read_calibration(SEQ_B / "calibration.toml")
    assert [c.name for c in got] == ["cam1", "cam2", "cam3", "cam4"]
    for g, w in zip(got, want):
        assert g.size == (640.0, 480.0)
        assert len(g.distortions) == 4
        np.testing.assert_allclose(g.matrix, w.matrix, atol=1e-6)
        np.testing.assert_allclose(g.distortions, w.distortions, atol=1e-6)
        np.testing.assert_allclose(g.rotation, w.rotation, atol=1e-6)
        np.testing.assert_allclose(g.translation, w.translation, atol=1e-6)
    assert "cam1: Camera1.cal: translation in mm -> m" in out
    assert "world->camera" in out
    assert ("give --size" in out) == (not size)


@needs_seqb
def test_bouguet_sequenceB_point_inside_masks(tmp_path, capsys):
    files = [SEQ_B / "parsec" / "CALIB" / f"Camera{i}.cal" for i in range(1, 5)]
    got, out = convert(files, tmp_path, capsys, "--check-points", "0.1347,0.9401,0.8673")
    X = np.array([0.1347, 0.9401, 0.8673])
    for c in got:
        uv, _ = cv2.projectPoints(
            X[None], np.asarray(c.rotation), np.asarray(c.translation), np.asarray(c.matrix), np.asarray(c.distortions)
        )
        u, v = uv.ravel()
        mask = cv2.imread(str(SEQ_B / "masks" / c.name / "000000.png"), cv2.IMREAD_GRAYSCALE)
        assert mask is not None
        assert mask[int(round(v)), int(round(u))] > 127, (c.name, u, v)
        assert f"{c.name}: pixel ({u:.1f}, {v:.1f})" in out
    assert out.count("inside the image") == 4


def write_bouguet(path, c: CameraCalibration, scale=1000.0, rvec=True, R=None):
    K = np.asarray(c.matrix)
    d = list(c.distortions) + [0.0] * (5 - len(c.distortions))
    R = R_of(c) if R is None else R
    vals = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1] / K[0, 0], *d, *R.ravel(), *(np.asarray(c.translation) * scale)]
    if rvec:
        vals += list(c.rotation)
    path.write_text("\n".join(f"{v:.12f}" for v in vals) + "\n")
    return path


def test_bouguet_synthetic_mm_and_m(tmp_path, capsys):
    cams = rig()
    files = [write_bouguet(tmp_path / f"c{i}.cal", c) for i, c in enumerate(cams)]
    got, out = convert(files, tmp_path, capsys)
    assert_same(got, cams)
    assert "translation in mm -> m (auto" in out
    files = [write_bouguet(tmp_path / f"m{i}.cal", c, scale=1.0, rvec=False) for i, c in enumerate(cams)]
    got, out = convert(files, tmp_path, capsys)
    assert_same(got, cams)
    assert "translation in m -> m (auto" in out


# ----------------------------------------------------------------- OpenCV FileStorage
def write_opencv_single(path, c: CameraCalibration, rot: str, direction="world-to-camera", scale=1.0):
    R, t = R_of(c), np.asarray(c.translation)
    if direction == "camera-to-world":
        R, t = R.T, -R.T @ t
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(c.size[0]))
    fs.write("image_height", int(c.size[1]))
    fs.write("camera_matrix", np.asarray(c.matrix))
    fs.write("distortion_coefficients", np.asarray(c.distortions)[None])
    if rot == "matrix":
        fs.write("R", R)
    else:
        fs.write("rvec", cv2.Rodrigues(R)[0])
    fs.write("tvec", t.reshape(3, 1) * scale)
    fs.release()
    return path


def write_opencv_prefixed(path, cams, rot: str):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FILE_NODE_SEQ)
    for c in cams:
        fs.write("", c.name)
    fs.endWriteStruct()
    for c in cams:
        fs.write(f"K_{c.name}", np.asarray(c.matrix))
        fs.write(f"dist_{c.name}", np.asarray(c.distortions)[None])
        if rot == "matrix":
            fs.write(f"Rot_{c.name}", R_of(c))
        else:
            fs.write(f"R_{c.name}", np.asarray(c.rotation).reshape(3, 1))  # EasyMocap: R_ is the Rodrigues vector
        fs.write(f"T_{c.name}", np.asarray(c.translation).reshape(3, 1))
        fs.write(f"imageSize_{c.name}", np.asarray(c.size))
    fs.release()
    return path


@pytest.mark.parametrize("ext", ["yml", "xml"])
@pytest.mark.parametrize("rot", ["matrix", "rvec"])
def test_opencv_one_camera_per_file(tmp_path, capsys, ext, rot):
    cams = rig()
    files = [write_opencv_single(tmp_path / f"{c.name}.{ext}", c, rot) for c in cams]
    got, out = convert(files, tmp_path, capsys)
    assert_same(got, cams)
    assert "translation in m -> m (auto" in out and "rig check: the optical axes meet" in out


@pytest.mark.parametrize("ext", ["yml", "xml"])
@pytest.mark.parametrize("rot", ["matrix", "rvec"])
def test_opencv_prefixed_sections(tmp_path, capsys, ext, rot):
    cams = rig()
    f = write_opencv_prefixed(tmp_path / f"rig.{ext}", cams, rot)
    got, _ = convert([f], tmp_path, capsys)
    assert_same(got, cams)


def test_opencv_nested_maps_and_split_files(tmp_path, capsys):
    cams = rig()
    intri, extri = tmp_path / "intri.yml", tmp_path / "extri.yml"
    fi = cv2.FileStorage(str(intri), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_WRITE)
    for c in cams:
        fi.startWriteStruct(c.name, cv2.FILE_NODE_MAP)
        fi.write("cameraMatrix", np.asarray(c.matrix))
        fi.write("distCoeffs", np.asarray(c.distortions)[None])
        fi.write("imageSize", np.asarray(c.size))
        fi.endWriteStruct()
        fe.startWriteStruct(c.name, cv2.FILE_NODE_MAP)
        fe.write("rotation_matrix", R_of(c))
        fe.write("rotation_vector", np.asarray(c.rotation))
        fe.write("translation", np.asarray(c.translation))
        fe.endWriteStruct()
    fi.release()
    fe.release()
    got, _ = convert([intri, extri], tmp_path, capsys)
    assert_same(got, cams)


def test_camera_to_world_equals_world_to_camera(tmp_path, capsys):
    cams = rig()
    w2c = [write_opencv_single(tmp_path / f"w{c.name}.yml", c, "matrix") for c in cams]
    c2w = [write_opencv_single(tmp_path / f"c{c.name}.yml", c, "matrix", "camera-to-world") for c in cams]
    names = ["--names", ",".join(c.name for c in cams)]
    a, _ = convert(w2c, tmp_path, capsys, *names)
    b, out = convert(c2w, tmp_path, capsys, *names, "--direction", "camera-to-world")
    assert_same(b, a, tol=1e-9)
    assert_same(b, cams)
    assert "camera->world (inverted to world->camera)" in out
    # read with the default direction, the rig makes no sense: refused, naming the fix
    line = assert_fails(c2w, tmp_path, capsys, *names, says="--direction camera-to-world")
    assert "world-to-camera" in line
    # ... unless the reading is stated: then only a warning
    code, out, _ = run([*c2w, "--out", tmp_path / "x.toml", "--direction", "world-to-camera"], capsys)
    assert code == 0 and "rig check: warning" in out


# ----------------------------------------------------------------- Qualisys
def write_qca(path, cams, sub=64.0, fov_origin=(0, 0), inactive=True):
    """A .qca.txt as QTM exports it: camera centre in mm, camera->world rotation by column, sub-pixels."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<calibration source="x.qca" type="regular">',
             '  <results std-dev="0.4" min-max-diff="2.6"/>', "  <cameras>"]
    extra = [cams[0]] if inactive else []
    for n, c in enumerate(list(cams) + extra):
        R, t = R_of(c), np.asarray(c.translation)
        C = -R.T @ t * 1000.0  # mm
        # Qualisys camera axes (x right, y up, z back) -> world; r_i1 r_i2 r_i3 = axis i
        Q = R.T @ np.diag([1.0, -1.0, -1.0])
        r = {f"r{i + 1}{j + 1}": float(Q[j, i]) for i in range(3) for j in range(3)}
        C = [float(v) for v in C]
        K = np.asarray(c.matrix).tolist()
        K = np.asarray(K, dtype=object)
        d = [float(v) for v in c.distortions] + [0.0] * (5 - len(c.distortions))
        w, h = int(c.size[0]), int(c.size[1])
        l, tp = fov_origin
        active = "0" if n >= len(cams) else "1"
        serial = c.name if n < len(cams) else "spare"
        lines += [
            f'    <camera active="{active}" avg-residual="0.38" serial="{serial}" model="Miqus Video" viewrotation="0">',
            f'      <fov_marker left="0" top="0" right="{w - 1}" bottom="{h - 1}"/>',
            f'      <fov_video left="{l}" top="{tp}" right="{l + w - 1}" bottom="{tp + h - 1}"/>',
            f'      <fov_video_max left="0" top="0" right="{w + 2 * l - 1}" bottom="{h + 2 * tp - 1}"/>',
            '      <transform x="%r" y="%r" z="%r" ' % tuple(C) + " ".join(f'{k}="{v!r}"' for k, v in r.items()) + "/>",
            f'      <intrinsic focallength="6.0" sensorMinU="0" sensorMaxU="{(w + 2 * l) * sub - 1!r}" sensorMinV="0" '
            f'sensorMaxV="{(h + 2 * tp) * sub - 1!r}" focalLengthU="{K[0, 0] * sub!r}" focalLengthV="{K[1, 1] * sub!r}" '
            f'centerPointU="{(K[0, 2] + l) * sub!r}" centerPointV="{(K[1, 2] + tp) * sub!r}" skew="{K[0, 1] * sub!r}" '
            f'radialDistortion1="{d[0]!r}" radialDistortion2="{d[1]!r}" radialDistortion3="{d[4]!r}" '
            f'tangentalDistortion1="{d[2]!r}" tangentalDistortion2="{d[3]!r}"/>',
            "    </camera>",
        ]
    lines += ["  </cameras>", "</calibration>"]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("sub,origin", [(64.0, (0, 0)), (64.0, (8, 4)), (1.0, (0, 0))])
def test_qualisys_round_trip(tmp_path, capsys, sub, origin):
    cams = rig()
    f = write_qca(tmp_path / "rig.qca.txt", cams, sub=sub, fov_origin=origin)
    got, out = convert([f], tmp_path, capsys)
    assert_same(got, cams)  # the inactive camera is skipped
    assert "translation in mm -> m (by the format)" in out
    assert "camera->world (inverted to world->camera)" in out
    assert ("1/64 sub-pixels" in out) == (sub == 64.0)
    # the format fixes units and direction: contradicting them is refused
    assert_fails([f], tmp_path, capsys, "--units", "m", naming=f, says="contradicts")
    assert_fails([f], tmp_path, capsys, "--direction", "world-to-camera", naming=f, says="contradicts")


def test_bench_rig_writes_a_qualisys_file_the_import_reads_back(tmp_path, capsys):
    """scripts/bench_rig.py encode --qualisys (the README's made recording) hands the rig over as a
    .qca.txt; mocap-import-calib reads it back to the same calibration, distortion and skew included."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_rig", Path(__file__).resolve().parents[1] / "scripts" / "bench_rig.py")
    bench_rig = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_rig)
    cams = rig()
    bench_rig.write_qualisys(tmp_path / "session.qca.txt", cams)
    got, out = convert([tmp_path / "session.qca.txt"], tmp_path, capsys, "--names", ",".join(c.name for c in cams))
    assert_same(got, cams, tol=1e-9)
    assert "1/64 sub-pixels" in out


# ----------------------------------------------------------------- anipose
def write_anipose(path, cams, scale=1000.0):
    mm = [CameraCalibration(c.name, c.size, c.matrix, c.distortions, c.rotation, [v * scale for v in c.translation]) for c in cams]
    write_calibration(path, mm, metadata={"adjusted": False, "error": 0.3})
    return path


def test_anipose_mm(tmp_path, capsys):
    cams = rig()
    f = write_anipose(tmp_path / "calibration.toml", cams)
    got, out = convert([f], tmp_path, capsys, "--units", "mm")
    assert_same(got, cams)
    assert "translation in mm -> m (as given)" in out
    got, out = convert([f], tmp_path, capsys)  # auto decides the same
    assert_same(got, cams)
    assert "translation in mm -> m (auto" in out
    # the same file read as metres puts the cameras kilometres apart: refused
    assert_fails([f], tmp_path, capsys, "--units", "m", naming=f, says="contradict")
    # our own calibration.toml (metres) reads back unchanged
    g = write_anipose(tmp_path / "metres.toml", cams, scale=1.0)
    got, out = convert([g], tmp_path, capsys)
    assert_same(got, cams)


# ----------------------------------------------------------------- bad input
def test_bad_rotation(tmp_path, capsys):
    cams = rig()
    R = R_of(cams[1]) * 1.1
    files = [write_bouguet(tmp_path / f"c{i}.cal", c, rvec=False, R=R if i == 1 else None) for i, c in enumerate(cams)]
    assert_fails(files, tmp_path, capsys, naming=files[1], says="not orthonormal")
    refl = R_of(cams[1]) @ np.diag([1.0, 1.0, -1.0])
    files[1] = write_bouguet(tmp_path / "c1.cal", cams[1], rvec=False, R=refl)
    assert_fails(files, tmp_path, capsys, naming=files[1], says="determinant")
    # a Rodrigues vector that contradicts the matrix
    f = write_bouguet(tmp_path / "c1.cal", cams[1], R=R_of(cams[2]))
    assert_fails([files[0], f], tmp_path, capsys, naming=f, says="disagree")
    # a non-orthonormal camera of a Qualisys file: named by file and camera
    q = write_qca(tmp_path / "bad.qca.txt", cams)
    q.write_text(re.sub(r'r11="[^"]*"', 'r11="1.5"', q.read_text(), count=1))
    line = assert_fails([q], tmp_path, capsys, naming=q, says="not orthonormal")
    assert "camera cam1" in line


def test_missing_keys(tmp_path, capsys):
    cams = rig()
    f = tmp_path / "cam.yml"
    fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", np.asarray(cams[0].matrix))
    fs.write("R", R_of(cams[0]))
    fs.write("T", np.asarray(cams[0].translation))
    fs.release()
    assert_fails([f], tmp_path, capsys, naming=f, says="missing distortion")
    g = tmp_path / "calibration.toml"
    g.write_text('[cam1]\nname = "cam1"\nsize = [640.0, 480.0]\nmatrix = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]\n'
                 'distortions = [0.0, 0.0, 0.0, 0.0]\nrotation = [0.0, 0.0, 0.0]\n')
    assert_fails([g], tmp_path, capsys, naming=g, says="missing key 'translation'")
    q = write_qca(tmp_path / "rig.qca.txt", cams)
    q.write_text(q.read_text().replace(' focalLengthU=', ' focalLengthX=', 1))
    assert_fails([q], tmp_path, capsys, naming=q, says="focalLengthU")


def test_nan(tmp_path, capsys):
    cams = rig()
    f = write_bouguet(tmp_path / "c0.cal", cams[0])
    vals = f.read_text().split()
    vals[20] = "nan"
    f.write_text("\n".join(vals))
    assert_fails([f], tmp_path, capsys, naming=f, says="not finite")
    g = write_anipose(tmp_path / "calibration.toml", cams)
    g.write_text(re.sub(r"translation = \[[^,]*,", "translation = [nan,", g.read_text(), count=1))
    assert_fails([g], tmp_path, capsys, naming=g, says="not finite")
    q = write_qca(tmp_path / "rig.qca.txt", cams)
    q.write_text(q.read_text().replace(' y="', ' y="nan" yy="', 1))
    assert_fails([q], tmp_path, capsys, naming=q, says="not finite")


def test_unreadable(tmp_path, capsys):
    q = tmp_path / "broken.qca.txt"
    q.write_text('<?xml version="1.0"?>\n<calibration><cameras><camera serial="1">\n<transform x="1"\n')
    assert_fails([q], tmp_path, capsys, naming=q, says="unreadable XML")
    y = tmp_path / "broken.yml"
    y.write_text("%YAML:1.0\ncamera_matrix: [1, 2\n")
    assert_fails([y], tmp_path, capsys, naming=y, says="unreadable")
    x = tmp_path / "broken.xml"
    x.write_text('<?xml version="1.0"?>\n<opencv_storage>\n<K type_id="opencv-matrix"><rows>3</rows>\n')
    assert_fails([x], tmp_path, capsys, naming=x, says="unreadable")
    assert_fails([tmp_path / "absent.cal"], tmp_path, capsys, naming="absent.cal", says="not found")
    c = tmp_path / "short.cal"
    c.write_text("1 2 3\n")
    assert_fails([c], tmp_path, capsys, naming=c, says="expected 25 numbers")


def test_contradictions(tmp_path, capsys):
    cams = rig()
    f = write_anipose(tmp_path / "calibration.toml", cams)
    assert_fails([f], tmp_path, capsys, "--size", "1280,720", naming=f, says="contradicts")
    assert_fails([f], tmp_path, capsys, "--names", "a,b", naming=f, says="--names gives 2 names for 4 cameras")
    # a principal point outside the assumed 640x480 image: asks for --size
    big = [CameraCalibration(c.name, (1920.0, 1080.0), [[1200.0, 0.0, 960.0], [0.0, 1200.0, 540.0], [0.0, 0.0, 1.0]],
                             c.distortions, c.rotation, c.translation) for c in cams]
    files = [write_bouguet(tmp_path / f"b{i}.cal", c) for i, c in enumerate(big)]
    assert_fails(files, tmp_path, capsys, naming=files[0], says="give --size")
    got, _ = convert(files, tmp_path, capsys, "--size", "1920,1080")
    assert_same(got, big)
    # units that cannot be told apart
    g = write_anipose(tmp_path / "small.toml", cams, scale=12.0)
    assert_fails([g], tmp_path, capsys, naming=g, says="give --units")
    code, _, err = run([f, "--out", tmp_path / "o.toml", "--size", "12"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1


def test_module_entry_point(tmp_path):
    """``python -m mocap_torch.importers.cli``: one line and exit 2 on error, no traceback."""
    bad = tmp_path / "bad.cal"
    bad.write_text("not a calibration\n")
    p = subprocess.run(
        [sys.executable, "-m", "mocap_torch.importers.cli", str(bad), "--out", str(tmp_path / "o.toml")],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"mocap-import-calib: {bad}: value 1 'not' is not a number (expected a Bouguet .cal file)"]
