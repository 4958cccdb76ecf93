import numpy as np
import pytest

from skintrack.track.correspondence import Correspondences
from skintrack.track.residuals import prior_residuals, projection_residuals, robust_sqrt_weights
from tests.tolerances import FD_STEP, JACOBIAN_RTOL, relative_error
from tests.track.conftest import is_rotation_dof


def _corr(model, cameras, rng, n=60, point_to_line=False):
    V = model.n_vertices
    vids = rng.integers(0, V, size=(n, 3))
    bary = rng.dirichlet(np.ones(3), size=n)
    cams = rng.integers(0, len(cameras), size=n)
    targets = rng.uniform(50, 300, size=(n, 2))
    normals = None
    if point_to_line:
        a = rng.uniform(0, 2 * np.pi, n)
        normals = np.column_stack([np.cos(a), np.sin(a)])
    return Correspondences(vids, bary, cams, targets, rng.uniform(0.5, 2.0, n), normals)


def _fd(fun, theta):
    cols = []
    for k in range(len(theta)):
        e = np.zeros_like(theta)
        e[k] = FD_STEP
        cols.append((fun(theta + e) - fun(theta - e)) / (2 * FD_STEP))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("point_to_line", [False, True])
@pytest.mark.parametrize("where", ["random", "zero", "near_pi"])
def test_projection_jacobian_matches_finite_differences(builtin_model, cameras, world_from_model, rng,
                                                        point_to_line, where):
    m = builtin_model
    rot = is_rotation_dof(m)
    if where == "zero":
        theta = np.zeros(m.n_dofs)
    elif where == "random":
        theta = m.clip(rng.normal(0, 0.3, m.n_dofs) * rot)
    else:
        # The root turned by almost pi about the vertical: exp-map coordinates near the singular shell.
        theta = np.zeros(m.n_dofs)
        i = m.dof_names.index("root.ry")
        theta[i] = np.pi - 1e-3
    corr = _corr(m, cameras, rng, point_to_line=point_to_line)
    r, J = projection_residuals(m, theta, world_from_model, cameras, corr)
    assert r.shape == (len(corr) * corr.residuals_per_point,)
    num = _fd(lambda x: projection_residuals(m, x, world_from_model, cameras, corr, False)[0], theta)
    assert relative_error(J, num) < JACOBIAN_RTOL


def test_prior_and_robust_weights(rng):
    theta, ref, sigma = rng.normal(size=(3, 5))
    sigma = np.abs(sigma) + 0.1
    r, J = prior_residuals(theta, ref, sigma)
    assert np.allclose(r, (theta - ref) / sigma) and np.allclose(J, np.diag(1 / sigma))
    e = np.array([0.0, 0.5, 1.0, 4.0])
    assert np.allclose(robust_sqrt_weights(e, "l2", 1.0), 1.0)
    assert np.allclose(robust_sqrt_weights(e, "huber", 1.0) ** 2, [1, 1, 1, 0.25])
    assert np.allclose(robust_sqrt_weights(e, "cauchy", 1.0) ** 2, 1 / (1 + e**2))
    with pytest.raises(ValueError):
        robust_sqrt_weights(e, "tukey", 1.0)


def _distorted(cameras):
    from skintrack.camera.camera import Camera

    coeffs = [(-0.21, 0.05, 1e-3, -2e-3, 0.01), (0.1, -0.02, -1e-3, 5e-4, 0.0, 0.02, -0.01, 0.003), (), (0.05, 0, 0, 0)]
    return tuple(Camera(c.name, c.width, c.height, c.K, np.array(k, dtype=np.float64), c.cam_from_world)
                 for c, k in zip(cameras, coeffs))


@pytest.mark.parametrize("point_to_line", [False, True])
def test_fused_kernel_matches_the_step_by_step_residuals(builtin_model, cameras, world_from_model, rng,
                                                         point_to_line):
    """projection_residuals (one numba kernel) = model_points -> point_residuals -> theta_jacobian."""
    from skintrack.track.residuals import model_points, point_residuals, theta_jacobian

    m = builtin_model
    cams = _distorted(cameras)
    theta = m.clip(rng.normal(0, 0.3, m.n_dofs) * is_rotation_dof(m))
    corr = _corr(m, cams, rng, n=200, point_to_line=point_to_line)
    r, J = projection_residuals(m, theta, world_from_model, cams, corr)
    r_ref, rows = point_residuals(model_points(m, theta, corr), world_from_model, cams, corr)
    J_ref = theta_jacobian(m, theta, corr, rows)
    assert np.allclose(r, r_ref.reshape(-1), rtol=1e-12, atol=1e-9)
    assert relative_error(J, J_ref.reshape(J.shape)) < 1e-12
    num = _fd(lambda x: projection_residuals(m, x, world_from_model, cams, corr, False)[0], theta)
    assert relative_error(J, num) < JACOBIAN_RTOL


def test_points_behind_a_camera_give_no_residual(builtin_model, cameras, world_from_model, rng):
    m = builtin_model
    theta = np.zeros(m.n_dofs)
    corr = _corr(m, cameras, rng, n=20)
    W = world_from_model.copy()
    cam = cameras[0]
    # Put the model 1 m behind camera 0: every point projects through it from behind.
    W[:3, 3] = cam.center_world - 1.0 * cam.R[2]
    corr = Correspondences(corr.vertex_ids, corr.bary, np.zeros(len(corr), np.int64), corr.targets_px, corr.weights)
    r, J = projection_residuals(m, theta, W, cameras, corr)
    assert np.all(r == 0.0) and np.all(J == 0.0)


@pytest.mark.parametrize("where", ["random", "zero", "near_pi"])
def test_vertex_pixels_are_the_cameras_projections_with_their_jacobian(builtin_model, cameras, world_from_model,
                                                                       rng, where):
    """vertex_pixels (numba) = Camera.project of the posed vertices, and its Jacobian matches central
    finite differences (distorted cameras), at a random pose, the rest pose and near the pi shell."""
    from skintrack.track.surface_projection import CameraArrays, vertex_pixels

    m = builtin_model
    cams = _distorted(cameras)
    theta = np.zeros(m.n_dofs)
    if where == "random":
        theta = m.clip(rng.normal(0, 0.3, m.n_dofs) * is_rotation_dof(m))
    elif where == "near_pi":
        theta[m.dof_names.index("root.ry")] = np.pi - 1e-3
    ids = rng.integers(0, m.n_vertices, 150)
    cam_ids = rng.integers(0, len(cams), 150)
    proj = CameraArrays.of(cams, world_from_model)
    uv, J = vertex_pixels(m.skin_state(theta), proj, ids, cam_ids)
    pts = m.vertices(theta, ids) @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    want = np.array([cams[c].project(p[None])[0] for p, c in zip(pts, cam_ids)])
    assert np.allclose(uv, want, rtol=0, atol=1e-9)
    assert J.shape == (150, 2, m.n_dofs)
    num = _fd(lambda x: vertex_pixels(m.skin_state(x), proj, ids, cam_ids, False)[0].reshape(-1), theta)
    assert relative_error(J.reshape(-1, m.n_dofs), num) < JACOBIAN_RTOL


def test_vertex_pixels_behind_a_camera_are_nan(builtin_model, cameras, world_from_model):
    from skintrack.track.surface_projection import CameraArrays, vertex_pixels

    m = builtin_model
    W = world_from_model.copy()
    W[:3, 3] = cameras[0].center_world - 1.0 * cameras[0].R[2]
    ids = np.arange(10)
    uv, J = vertex_pixels(m.skin_state(np.zeros(m.n_dofs)), CameraArrays.of(cameras, W), ids, np.zeros(10, np.int64))
    assert np.all(np.isnan(uv)) and np.all(J == 0.0)


def test_combined_rows(rng):
    from skintrack.track.surface_projection import combined_rows

    jac = rng.normal(size=(30, 2, 7))
    rows = rng.integers(0, 30, 50)
    coef = rng.normal(size=(50, 2))
    want = coef[:, :1] * jac[rows, 0] + coef[:, 1:] * jac[rows, 1]
    assert np.allclose(combined_rows(jac, rows, coef), want, rtol=0, atol=1e-14)
