"""Pose2Sim project folders open as takes: a calibration/ folder (.toml or Qualisys .qca.txt) and videos/."""

from __future__ import annotations

import logging
import shutil

import numpy as np
import pytest
import tomli_w

from skintrack.camera.calibration import write_toml_calibration
from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.take import open_take
from skintrack.take.take import fit_image_size, padding_bars
from tests.camera.test_qualisys import qca_text
from tests.conftest import shared_path
from tests.take.synthetic import cameras, decoded_frame, make_take


def pose2sim_project(root, calibration: str = "qca", n_cameras: int = 2, n_frames: int = 5):
    """An EasyMocap take turned into a Pose2Sim project: calibration/ instead of intri/extri.yml."""
    cams = make_take(root, n_cameras=n_cameras, n_frames=n_frames)
    (root / "intri.yml").unlink()
    (root / "extri.yml").unlink()
    (root / "calibration").mkdir()
    if calibration == "qca":
        (root / "calibration" / "Calib.qca.txt").write_text(qca_text(cams, dist64=(0, 0, 0, 0)))
    else:
        write_toml_calibration(root / "calibration" / "Calib.toml", cams)
    return cams


@pytest.mark.parametrize("calibration", ["qca", "toml"])
def test_pose2sim_project_opens_and_streams(tmp_path, calibration):
    cams = pose2sim_project(tmp_path, calibration)
    take = open_take(tmp_path)
    assert take.camera_names == ("01", "02") and take.n_frames == 5
    for want, have in zip(cams, take.cameras):
        np.testing.assert_allclose(have.cam_from_world, want.cam_from_world, atol=1e-9)
        np.testing.assert_allclose(have.K, want.K, atol=1e-9)
    frames = list(take.frames())
    assert [decoded_frame(f.images[1], 1) for f in frames] == list(range(5))


def test_videos_not_named_after_cameras_pair_in_natural_order(tmp_path, caplog):
    pose2sim_project(tmp_path, n_cameras=2)
    videos = tmp_path / "videos"
    (videos / "01.mp4").rename(videos / "take_cam2.mp4")
    (videos / "02.mp4").rename(videos / "take_cam10.mp4")
    with caplog.at_level(logging.WARNING):
        take = open_take(tmp_path)
    assert "paired in natural order" in caplog.text
    assert [f.video.name for f in take.layout.cameras] == ["take_cam2.mp4", "take_cam10.mp4"]
    assert decoded_frame(next(iter(take.frames())).images[1], 1) == 0
    (videos / "take_cam10.mp4").unlink()
    with pytest.raises(InputError, match="1 videos in videos/ for 2 calibrated cameras"):
        open_take(tmp_path)


def test_calibration_folder_errors(tmp_path):
    pose2sim_project(tmp_path)
    shutil.copy(tmp_path / "calibration" / "Calib.qca.txt", tmp_path / "calibration" / "Other.qca.txt")
    with pytest.raises(InputError, match="2 .qca.txt calibrations"):
        open_take(tmp_path)
    for p in (tmp_path / "calibration").iterdir():
        p.unlink()
    with pytest.raises(InputError, match="no calibration in it"):
        open_take(tmp_path)
    shutil.rmtree(tmp_path / "calibration")
    with pytest.raises(InputError, match="not a take folder"):
        open_take(tmp_path)


def test_toml_tables_that_are_not_cameras_are_skipped(tmp_path):
    cams = pose2sim_project(tmp_path, "toml")
    path = tmp_path / "calibration" / "Calib.toml"
    import tomllib

    data = tomllib.loads(path.read_text())
    data["charuco"] = {"squaresX": 5, "squaresY": 7, "square_length": 0.04}
    data["checkerboard"] = {"corners_nb": [4, 7]}
    data["metadata"] = {"adjusted": False, "error": 0.0}
    path.write_text(tomli_w.dumps(data))
    assert open_take(tmp_path).camera_names == tuple(c.name for c in cams)


def test_a_video_slightly_smaller_than_its_calibration_is_resized_with_a_warning(caplog):
    cam = cameras(1, width=1088, height=1920)[0]
    with caplog.at_level(logging.WARNING):
        fitted = fit_image_size(cam, 1080, 1920, "v.mp4")
    assert "taking them as the calibrated image resized" in caplog.text
    assert (fitted.width, fitted.height) == (1080, 1920)
    sx = 1080 / 1088
    assert fitted.K[0, 0] == pytest.approx(cam.K[0, 0] * sx) and fitted.K[1, 1] == pytest.approx(cam.K[1, 1])
    assert fitted.K[0, 2] == pytest.approx((cam.K[0, 2] + 0.5) * sx - 0.5)
    # The calibrated image's edges (pixel centres at integers: -0.5 and 1087.5) land on the video's.
    edges = cam.unproject(np.array([[-0.5, 959.5], [1087.5, 959.5]]), np.array([3.0, 3.0]))
    np.testing.assert_allclose(fitted.project(edges), [[-0.5, 959.5], [1079.5, 959.5]], atol=1e-9)
    with pytest.raises(InputError, match="image size 1000x1920 differs from the calibration's 1088x1920"):
        fit_image_size(cam, 1000, 1920, "v.mp4")
    assert fit_image_size(cam, 1088, 1920, "v.mp4") is cam
    assert isinstance(fitted, Camera)


def _letterboxed(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """`image` scaled by one factor to fit `width` x `height`, centred between black bars."""
    import cv2

    s = min(width / image.shape[1], height / image.shape[0])
    w, h = int(round(image.shape[1] * s)), int(round(image.shape[0] * s))
    out = np.zeros((height, width, 3), np.uint8)
    y, x = (height - h) // 2, (width - w) // 2
    out[y:y + h, x:x + w] = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    return out


def test_a_video_with_padding_bars_is_taken_as_the_calibrated_image_fitted_between_them(caplog):
    cam = cameras(1, width=1088, height=1920)[0]
    rng = np.random.default_rng(0)
    calibrated = rng.integers(60, 200, (1920, 1088, 3), dtype=np.uint8)
    video = _letterboxed(calibrated, 1080, 1920)
    with caplog.at_level(logging.WARNING):
        fitted = fit_image_size(cam, 1080, 1920, "v.mp4", lambda: video)
    assert "centred between the dark bars" in caplog.text
    s = 1080 / 1088
    assert fitted.K[0, 0] == pytest.approx(cam.K[0, 0] * s) and fitted.K[1, 1] == pytest.approx(cam.K[1, 1] * s)
    # The calibrated image's corners land on the corners of the fitted image, 7.06 px from the top and bottom.
    pad = 0.5 * (1920 - 1920 * s)
    corners = np.array([[-0.5, -0.5], [1087.5, 1919.5]])
    rays = cam.unproject(corners, np.array([3.0, 3.0]))
    np.testing.assert_allclose(fitted.project(rays), [[-0.5, pad - 0.5], [1079.5, 1919.5 - pad]], atol=1e-9)
    # Without bars (the content reaches the top and bottom rows) the rule stays per-axis resizing.
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        stretched = fit_image_size(cam, 1080, 1920, "v.mp4", lambda: rng.integers(60, 200, (1920, 1080, 3),
                                                                                   dtype=np.uint8))
    assert "calibrated image resized" in caplog.text and stretched.K[1, 1] == pytest.approx(cam.K[1, 1])


def test_padding_bars_need_every_band_dark():
    cam = cameras(1, width=1088, height=1920)[0]
    video = _letterboxed(np.full((1920, 1088, 3), 128, np.uint8), 1080, 1920)
    assert padding_bars(video, cam)
    video[:3] = 128  # the top band half lit
    assert not padding_bars(video, cam)
    assert not padding_bars(np.zeros((1920, 1088, 3), np.uint8), cam)  # the same aspect ratio: nothing to pad


def test_the_shared_take_s_shrunk_videos_fit_their_registration():
    """cam01 and cam02 are 1080 x 1920 videos of a 1088 x 1920 calibration; the shared README registered their
    background against the calibrated images: video (u, v) = (0.9923 u' + 0.25, 0.9902 v' + 8.0) for cam01 and
    (0.9925 u' - 0.35, 0.9910 v' + 9.4) for cam02. The fit between the black bars comes within 4 px of it over
    the whole image, 3.8 px at the bottom rows (the per-axis resize: up to 10.8 px off there)."""
    root = shared_path("real", "pose2sim_single")
    take = open_take(root)
    from skintrack.camera.calibration import read_calibration
    from skintrack.take.layout import read_layout

    calibrated = {c.name: c for c in read_calibration(read_layout(root).calibration)}
    registration = {"cam01": (0.9923, 0.25, 0.9902, 8.0), "cam02": (0.9925, -0.35, 0.9910, 9.4)}
    u, v = np.meshgrid(np.linspace(0, 1087, 12), np.linspace(0, 1919, 20))
    pixels = np.column_stack([u.ravel(), v.ravel()])
    for cam in take.cameras[:2]:
        base = calibrated[cam.name]
        au, bu, av, bv = registration[cam.name]
        want = np.column_stack([au * pixels[:, 0] + bu, av * pixels[:, 1] + bv])
        have = cam.project(base.unproject(pixels, np.full(len(pixels), 3.0)))
        assert np.abs(have - want).max() < 4.0, cam.name
        resized = base.resized(1080, 1920).project(base.unproject(pixels, np.full(len(pixels), 3.0)))
        assert np.abs(resized - want).max() > 9.0


def test_the_shared_pose2sim_take_opens():
    root = shared_path("real", "pose2sim_single")
    take = open_take(root)
    assert take.camera_names == ("cam01", "cam02", "cam03", "cam04")
    assert take.n_frames == 100 and take.fps == pytest.approx(60.0)
    assert take.image_sizes == ((1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920))
    frame = next(iter(take.frames(50, 51)))  # cam02 is VP9, the others H.264
    assert [im.shape for im in frame.images] == [(1920, 1080, 3)] * 2 + [(1920, 1088, 3)] * 2
