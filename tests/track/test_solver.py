"""solve_frame's re-matching: at every LM evaluation (`SolverConfig.dynamic_matches`) or in extra steps
(`SolverConfig.rematches`)."""

import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.errors import InputError
from skintrack.evaluate.silhouette import pde
from skintrack.track.correspondence import Correspondences
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import render_views


@pytest.fixture(scope="module")
def offset_problem(builtin_model, world_from_model, cameras):
    """Observed borders of a true pose, and a start 4 cm and a few degrees off it."""
    m = builtin_model
    truth = np.zeros(m.n_dofs)
    for name, value in (("upperarm01.L.abd", 0.5), ("upperleg01.R.flex", 0.4), ("spine03.twist", 0.2)):
        truth[m.dof_names.index(name)] = value
    masks = [v.mask() for v in render_views(m, truth, world_from_model, cameras)]
    borders = [BorderMap.from_mask(x) for x in masks]
    start = truth.copy()
    start[m.dof_names.index("root.tx")] += 0.04
    for name in ("upperarm01.L.abd", "upperleg01.R.flex", "spine03.twist"):
        start[m.dof_names.index(name)] -= 0.15
    return truth, masks, borders, start


def _solved(model, world_from_model, cameras, offset_problem, config):
    """(mean PDE %, mean joint error m) after solving the offset problem with `config`."""
    truth, masks, borders, start = offset_problem
    theta = solve_frame(model, cameras, world_from_model, start, Correspondences.empty(), borders, config).theta
    views = render_views(model, theta, world_from_model, cameras, with_contour=False)
    err = np.linalg.norm(model.pose(theta).joints - model.pose(truth).joints, axis=1).mean()
    return np.mean([pde(o > 0, v.mask()) for o, v in zip(masks, views)]), err


def test_rematching_gets_closer_in_the_same_rounds(builtin_model, world_from_model, cameras, offset_problem):
    """Two rounds with a re-matching step each end nearer the observed silhouettes and the true joints
    than two rounds without (the round's matches held through its LM)."""
    def solved(rematches):
        cfg = SolverConfig(outer_iterations=2, rematches=rematches, dynamic_matches=False)
        return _solved(builtin_model, world_from_model, cameras, offset_problem, cfg)

    pde0, err0 = solved(0)
    pde1, err1 = solved(1)
    assert pde1 < 0.8 * pde0 and err1 < 0.8 * err0, (pde0, pde1, err0, err1)
    with pytest.raises(InputError, match="rematches"):
        SolverConfig(rematches=-1, dynamic_matches=False)
    with pytest.raises(InputError, match="static-matches"):
        SolverConfig(rematches=1)


def test_dynamic_matches_get_closer_in_the_same_rounds(builtin_model, world_from_model, cameras, offset_problem):
    """Matching again at every pose the LM evaluates ends two rounds nearer than holding each round's
    matches, and at least as near as a re-matching step a round."""
    def solved(**kw):
        return _solved(builtin_model, world_from_model, cameras, offset_problem, SolverConfig(outer_iterations=2, **kw))

    pde_static, err_static = solved(dynamic_matches=False)
    pde_rematch, err_rematch = solved(dynamic_matches=False, rematches=1)
    pde_dyn, err_dyn = solved(dynamic_matches=True)
    assert pde_dyn < 0.8 * pde_static and err_dyn < 0.8 * err_static, (pde_static, pde_dyn, err_static, err_dyn)
    assert pde_dyn <= 1.1 * pde_rematch and err_dyn <= 1.1 * err_rematch, (pde_rematch, pde_dyn, err_rematch, err_dyn)


@pytest.mark.parametrize("point_to_line", [True, False])
def test_matched_block_is_the_kernel_residual_of_its_matches(builtin_model, world_from_model, cameras,
                                                             offset_problem, point_to_line):
    """The dynamic matches' residual block (their contour points' pixels and Jacobian from one kernel,
    then the matches' rows) equals the reprojection kernel's on the same weighted correspondences."""
    from skintrack.track.matching import SilhouetteMatchConfig, contour_points
    from skintrack.track.residuals import projection_residuals
    from skintrack.track.solver import _matched_at, correspondence_weights
    from skintrack.track.surface_projection import CameraArrays

    m = builtin_model
    _, _, borders, start = offset_problem
    cfg = SilhouetteMatchConfig(point_to_line=point_to_line)
    points = contour_points(render_views(m, start, world_from_model, cameras, scale=0.5), borders, cfg)
    proj = CameraArrays.of(cameras, world_from_model)
    matched = _matched_at(m, start, proj, points, borders, cfg, with_jacobian=True)
    assert len(matched.corr) > 200
    w = correspondence_weights(matched.corr.camera_ids, matched.norms, 1.0, len(cameras), SolverConfig())
    r, J = matched.residuals(w, True)
    r_ref, J_ref = projection_residuals(m, start, world_from_model, proj, matched.corr.with_weights(w))
    assert np.allclose(r, r_ref, rtol=0, atol=1e-9)
    assert np.allclose(J, J_ref, rtol=1e-10, atol=1e-9)
    assert np.allclose(matched.residuals(w, False)[0], r)
