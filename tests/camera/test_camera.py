import cv2
import numpy as np
import pytest

from skintrack.camera import Camera
from skintrack.camera import distortion
from skintrack.geometry import so3
from tests.tolerances import FD_STEP, JACOBIAN_RTOL, relative_error

#: Pixels: agreement with cv2.projectPoints (which computes in float64 too).
CV2_PIXEL_ATOL = 1e-8
#: Metres: unproject(project(X)) == X.
UNPROJECT_ATOL = 1e-9

DISTORTIONS = {
    "none": np.zeros(0),
    "4": np.array([-0.21, 0.05, 1e-3, -2e-3]),
    "5": np.array([-0.28, 0.09, -1.5e-3, 8e-4, -0.012]),
    "8": np.array([0.35, -0.1, 1e-3, 2e-3, 0.02, 0.6, -0.05, 0.01]),
}


def make_camera(rng, dist, skew=0.0):
    R = so3.exp(rng.normal(size=3))
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = rng.normal(size=3)
    K = np.array([[900.0 + 100 * rng.random(), skew, 510.0], [0.0, 880.0 + 100 * rng.random(), 390.0], [0, 0, 1]])
    return Camera("c", 1034, 778, K, dist, M)


def points_in_front(rng, cam, n=200, spread=0.45):
    """World points inside a cone of half-width `spread` (normalised units) in front of `cam`."""
    xy = rng.uniform(-spread, spread, size=(n, 2))
    z = rng.uniform(1.0, 6.0, size=n)
    p_cam = np.column_stack([xy * z[:, None], z])
    return (p_cam - cam.T) @ cam.R


@pytest.mark.parametrize("kind", DISTORTIONS)
def test_project_matches_opencv(rng, kind):
    cam = make_camera(rng, DISTORTIONS[kind])
    X = points_in_front(rng, cam)
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(X, rvec, cam.T, cam.K, cam.dist if cam.dist.size else None)
    assert np.max(np.abs(cam.project(X) - ref.reshape(-1, 2))) < CV2_PIXEL_ATOL


def test_principal_point_convention(rng):
    """A point on the optical axis lands exactly on (cx, cy): pixel centres at integer coordinates, no offset."""
    cam = make_camera(rng, DISTORTIONS["5"])
    uv = cam.project(cam.center_world[None] + 3.0 * cam.R[2][None])
    assert np.allclose(uv, cam.K[:2, 2], atol=1e-9)


@pytest.mark.parametrize("kind", DISTORTIONS)
@pytest.mark.parametrize("skew", [0.0, 1.5])
def test_jacobian_against_finite_differences(rng, kind, skew):
    cam = make_camera(rng, DISTORTIONS[kind], skew)
    X = points_in_front(rng, cam, n=50)
    # Singular-ish points: on the optical axis (r = 0), on the image axes (x = 0 or y = 0), very close.
    on_axis = cam.center_world + np.outer([0.2, 2.0], cam.R[2])
    on_x_axis = cam.center_world + 2.0 * cam.R[2] + 0.5 * cam.R[0]
    on_y_axis = cam.center_world + 2.0 * cam.R[2] - 0.7 * cam.R[1]
    X = np.vstack([X, on_axis, on_x_axis, on_y_axis])
    uv, J, z = cam.project_with_jacobian(X)
    assert np.allclose(uv, cam.project(X), atol=1e-12, rtol=0)
    assert np.allclose(z, cam.to_cam(X)[:, 2])
    numeric = np.empty_like(J)
    for k in range(3):
        d = np.zeros(3)
        d[k] = FD_STEP
        numeric[:, :, k] = (cam.project(X + d) - cam.project(X - d)) / (2 * FD_STEP)
    for i in range(X.shape[0]):
        assert relative_error(J[i], numeric[i]) < JACOBIAN_RTOL, i


def test_points_behind_camera_are_nan(rng):
    cam = make_camera(rng, DISTORTIONS["5"])
    X = np.vstack([cam.center_world - 2.0 * cam.R[2], cam.center_world, cam.center_world + 2.0 * cam.R[2]])
    uv, J, z = cam.project_with_jacobian(X)
    assert np.all(np.isnan(uv[:2])) and np.all(np.isnan(J[:2])) and np.all(np.isfinite(uv[2]))
    assert z[0] < 0 and z[1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.isnan(cam.project(X)[:2]))


@pytest.mark.parametrize("kind", DISTORTIONS)
def test_unproject_inverts_project(rng, kind):
    cam = make_camera(rng, DISTORTIONS[kind], skew=0.7)
    X = points_in_front(rng, cam, spread=0.6)
    uv, _, z = cam.project_with_jacobian(X)
    assert np.max(np.abs(cam.unproject(uv, z) - X)) < UNPROJECT_ATOL


def test_undistort_matches_opencv_within_image(rng):
    dist = DISTORTIONS["5"]
    cam = make_camera(rng, dist)
    uv = np.column_stack([rng.uniform(0, cam.width, 300), rng.uniform(0, cam.height, 300)])
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4: the iteration criteria have their own function
        ref = cv2.undistortPointsIter(uv.reshape(-1, 1, 2), cam.K, dist, None, None, criteria).reshape(-1, 2)
    else:  # OpenCV 5 folded them into undistortPoints
        ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, dist, criteria=criteria).reshape(-1, 2)
    x, y = distortion.undistort((uv[:, 0] - cam.K[0, 2]) / cam.K[0, 0], (uv[:, 1] - cam.K[1, 2]) / cam.K[1, 1],
                                distortion.full_coefficients(dist))
    assert np.max(np.abs(np.column_stack([x, y]) - ref)) < 1e-7


def test_derived_values_and_transforms(rng):
    cam = make_camera(rng, DISTORTIONS["4"])
    assert np.allclose(cam.to_cam(cam.center_world[None]), 0.0, atol=1e-12)
    assert np.allclose(cam.world_from_cam @ cam.cam_from_world, np.eye(4), atol=1e-12)
    G = np.eye(4)
    G[:3, :3] = so3.exp(rng.normal(size=3))
    G[:3, 3] = rng.normal(size=3)
    moved = cam.transformed(G)
    X = points_in_front(rng, cam, n=20)
    X2 = X @ G[:3, :3].T + G[:3, 3]
    assert np.allclose(moved.project(X2), cam.project(X), atol=1e-8)
    assert np.allclose(moved.center_world, G[:3, :3] @ cam.center_world + G[:3, 3])
    again = cam.with_cam_from_world(moved.cam_from_world)
    assert np.array_equal(again.cam_from_world, moved.cam_from_world) and again.name == cam.name


def test_scaled_keeps_pixel_centres(rng):
    cam = make_camera(rng, np.zeros(0))
    half = cam.scaled(0.5)
    X = points_in_front(rng, cam, n=10)
    assert np.allclose(half.project(X), 0.5 * (cam.project(X) + 0.5) - 0.5)
    assert (half.width, half.height) == (517, 389)


def test_camera_is_immutable_and_validated(rng):
    cam = make_camera(rng, DISTORTIONS["5"])
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cam.name = "x"
    with pytest.raises(ValueError, match="dist"):
        Camera("c", 10, 10, cam.K, np.zeros(6), cam.cam_from_world)
    bad = cam.cam_from_world.copy()
    bad[:3, :3] *= 1.1
    with pytest.raises(ValueError, match="rigid"):
        Camera("c", 10, 10, cam.K, cam.dist, bad)
    with pytest.raises(ValueError, match="size"):
        Camera("c", 0, 10, cam.K, cam.dist, cam.cam_from_world)


def test_rays_point_at_projection(rng):
    cam = make_camera(rng, DISTORTIONS["5"])
    X = points_in_front(rng, cam, n=30)
    rays = cam.rays_world(cam.project(X))
    expected = X - cam.center_world
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.allclose(rays, expected, atol=1e-9)
