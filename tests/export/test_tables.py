"""CSV and TRC exports, read back with the csv module and a TRC reader written here."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from skintrack.export.axes import yup_from_world
from skintrack.export.tables import write_csv, write_trc
from tests.export.kinematic_chain import chain_model, make_motion, smooth_theta, world_from_model_zup


def read_trc(path) -> dict:
    """A TRC reader (OpenSim PathFileType 4), written from the format's description."""
    lines = path.read_text().split("\n")
    assert lines[0].split("\t")[0] == "PathFileType" and lines[0].split("\t")[1] == "4"
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    meta = dict(zip(keys, values))
    names = [c for c in lines[3].split("\t")[2:] if c]
    coords = lines[4].split("\t")[2:]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    frames = np.array([int(r[0]) for r in rows])
    times = np.array([float(r[1]) for r in rows])
    data = np.array([[float(x) for x in r[2:]] for r in rows]).reshape(len(rows), len(names), 3)
    return {"meta": meta, "names": names, "coords": coords, "frames": frames, "times": times, "data": data}


def _motion(tmp_path, n=12, fps=30.0):
    rng = np.random.default_rng(31)
    model = chain_model(rng)
    return make_motion(model, smooth_theta(rng, n, len(model.dof_names)), world_from_model_zup(rng), fps,
                       tmp_path / "motion.npz")


def test_csv_round_trip(tmp_path):
    motion = _motion(tmp_path)
    path = write_csv(tmp_path / "joints.csv", motion)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:2] == ["frame", "time"]
    assert header[2:5] == ["root_x", "root_y", "root_z"]
    assert len(header) == 2 + 3 * len(motion.bone_names)
    data = np.array(rows[1:], dtype=np.float64)
    assert np.array_equal(data[:, 0], np.arange(12))
    assert np.allclose(data[:, 1], np.arange(12) / 30.0, atol=1e-6)
    assert np.allclose(data[:, 2:].reshape(12, -1, 3), motion.bone_heads_world, atol=1e-6)


def test_trc_round_trip(tmp_path):
    motion = _motion(tmp_path, n=9, fps=21.0)
    path = write_trc(tmp_path / "joints.trc", motion)
    trc = read_trc(path)
    meta = trc["meta"]
    assert meta["Units"] == "mm"
    assert float(meta["DataRate"]) == 21.0 and float(meta["CameraRate"]) == 21.0
    assert int(meta["NumFrames"]) == 9 and int(meta["NumMarkers"]) == len(motion.bone_names)
    assert int(meta["OrigDataStartFrame"]) == 1
    assert trc["names"] == list(motion.bone_names)
    assert trc["coords"][:3] == ["X1", "Y1", "Z1"]
    assert np.array_equal(trc["frames"], np.arange(1, 10))
    assert np.allclose(trc["times"], np.arange(9) / 21.0, atol=1e-6)
    expected_mm = motion.bone_heads_world @ yup_from_world("z")[:3, :3].T * 1000.0
    assert np.allclose(trc["data"], expected_mm, atol=1e-3)
    # Y is up: the world's z (height) is the file's Y.
    assert np.allclose(trc["data"][..., 1], motion.bone_heads_world[..., 2] * 1000.0, atol=1e-3)


@pytest.mark.filterwarnings("ignore:No analog data")
def test_c3d_read_back_by_the_c3d_package_equals_joints_csv(tmp_path):
    """Written with the `c3d` package and read back with its own Reader: labels, rate, units and every
    point equal joints.csv within 0.1 mm."""
    c3d = pytest.importorskip("c3d", reason="the c3d package (the 'c3d' extra) is not installed")
    from skintrack.export import export_motion

    motion = _motion(tmp_path, n=11, fps=21.0)
    path = export_motion(tmp_path, "c3d", motion=motion)
    assert path == tmp_path / "joints.c3d"
    csv_path = write_csv(tmp_path / "joints.csv", motion)
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    from_csv = np.array(rows[1:], dtype=np.float64)[:, 2:].reshape(11, -1, 3) * 1000.0
    with open(path, "rb") as handle:
        reader = c3d.Reader(handle)
        labels = [str(x).strip() for x in reader.point_labels]
        assert labels == list(motion.bone_names)
        assert reader.point_rate == 21.0 and reader.get("POINT:UNITS").string_value.strip() == "mm"
        assert reader.first_frame == 1 and reader.last_frame == 11
        points = np.stack([p[:, :3] for _, p, _ in reader.read_frames()])
    assert points.shape == from_csv.shape
    assert np.max(np.abs(points - from_csv)) < 0.1  # mm


def test_c3d_labels_are_short_and_unique():
    from skintrack.export.c3d_export import MAX_LABEL, c3d_labels

    labels = c3d_labels(["a" * 40, "a" * 40 + "b", "short"])
    assert labels[2] == "short" and len(set(labels)) == 3 and all(len(x) <= MAX_LABEL for x in labels)


def test_trc_in_metres_for_pose2sim(tmp_path):
    motion = _motion(tmp_path, n=5, fps=30.0)
    mm = read_trc(write_trc(tmp_path / "mm.trc", motion))
    m = read_trc(write_trc(tmp_path / "m.trc", motion, units="m"))
    assert m["meta"]["Units"] == "m" and mm["meta"]["Units"] == "mm"
    assert np.allclose(m["data"] * 1000.0, mm["data"], atol=1e-3)
    from skintrack.errors import InputError

    with pytest.raises(InputError, match="TRC units"):
        write_trc(tmp_path / "x.trc", motion, units="cm")
