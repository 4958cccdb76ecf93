import logging

import cv2
import numpy as np
import pytest
import tomli_w

from skintrack.camera import Camera
from skintrack.camera.calibration import (
    read_calibration,
    read_easymocap_calibration,
    read_easymocap_names,
    read_json_calibration,
    read_toml_calibration,
    write_calibration,
    write_easymocap_calibration,
    write_json_calibration,
    write_toml_calibration,
)
from skintrack.errors import InputError
from skintrack.geometry import so3
from tests.conftest import shared_path
from tests.tolerances import CALIB_ATOL


def random_cameras(rng, n=3, dists=(np.zeros(5), np.array([-0.2, 0.05, 1e-3, -1e-3]), np.arange(1, 9) * 1e-2)):
    cams = []
    for i in range(n):
        M = np.eye(4)
        M[:3, :3] = so3.exp(rng.normal(size=3))
        M[:3, 3] = rng.uniform(-4, 4, size=3)
        K = np.array([[800 + 300 * rng.random(), 0.0, 500 + rng.random()], [0, 800 + 300 * rng.random(), 380.0], [0, 0, 1]])
        cams.append(Camera(f"{i + 1:02d}", 1034 + i, 778 - i, K, dists[i % len(dists)], M))
    return tuple(cams)


def assert_same(a, b, atol=CALIB_ATOL):
    assert len(a) == len(b)
    for ca, cb in zip(a, b):
        assert ca.name == cb.name and (ca.width, ca.height) == (cb.width, cb.height)
        assert np.allclose(ca.K, cb.K, atol=atol, rtol=0)
        da = ca.dist if ca.dist.size else np.zeros(5)
        db = cb.dist if cb.dist.size else np.zeros(5)
        assert np.allclose(da, db, atol=atol, rtol=0)
        assert np.allclose(ca.cam_from_world, cb.cam_from_world, atol=atol, rtol=0)


def test_easymocap_round_trip(rng, tmp_path):
    cams = random_cameras(rng)
    intri, extri = write_easymocap_calibration(tmp_path, cams)
    assert_same(read_easymocap_calibration(intri, extri), cams)
    assert read_easymocap_names(intri) == [c.name for c in cams]
    # Both rotation forms are written, as EasyMocap does, and OpenCV reads them back.
    fs = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_READ)
    for c in cams:
        assert np.allclose(fs.getNode(f"Rot_{c.name}").mat(), c.R, atol=CALIB_ATOL)
        assert np.allclose(cv2.Rodrigues(fs.getNode(f"R_{c.name}").mat())[0], c.R, atol=CALIB_ATOL)
        assert np.allclose(fs.getNode(f"T_{c.name}").mat().ravel(), c.T, atol=CALIB_ATOL)
    fs.release()


def _write_yml(path, entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for n in entries["names"]:
        fs.write("", n)
    fs.endWriteStruct()
    for k, v in entries.items():
        if k != "names":
            fs.write(k, v)
    fs.release()


def test_easymocap_rodrigues_only_and_sizes_from_elsewhere(rng, tmp_path):
    cam = random_cameras(rng, 1)[0]
    _write_yml(tmp_path / "intri.yml", {"names": ["01"], "K_01": cam.K, "dist_01": cam.dist.reshape(5, 1).copy()})
    _write_yml(tmp_path / "extri.yml", {"names": ["01"], "R_01": so3.log(cam.R).reshape(3, 1), "T_01": cam.T.reshape(3, 1)})
    with pytest.raises(InputError, match="no image size for camera 01"):
        read_calibration(tmp_path)
    (got,) = read_calibration(tmp_path, image_sizes={"01": (cam.width, cam.height)})
    assert_same((got,), (cam,))


def test_easymocap_errors(rng, tmp_path):
    cam = random_cameras(rng, 1)[0]
    _write_yml(tmp_path / "intri.yml", {"names": ["01", "02"], "K_01": cam.K, "H_01": 10, "W_01": 10})
    _write_yml(tmp_path / "extri.yml", {"names": ["01"], "Rot_01": cam.R, "T_01": cam.T.reshape(3, 1)})
    with pytest.raises(InputError, match="cameras 02 of intri.yml are not in 'names'") as e:
        read_calibration(tmp_path / "intri.yml")
    assert "extri.yml" in str(e.value) and "\n" not in str(e.value)
    _write_yml(tmp_path / "extri.yml", {"names": ["01", "02"], "Rot_01": cam.R * 2, "T_01": cam.T.reshape(3, 1)})
    _write_yml(tmp_path / "intri.yml", {"names": ["01"], "K_01": cam.K, "H_01": 10, "W_01": 10})
    with pytest.raises(InputError, match="not orthonormal"):
        read_calibration(tmp_path / "extri.yml")
    (tmp_path / "intri.yml").write_text("not: [yaml")
    with pytest.raises(InputError, match="intri.yml"):
        read_calibration(tmp_path)
    with pytest.raises(InputError, match="does not exist"):
        read_calibration(tmp_path / "nothing" / "intri.yml")


@pytest.mark.parametrize("edit, match", [
    # Without its cols line OpenCV's FileStorage corrupted the heap (malloc(): invalid size, exit 134).
    (lambda t: t.replace("   cols: 3\n", "", 1), "'K_01' is not an OpenCV matrix"),
    (lambda t: t.replace("   rows: 3\n", "   rows: 300000\n", 1), "larger than a calibration matrix"),
    (lambda t: t.replace("   rows: 3\n", "   rows: 2\n", 1), "data must list rows x cols = 6 numbers"),
    (lambda t: t.replace("dt: d\n   data: [ ", "dt: d\n   data: [ x, ", 1), "'K_01'"),
    (lambda t: t.replace("H_01: 10", "H_01: " + "9" * 40, 1), "'H_01' is out of range"),
])
def test_easymocap_files_are_parsed_without_opencv(rng, tmp_path, edit, match):
    """skintrack reads FileStorage YAML itself (writing still goes through OpenCV)."""
    import subprocess
    import sys

    cam = random_cameras(rng, 1)[0]
    _write_yml(tmp_path / "intri.yml", {"names": ["01"], "K_01": cam.K, "H_01": 10, "W_01": 10})
    _write_yml(tmp_path / "extri.yml", {"names": ["01"], "Rot_01": cam.R, "T_01": cam.T.reshape(3, 1)})
    intri = tmp_path / "intri.yml"
    intri.write_text(edit(intri.read_text()))
    # In a child process: a heap corruption would kill it (exit 134) rather than the test run.
    code = ("import sys; from skintrack.camera.calibration import read_calibration; from skintrack.errors import InputError\n"
            "try:\n    read_calibration(sys.argv[1])\nexcept InputError as e:\n    print(e)\n")
    run = subprocess.run([sys.executable, "-c", code, str(intri)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-500:]
    assert match in run.stdout and run.stdout.count("\n") == 1, run.stdout


@pytest.mark.parametrize("take", ["walk_131_01", "cartwheel_49_08"])
def test_reads_shared_takes(take):
    folder = shared_path("takes", take)
    names = read_easymocap_names(folder / "intri.yml")
    assert names == ["01", "02", "03", "04"]
    cams = read_calibration(folder, image_sizes={n: (1034, 778) for n in names})
    assert [c.focal[0] for c in cams] == [968.0, 968.0, 968.0, 753.0]
    # The studio: cameras above the floor (z up), looking at a point near the origin.
    for c in cams:
        assert 1.0 < c.center_world[2] < 4.0
        assert np.all(np.isfinite(c.project(np.array([[0.0, 0.0, 1.0]]))))
        uv = c.project(np.array([[0.0, 0.0, 0.9]]))[0]
        assert 0 <= uv[0] < 1034 and 0 <= uv[1] < 778


def test_toml_round_trip_metres_and_millimetres(rng, tmp_path):
    cams = random_cameras(rng)
    write_toml_calibration(tmp_path / "m.toml", cams)
    assert_same(read_toml_calibration(tmp_path / "m.toml"), cams)
    write_toml_calibration(tmp_path / "mm.toml", cams, units="mm")
    assert_same(read_calibration(tmp_path / "mm.toml"), cams)


def _anipose_file(path, cams, scale, metadata=None):
    data = {}
    for i, c in enumerate(cams):
        data[f"cam_{i}"] = {"name": c.name, "size": [float(c.width), float(c.height)], "matrix": c.K.tolist(),
                            "distortions": c.dist.tolist(), "rotation": so3.log(c.R).tolist(),
                            "translation": (c.T * scale).tolist()}
    data["metadata"] = metadata or {"adjusted": False, "error": 0.4}
    path.write_text(tomli_w.dumps(data))


def test_toml_units_detected_and_logged(rng, tmp_path, caplog):
    cams = random_cameras(rng, 3, dists=(np.zeros(5),))
    cams = tuple(c.with_cam_from_world(np.vstack([np.hstack([c.R, (c.T / np.linalg.norm(c.T) * 3.0)[:, None]]),
                                                  [0, 0, 0, 1]])) for c in cams)
    _anipose_file(tmp_path / "anipose.toml", cams, 1000.0)
    _anipose_file(tmp_path / "pose2sim.toml", cams, 1.0)
    with caplog.at_level(logging.INFO, logger="skintrack.camera.formats.toml_calibration"):
        assert_same(read_calibration(tmp_path / "anipose.toml"), cams)
        assert "assuming millimetres" in caplog.text
        caplog.clear()
        assert_same(read_calibration(tmp_path / "pose2sim.toml"), cams)
        assert "assuming metres" in caplog.text
    # Declared units win over detection; an explicit argument wins over both.
    _anipose_file(tmp_path / "declared.toml", cams, 1000.0, {"units": "mm"})
    assert_same(read_toml_calibration(tmp_path / "declared.toml"), cams)
    scaled = read_toml_calibration(tmp_path / "declared.toml", units="m")
    assert np.allclose(scaled[0].T, cams[0].T * 1000.0)


def test_toml_errors(rng, tmp_path):
    cams = random_cameras(rng, 1)
    _anipose_file(tmp_path / "c.toml", cams, 1.0)
    text = (tmp_path / "c.toml").read_text()
    (tmp_path / "bad.toml").write_text(text.replace("matrix", "matrx"))
    with pytest.raises(InputError, match=r"\[cam_0\]: missing 'matrix'"):
        read_calibration(tmp_path / "bad.toml")
    (tmp_path / "fish.toml").write_text(text.replace("[cam_0]", "[cam_0]\nfisheye = true"))
    with pytest.raises(InputError, match="fisheye"):
        read_calibration(tmp_path / "fish.toml")
    (tmp_path / "broken.toml").write_text("[cam_0\n")
    with pytest.raises(InputError, match="not valid TOML"):
        read_calibration(tmp_path / "broken.toml")
    _anipose_file(tmp_path / "units.toml", cams, 1.0, {"units": "furlong"})
    with pytest.raises(InputError, match="units"):
        read_calibration(tmp_path / "units.toml")


def test_json_round_trip_and_errors(rng, tmp_path):
    cams = random_cameras(rng)
    write_calibration(tmp_path / "calib.json", cams)
    back = read_json_calibration(tmp_path / "calib.json")
    assert_same(back, cams, atol=1e-15)
    (tmp_path / "other.json").write_text('{"format": "something"}')
    with pytest.raises(InputError, match="not a skintrack calibration"):
        read_calibration(tmp_path / "other.json")
    write_json_calibration(tmp_path / "dup.json", cams[:1])
    text = (tmp_path / "dup.json").read_text().replace('"K"', '"k"')
    (tmp_path / "dup.json").write_text(text)
    with pytest.raises(InputError, match="missing K"):
        read_calibration(tmp_path / "dup.json")


def test_write_calibration_dispatch(rng, tmp_path):
    cams = random_cameras(rng, 2)
    for target in ["calib.toml", "calib.json", "easy"]:
        out = write_calibration(tmp_path / target, cams)
        assert_same(read_calibration(out), cams)
    with pytest.raises(InputError, match="unknown calibration format"):
        write_calibration(tmp_path / "calib.txt", cams)
    with pytest.raises(InputError, match="duplicate camera names"):
        write_calibration(tmp_path / "d.json", cams[:1] * 2)
