"""Principal points refined from keypoints seen in every view (`skintrack.camera.refine`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.camera.refine import (OFFSETS_FILE, PrincipalPointRefinement, RefineConfig, read_offsets,
                                     refine_principal_points, shifted_cameras, write_offsets)
from skintrack.errors import InputError


def _cameras(n: int = 4) -> tuple[Camera, ...]:
    """n cameras 3.5 m around the origin at 1.6 m, looking at it, 720 x 1280, f = 1100 px."""
    out = []
    for i in range(n):
        angle = 2 * np.pi * i / n + 0.3
        centre = np.array([3.5 * np.cos(angle), 3.5 * np.sin(angle), 1.6])
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        M = np.eye(4)
        M[:3, :3] = np.stack([x, np.cross(z, x), z])
        M[:3, 3] = -M[:3, :3] @ centre
        K = np.array([[1100.0, 0, 359.5], [0, 1100.0, 639.5], [0, 0, 1]])
        out.append(Camera(f"c{i}", 720, 1280, K, np.zeros(5), M))
    return tuple(out)


def _observations(cameras, true_offsets, rng, frames=10, keypoints=14, noise_px=1.0):
    """Keypoints of a body-sized cloud moving over `frames`, seen by cameras whose images are shifted by
    `true_offsets` (C, 2), with Gaussian noise: (F, C, K, 2) and confidences (F, C, K)."""
    seen = shifted_cameras(cameras, true_offsets)
    body = rng.normal(0, [0.2, 0.2, 0.45], size=(keypoints, 3)) + [0, 0, 1.0]
    uv = np.zeros((frames, len(cameras), keypoints, 2))
    for f in range(frames):
        points = body + [0.05 * f, 0.0, 0.0]
        for k, cam in enumerate(seen):
            uv[f, k] = cam.project(points) + rng.normal(0, noise_px, size=(keypoints, 2))
    return uv, np.full(uv.shape[:3], 0.95)


def _gauge_free(cameras, offsets, centre=np.array([0.2, 0.0, 1.0])):
    """offsets (C, 2) less what a translation of the scene explains (the part the views can tell)."""
    J = np.concatenate([c.project_with_jacobian(centre[None])[1][0] for c in cameras])
    t, *_ = np.linalg.lstsq(J, offsets.reshape(-1), rcond=None)
    return offsets - (J @ t).reshape(-1, 2)


def test_a_shifted_camera_is_found_and_the_views_agree_again(rng):
    cams = _cameras()
    true = np.array([[9.0, -2.0], [0.0, 0.0], [-6.0, 7.0], [0.0, 0.0]])
    uv, conf = _observations(cams, true, rng)
    ref = refine_principal_points(cams, uv, conf)
    assert ref.applied
    assert ref.median_before_px > 3.0 and ref.median_after_px < 1.6  # the noise alone: about 1.2 px
    # The offsets are known up to what a translation of the whole scene would do in every view.
    np.testing.assert_allclose(_gauge_free(cams, ref.offsets_px), _gauge_free(cams, true), atol=0.8)
    assert np.array_equal(ref.points, np.full(4, uv.shape[0] * uv.shape[2]))


def test_agreeing_views_keep_their_calibration(rng):
    cams = _cameras()
    uv, conf = _observations(cams, np.zeros((4, 2)), rng)
    ref = refine_principal_points(cams, uv, conf)
    assert not ref.applied and np.array_equal(ref.offsets_px, np.zeros((4, 2)))
    assert np.all(np.linalg.norm(ref.found_px, axis=1) < RefineConfig().min_offset_px)


def test_low_confidence_and_missing_keypoints_are_left_out(rng):
    cams = _cameras()
    true = np.array([[8.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    uv, conf = _observations(cams, true, rng)
    bad = rng.random(conf.shape) < 0.3
    uv[bad] += rng.normal(0, 80.0, size=(int(bad.sum()), 2))  # wild detections, flagged unsure
    conf[bad] = 0.2
    uv[0, 1] = np.nan
    ref = refine_principal_points(cams, uv, conf)
    assert ref.applied and ref.median_after_px < 1.6
    np.testing.assert_allclose(_gauge_free(cams, ref.offsets_px), _gauge_free(cams, true), atol=0.8)


def test_bad_shapes_are_input_errors():
    cams = _cameras()
    with pytest.raises(InputError, match="needs keypoints"):
        refine_principal_points(cams, np.zeros((3, 2, 5, 2)), np.zeros((3, 2, 5)))


def test_the_offsets_file_round_trips_in_the_files_pixels(tmp_path):
    ref = PrincipalPointRefinement(np.array([[3.0, -1.5], [0.0, 2.0]]), np.array([[3.0, -1.5], [0.0, 2.0]]),
                                   8.0, 3.0, np.array([8.0, 8.0]), np.array([3.0, 3.0]), np.array([50, 40]), True)
    path = tmp_path / OFFSETS_FILE
    write_offsets(path, ["a", "b"], [0.5, 0.5], ref, range(10))  # tracked at half the files' size
    assert read_offsets(path).offsets_px == {"a": (6.0, -3.0), "b": (0.0, 4.0)}
    assert read_offsets(path).frames == tuple(range(10)) and read_offsets(path).step == 1
    data = json.loads(path.read_text())
    data["applied"] = False
    path.write_text(json.dumps(data))
    assert read_offsets(path).offsets_px == {}
    path.write_text("{not json")
    with pytest.raises(InputError, match="not a camera offsets file"):
        read_offsets(path)


def test_a_shifted_camera_moves_its_projections():
    cam = _cameras(1)[0]
    points = np.array([[0.1, 0.2, 1.0], [-0.3, 0.1, 1.5]])
    np.testing.assert_allclose(cam.shifted(2.5, -4.0).project(points), cam.project(points) + [2.5, -4.0], atol=1e-9)
