"""The bounded LM recovers a pose from exact correspondences, and never leaves the box Omega."""

import numpy as np

from skintrack.track.correspondence import Correspondences
from skintrack.track.lm import LMConfig, minimize_bounded_lm
from skintrack.track.residuals import projection_residuals
from tests.track.conftest import is_rotation_dof


def _exact_correspondences(model, cameras, world_from_model, theta, rng, per_camera=400):
    verts = model.pose(theta).vertices
    world = verts @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    ids, cams, targets = [], [], []
    for c, cam in enumerate(cameras):
        v = rng.choice(model.n_vertices, per_camera, replace=False)
        ids.append(v)
        cams.append(np.full(per_camera, c))
        targets.append(cam.project(world[v]))
    return Correspondences.at_vertices(np.concatenate(ids), np.concatenate(cams), np.concatenate(targets))


def test_recovers_random_pose_to_1e6(builtin_model, cameras, world_from_model, rng):
    m = builtin_model
    rot = is_rotation_dof(m)
    theta_true = m.clip(rng.normal(0, 0.25, m.n_dofs) * rot + (~rot) * rng.normal(0, 0.05, m.n_dofs))
    corr = _exact_correspondences(m, cameras, world_from_model, theta_true, rng)
    start = m.clip(theta_true + rng.normal(0, 0.1, m.n_dofs) * rot + (~rot) * 0.03)

    def fun(x, with_jacobian):
        return projection_residuals(m, x, world_from_model, cameras, corr, with_jacobian)

    res = minimize_bounded_lm(fun, start, m.lower, m.upper, LMConfig(max_iterations=100))
    assert np.max(np.abs(res.x - theta_true)) < 1e-6, res


def test_never_leaves_omega(builtin_model, cameras, world_from_model, rng):
    m = builtin_model
    rot = is_rotation_dof(m)
    # The observed pose bends the knees and elbows beyond their limits: the estimate must stop at them.
    theta_obs = np.zeros(m.n_dofs)
    for name in ("lowerleg01.L.flex", "lowerarm01.R.flex"):
        i = m.dof_names.index(name)
        theta_obs[i] = m.lower[i] - 0.4 if abs(m.lower[i]) > abs(m.upper[i]) else m.upper[i] + 0.4
    corr = _exact_correspondences(m, cameras, world_from_model, theta_obs, rng)
    seen = []

    def fun(x, with_jacobian):
        seen.append(x.copy())
        return projection_residuals(m, x, world_from_model, cameras, corr, with_jacobian)

    start = m.clip(rng.normal(0, 0.1, m.n_dofs) * rot)
    res = minimize_bounded_lm(fun, start, m.lower, m.upper, LMConfig(max_iterations=60))
    pts = np.array(seen)
    assert np.all(pts >= m.lower) and np.all(pts <= m.upper)
    for name in ("lowerleg01.L.flex", "lowerarm01.R.flex"):
        i = m.dof_names.index(name)
        assert np.isclose(res.x[i], m.lower[i]) or np.isclose(res.x[i], m.upper[i])
