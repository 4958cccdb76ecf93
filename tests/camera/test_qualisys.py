"""Qualisys .qca.txt calibrations, read with Pose2Sim's conventions."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.camera.calibration import read_calibration
from skintrack.camera.formats.qualisys import natural_key, read_qualisys_calibration
from skintrack.errors import InputError
from tests.conftest import shared_path
from tests.take.synthetic import cameras

_FLIP = np.diag([1.0, -1.0, -1.0])


def qca_text(cams, fov_left: int = 0, fov_top: int = 0, dist64=(-0.05, 0.14, 0.0006, 0.0007)) -> str:
    """A .qca.txt for `cams` as QTM writes it: sensor units of 1/64 px, centres in mm, M = flip R."""
    parts = ["<?xml version='1.0' encoding='ASCII'?>\n<calibration type=\"regular\">\n  <cameras>\n"]
    for c in cams:
        M = _FLIP @ c.R
        centre = c.center_world * 1000.0
        rot = " ".join(f'r{i + 1}{j + 1}="{float(M[i, j])!r}"' for i in range(3) for j in range(3))
        k = c.K
        parts.append(
            f'    <camera active="1" avg-residual="0.4" model="none" serial="{c.name}">\n'
            f'      <fov_video bottom="{fov_top + c.height - 1}" left="{fov_left}" '
            f'right="{fov_left + c.width - 1}" top="{fov_top}"/>\n'
            f'      <transform {rot} x="{float(centre[0])!r}" y="{float(centre[1])!r}" z="{float(centre[2])!r}"/>\n'
            f'      <intrinsic centerPointU="{float((k[0, 2] + fov_left) * 64)!r}" '
            f'centerPointV="{float((k[1, 2] + fov_top) * 64)!r}" '
            f'focalLengthU="{float(k[0, 0] * 64)!r}" focalLengthV="{float(k[1, 1] * 64)!r}" '
            f'radialDistortion1="{dist64[0]}" radialDistortion2="{dist64[1]}" radialDistortion3="0" '
            f'tangentalDistortion1="{dist64[2]}" tangentalDistortion2="{dist64[3]}" skew="0"/>\n'
            "    </camera>\n"
        )
    parts.append("  </cameras>\n</calibration>\n")
    return "".join(parts)


def test_round_trip_of_the_conventions(tmp_path):
    cams = cameras(3)
    path = tmp_path / "Calib.qca.txt"
    path.write_text(qca_text(cams, fov_left=16, fov_top=8))
    got = read_calibration(path)
    assert [c.name for c in got] == ["01", "02", "03"]
    for want, have in zip(cams, got):
        assert (have.width, have.height) == (want.width, want.height)
        np.testing.assert_allclose(have.K, want.K, atol=1e-9)
        np.testing.assert_allclose(have.cam_from_world, want.cam_from_world, atol=1e-9)
        np.testing.assert_allclose(have.dist, np.array([-0.05, 0.14, 0.0006, 0.0007]) / 64.0)
        # The subject at the origin is in front of every camera and projects near the image centre.
        assert have.to_cam(np.zeros((1, 3)))[0, 2] > 0


def test_binning_halves_the_image_and_intrinsics(tmp_path):
    cams = cameras(2, width=64, height=48)
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text(cams))
    full, half = read_qualisys_calibration(path), read_qualisys_calibration(path, binning=2)
    assert (half[0].width, half[0].height) == (32, 24)
    np.testing.assert_allclose(half[0].K[:2], full[0].K[:2] / 2.0)


def test_cameras_come_in_natural_order(tmp_path):
    cams = [c for c in cameras(3)]
    renamed = [type(c)(n, c.width, c.height, c.K, c.dist, c.cam_from_world)
               for c, n in zip(cams, ("cam10", "cam2", "cam1"))]
    path = tmp_path / "c.qca.txt"
    path.write_text(qca_text(renamed))
    assert [c.name for c in read_qualisys_calibration(path)] == ["cam1", "cam2", "cam10"]
    assert sorted(["cam10", "cam2", "Cam1"], key=natural_key) == ["Cam1", "cam2", "cam10"]


@pytest.mark.parametrize("edit, match", [
    (lambda t: t.replace('focalLengthU="', 'focalLengthX="'), "has no 'focalLengthU'"),
    (lambda t: t.replace('x="', 'x="abc', 1), "is not a number"),
    (lambda t: t.replace('r11="', 'r11="3', 1), "not orthonormal"),
    (lambda t: t.replace("<cameras>", "<cams>").replace("</cameras>", "</cams>"), "no <cameras>"),
    (lambda t: t[: len(t) // 2], "not valid XML"),
    (lambda t: t.replace('x="', 'x="inf" q="', 1), "not finite"),
    (lambda t: t.replace('right="', 'right="-', 1), "image size"),
])
def test_bad_files_give_one_line_errors(tmp_path, edit, match):
    path = tmp_path / "c.qca.txt"
    path.write_text(edit(qca_text(cameras(2))))
    with pytest.raises(InputError, match=match) as e:
        read_qualisys_calibration(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


def test_the_shared_pose2sim_calibration():
    """The values the shared take's README gives for Pose2Sim's reading of its calibration."""
    path = shared_path("real", "pose2sim_single", "calibration", "Calib.qca.txt")
    cams = read_calibration(path)
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"]
    assert all((c.width, c.height) == (1088, 1920) for c in cams)
    np.testing.assert_allclose(cams[0].K[:2, 2], [533.0, 948.1], atol=0.05)
    assert all(1673 < f < 1682.5 for c in cams for f in c.focal)
    centres = [[1.46, -1.91, 1.90], [2.58, 0.71, 1.69], [-3.22, 2.23, 2.09], [-3.76, -1.42, 1.88]]
    np.testing.assert_allclose([c.center_world for c in cams], centres, atol=0.006)
    # The treadmill (z = 0, x in [-1.4, -0.7]) is in front of every camera and inside its image.
    for c in cams:
        uv = c.project(np.array([[-1.4, 0.0, 0.0], [-0.7, 0.0, 0.0]]))
        assert np.all(c.to_cam(np.array([[-1.0, 0.0, 0.0]]))[:, 2] > 2.0)
        assert np.all((uv >= 0) & (uv < [c.width, c.height]))
