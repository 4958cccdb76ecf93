import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.evaluate.silhouette import pde
from skintrack.track.correspondence import Correspondences
from skintrack.track.matching import FlowMatchConfig, flow_correspondences, silhouette_correspondences
from skintrack.track.residuals import model_points_and_jacobian
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import RenderMesh, render_views
from tests.track.conftest import is_rotation_dof


@pytest.fixture(scope="module")
def mesh(builtin_model):
    return RenderMesh.of_model(builtin_model)


@pytest.mark.parametrize("mode", ["surface", "vertex"])
def test_flow_tracks_attach_to_the_surface_point_under_them(builtin_model, cameras, world_from_model, mesh,
                                                            rng, mode):
    m = builtin_model
    theta = np.zeros(m.n_dofs)
    views = render_views(m, theta, world_from_model, cameras, mesh=mesh)
    tracks = []
    for v in views:
        rows, cols = np.nonzero(v.mask())
        pick = rng.choice(len(rows), 200, replace=False)
        start = np.column_stack([cols[pick], rows[pick]]).astype(np.float64) + rng.uniform(-0.4, 0.4, (200, 2))
        tracks.append((start, start + 1.0))
    corr = flow_correspondences(views, tracks, FlowMatchConfig(mode=mode))
    assert len(corr) > 300
    pts, _ = model_points_and_jacobian(m, theta, corr)
    world = pts @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    err = []
    for c, cam in enumerate(cameras):
        sel = corr.camera_ids == c
        err.append(np.linalg.norm(cam.project(world[sel]) - (corr.targets_px[sel] - 1.0), axis=1))
    err = np.concatenate(err)
    if mode == "surface":
        # Exact inside the triangle found at the start's pixel; clamped where the start lies just outside it.
        assert np.median(err) < 1e-6 and np.quantile(err, 0.95) < 0.3
    else:
        assert np.max(err) <= FlowMatchConfig().max_vertex_distance_px + 1e-9


def test_silhouettes_pull_a_shifted_model_back(builtin_model, cameras, world_from_model, mesh, rng):
    m = builtin_model
    rot = is_rotation_dof(m)
    theta_true = m.clip(rng.normal(0, 0.1, m.n_dofs) * rot)
    observed = [v.mask() for v in render_views(m, theta_true, world_from_model, cameras, mesh=mesh)]
    borders = [BorderMap.from_mask(o.astype(np.uint8) * 255) for o in observed]
    start = theta_true.copy()
    start[m.dof_names.index("root.tx")] += 0.04
    start[m.dof_names.index("root.tz")] -= 0.03
    corr = silhouette_correspondences(render_views(m, start, world_from_model, cameras, mesh=mesh), borders)
    assert np.all(np.bincount(corr.camera_ids, minlength=len(cameras)) > 100)

    def mean_pde(theta):
        views = render_views(m, theta, world_from_model, cameras, mesh=mesh)
        return float(np.mean([pde(o, v.mask()) for o, v in zip(observed, views)]))

    sol = solve_frame(m, cameras, world_from_model, start, Correspondences.empty(), borders,
                      SolverConfig(outer_iterations=8), mesh=mesh)
    assert mean_pde(start) > 15.0
    assert mean_pde(sol.theta) < 5.0
    joints = lambda t: m.pose(t).joints  # noqa: E731
    assert np.mean(np.linalg.norm(joints(sol.theta) - joints(theta_true), axis=1)) < 0.015
