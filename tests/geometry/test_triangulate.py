"""Triangulation: project then triangulate gives the points back; a wrong view is dropped."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.geometry.triangulate import nearest_to_rays, triangulate_robust
from tests.take.synthetic import cameras


def _distorted(cams):
    dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    return [Camera(c.name, c.width, c.height, c.K, dist, c.cam_from_world) for c in cams]


def test_project_then_triangulate_is_the_identity(rng):
    cams = _distorted(cameras(4))
    points = rng.uniform(-0.5, 0.5, (50, 3))
    uv = np.stack([c.project(points) for c in cams], axis=1)
    got = triangulate_robust(cams, uv, np.ones((50, 4)))
    np.testing.assert_allclose(got.points_world, points, atol=1e-8)
    assert got.used.all() and np.nanmax(got.reprojection_px) < 1e-6


def test_a_wrong_view_is_dropped_and_a_point_seen_once_is_nan(rng):
    cams = cameras(4)
    points = rng.uniform(-0.3, 0.3, (20, 3))
    uv = np.stack([c.project(points) for c in cams], axis=1)
    uv[:10, 2] += [15.0, -10.0]  # camera 3 saw something else for the first 10 points (64 x 48 px images)
    weights = np.ones((20, 4))
    weights[15, :3] = 0.0  # point 15 is seen by camera 4 alone
    got = triangulate_robust(cams, uv + rng.normal(0, 0.05, uv.shape), weights, max_error_px=2.0)
    assert not got.used[:10, 2].any() and got.used[10:15].all()
    ok = np.arange(20) != 15
    np.testing.assert_allclose(got.points_world[ok], points[ok], atol=0.02)
    assert np.isnan(got.points_world[15]).all() and np.isnan(got.reprojection_px[15])
    assert np.all(got.reprojection_px[ok] < 2.0)


def test_nearest_to_rays_weights_and_parallel_rays():
    origins = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    directions = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])  # parallel: no point
    assert np.isnan(nearest_to_rays(origins, directions, np.ones((1, 2)))).all()
    directions = np.array([[[0.0, 0.0, 1.0], [-1.0, 0.0, 1.0]]])
    np.testing.assert_allclose(nearest_to_rays(origins, directions, np.ones((1, 2))), [[0.0, 0.0, 1.0]], atol=1e-12)


def test_bad_shapes():
    with pytest.raises(InputError, match="uv \\(N, C, 2\\)"):
        triangulate_robust(cameras(2), np.zeros((3, 2)), np.ones((3, 2)))
