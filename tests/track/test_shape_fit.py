"""Fitting the subject's shape (bone scales) and pose to one frame's silhouettes (`track/shape_fit.py`)."""

import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.errors import InputError
from skintrack.evaluate.silhouette import pde
from skintrack.model.shape import scale_groups
from skintrack.track.correspondence import Correspondences
from skintrack.track.shape_fit import ShapeFitConfig, _expand, _residuals, fit_shape
from skintrack.track.views import render_views
from tests.tolerances import FD_STEP, JACOBIAN_RTOL, relative_error
from tests.track.conftest import is_rotation_dof


def _corr(model, cameras, rng, n=80):
    vids = rng.integers(0, model.n_vertices, size=(n, 3))
    bary = rng.dirichlet(np.ones(3), size=n)
    a = rng.uniform(0, 2 * np.pi, n)
    return Correspondences(vids, bary, rng.integers(0, len(cameras), n), rng.uniform(50, 300, (n, 2)),
                           rng.uniform(0.5, 2.0, n), np.column_stack([np.cos(a), np.sin(a)]))


@pytest.mark.parametrize("where", ["random", "rest"])
def test_jacobian_matches_central_differences(builtin_model, cameras, world_from_model, rng, where):
    m = builtin_model
    groups = scale_groups(m.bone_names, m.parents)
    n_q = 1 + 3 * len(groups)
    if where == "rest":  # unit scales, theta = 0 (the exp map's singular point)
        x = np.concatenate([np.ones(n_q), np.zeros(m.n_dofs)])
    else:
        rot = is_rotation_dof(m)
        x = np.concatenate([rng.uniform(0.85, 1.15, n_q), m.clip(rng.normal(0, 0.3, m.n_dofs) * rot)])
    corr = _corr(m, cameras, rng)
    priors = (np.ones(n_q), np.full(n_q, 0.05), np.zeros(m.n_dofs), np.full(m.n_dofs, 0.5))

    def r_of(xx):
        return _residuals(m, groups, xx, n_q, world_from_model, cameras, corr, priors, False)[0]

    r, J = _residuals(m, groups, x, n_q, world_from_model, cameras, corr, priors, True)
    assert np.allclose(r, r_of(x))
    num = np.stack([(r_of(x + e) - r_of(x - e)) / (2 * FD_STEP) for e in np.eye(len(x)) * FD_STEP], axis=1)
    assert relative_error(J, num) < JACOBIAN_RTOL


def _masks_of(model, theta, world_from_model, cameras):
    return [v.mask() for v in render_views(model, theta, world_from_model, cameras, scale=1.0)]


def test_recovers_a_taller_longer_legged_subject(builtin_model, cameras, world_from_model):
    m = builtin_model
    groups = scale_groups(m.bone_names, m.parents)
    q = np.ones(1 + 3 * len(groups))
    q[0] = 1.06  # 6 % taller overall
    names = m.bone_names
    for g, bones in enumerate(groups):
        if names[bones[0]].startswith(("upperleg", "lowerleg")):
            q[1 + 3 * g : 4 + 3 * g] = (1.0, 1.06, 1.0)  # longer legs (bone axis y)
    truth = m.reshaped(_expand(q, groups, m.n_bones))
    theta = np.zeros(m.n_dofs)
    masks = _masks_of(truth, theta, world_from_model, cameras)
    borders = [BorderMap.from_mask(k) for k in masks]

    fit = fit_shape(m, cameras, world_from_model, theta, borders)
    fitted = m.reshaped(fit.bone_scales)
    before = np.mean([pde(k, s) for k, s in zip(masks, _masks_of(m, theta, world_from_model, cameras))])
    after = np.mean([pde(k, s) for k, s in zip(masks, _masks_of(fitted, fit.theta, world_from_model, cameras))])
    assert before > 15.0 and after < 2.5, (before, after)
    assert abs(fitted.subject_height() - truth.subject_height()) < 0.005
    assert m.subject_height() < truth.subject_height() - 0.1  # the start was 10+ cm off

    def joints_world(model, th):
        j = model.pose(th).joints
        return j @ world_from_model[:3, :3].T + world_from_model[:3, 3]

    err0 = np.linalg.norm(joints_world(m, theta) - joints_world(truth, theta), axis=1).mean()
    err = np.linalg.norm(joints_world(fitted, fit.theta) - joints_world(truth, theta), axis=1).mean()
    assert err < 0.25 * err0 and err < 0.008, (err0, err)
    assert fit.cost < fit.cost_start and 1 < fit.rounds <= ShapeFitConfig().rounds
    # Without the stopping rule every round runs, and the last state is returned.
    every = fit_shape(m, cameras, world_from_model, theta, borders, ShapeFitConfig(rounds=4, patience=0))
    assert every.rounds == 4

    # The pose-only reference: the same objective with the scales held at 1 cannot reach the shape's PDE.
    pose_only = fit_shape(m, cameras, world_from_model, theta, borders, fit_scales=False)
    assert np.array_equal(pose_only.bone_scales, np.ones((m.n_bones, 3)))
    posed = np.mean([pde(k, s) for k, s in zip(masks, _masks_of(m, pose_only.theta, world_from_model, cameras))])
    assert after < 0.5 * posed and posed < before, (before, posed, after)


def test_empty_silhouettes_and_bad_config_are_input_errors(builtin_model, cameras, world_from_model):
    m = builtin_model
    empty = [BorderMap.empty(c.width, c.height) for c in cameras]
    with pytest.raises(InputError, match="no silhouette correspondences"):
        fit_shape(m, cameras, world_from_model, np.zeros(m.n_dofs), empty)
    with pytest.raises(InputError, match="lower <= 1 <= upper"):
        ShapeFitConfig(lower=1.1)
    with pytest.raises(InputError, match="sigmas > 0"):
        ShapeFitConfig(sigma_global=0.0)
    with pytest.raises(InputError, match="at least 1"):
        ShapeFitConfig(rounds=0)
    with pytest.raises(InputError, match="patience"):
        ShapeFitConfig(patience=-1)


def test_the_shape_fits_gain_is_taken_above_the_outlines_floor():
    from skintrack.track.run import outline_floor_pde, shape_fit_accepted

    # The shared real take's figures: pose alone 24.56 %, with the shape 16.55 %: a ratio of 0.67.
    assert not shape_fit_accepted([33.15], [24.56], [16.55])
    assert shape_fit_accepted([33.15], [24.56], [16.55], floor=4.8)
    mask = np.zeros((100, 100), bool)
    mask[10:60, 20:70] = True  # 2500 pixels, 196 border pixels
    assert outline_floor_pde([mask], [196], 2.0) == pytest.approx(100 * 2 * 196 / 2500)
