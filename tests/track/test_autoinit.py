"""Automatic initialisation: the rest-pose model placed from exact and from extracted silhouettes."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.geometry.so3 import rotation_about, rotation_between
from skintrack.track.autoinit import (
    AutoInitConfig,
    auto_initialise,
    auto_initialise_take,
    fold_root,
    rigid_model,
    upright_placement,
    visual_hull,
    world_up,
)
from skintrack.track.views import render_views
from tests.conftest import shared_path

#: Success of a placement (the brief's criteria): root position, rotation, mean joint error.
ROOT_TOL_M = 0.05
ROTATION_TOL_DEG = 10.0
MPJPE_TOL_M = 0.030
UP = np.array([0.0, 0.0, 1.0])


def _placement_errors(model, W_true, W_est):
    J = model.pose(np.zeros(model.n_dofs)).joints
    jt = J @ W_true[:3, :3].T + W_true[:3, 3]
    je = J @ W_est[:3, :3].T + W_est[:3, 3]
    Rd = W_est[:3, :3].T @ W_true[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(Rd) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(jt[0] - je[0])), float(angle), float(np.linalg.norm(jt - je, axis=1).mean())


def _exact_masks(model, W, cameras):
    return [v.mask() for v in render_views(model, np.zeros(model.n_dofs), W, cameras)]


def _random_placement(model, rng):
    pos = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-0.8, 0.8), 0.0])
    return upright_placement(model, UP, rng.uniform(0.0, 2.0 * np.pi), pos, 0.0)


def test_rotation_helpers(rng):
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        a /= np.linalg.norm(a)
        b /= np.linalg.norm(b)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ a, b, atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
    R = rotation_between(UP, -UP)
    np.testing.assert_allclose(R @ UP, -UP, atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    Q = rotation_about(UP, np.pi / 2)
    np.testing.assert_allclose(Q @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_world_up_from_the_cameras(cameras):
    # The paper rig's cameras stand around the room, rolled level: their image-up directions average to +Z.
    np.testing.assert_allclose(world_up(cameras, None), UP, atol=1e-6)
    np.testing.assert_allclose(world_up(cameras, (0.0, 0.0, 2.0)), UP)
    with pytest.raises(InputError, match="non-zero"):
        world_up(cameras, (0.0, 0.0, 0.0))


def test_fold_root_moves_the_rest_pose_rigidly(builtin_model, world_from_model, rng):
    m = builtin_model
    theta = np.zeros(m.n_dofs)
    root = [j for j, d in enumerate(m.dofs) if d.bone == 0]
    theta[root] = rng.normal(0.0, 0.3, len(root))
    W = fold_root(m, world_from_model, theta)
    posed = m.pose(theta).vertices @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    rest = m.pose(np.zeros(m.n_dofs)).vertices @ W[:3, :3].T + W[:3, 3]
    np.testing.assert_allclose(rest, posed, atol=1e-10)
    rigid = rigid_model(m)
    assert np.all(rigid.lower[len(root):] == 0.0) and np.all(rigid.upper[len(root):] == 0.0)
    np.testing.assert_array_equal(rigid.lower[root], m.lower[root])


def test_visual_hull_surrounds_the_subject(builtin_model, cameras):
    m = builtin_model
    W = upright_placement(m, UP, 0.7, np.array([0.4, -0.3, 0.0]), 0.0)
    masks = _exact_masks(m, W, cameras)
    hull = visual_hull(cameras, masks)
    verts = m.rig.vertices_rest @ W[:3, :3].T + W[:3, 3]
    c = hull.points_world.mean(axis=0)
    assert np.linalg.norm(c[:2] - verts[:, :2].mean(axis=0)) < 0.03
    # Conservative carving: the hull's top is at most a voxel above the head, never below it.
    top = hull.points_world[:, 2].max()
    assert verts[:, 2].max() - hull.voxel_m <= top <= verts[:, 2].max() + 2.0 * hull.voxel_m
    # A camera seeing nobody carves everything it sees, unless one miss is allowed.
    masks[1] = np.zeros_like(masks[1])
    with pytest.raises(InputError, match="no common volume"):
        visual_hull(cameras, masks)
    assert len(visual_hull(cameras, masks, AutoInitConfig(hull_max_misses=1)).points_world) > 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 11])
def test_places_the_builtin_subject_anywhere(builtin_model, cameras, seed):
    m = builtin_model
    W = _random_placement(m, np.random.default_rng(seed))
    result = auto_initialise(m, cameras, _exact_masks(m, W, cameras))
    root, angle, mpjpe = _placement_errors(m, W, result.world_from_model)
    assert root < ROOT_TOL_M and angle < ROTATION_TOL_DEG and mpjpe < MPJPE_TOL_M, (root, angle, mpjpe)
    assert result.mean_pde < 3.0 and result.pde.shape == (len(cameras),)
    np.testing.assert_array_equal(result.theta, np.zeros(m.n_dofs))
    assert result.candidates[0].pde <= min(c.pde for c in result.candidates)
    assert abs(result.floor_height) < 0.05


@pytest.mark.slow
def test_places_anny(cameras, rng):
    from skintrack.model.load import load_model

    m = load_model(shared_path("models", "anny_neutral.glb"))
    W = _random_placement(m, rng)
    result = auto_initialise(m, cameras, _exact_masks(m, W, cameras))
    root, angle, mpjpe = _placement_errors(m, W, result.world_from_model)
    assert root < ROOT_TOL_M and angle < ROTATION_TOL_DEG and mpjpe < MPJPE_TOL_M, (root, angle, mpjpe)


@pytest.mark.slow
def test_places_the_subject_of_a_rendered_take(builtin_model, tmp_path):
    from skintrack.synth.take_writer import SynthConfig, render_take
    from skintrack.take.take import open_take

    cfg = SynthConfig(model="builtin", motion="rest", output=str(tmp_path / "take"), image_scale=0.5, codec="png",
                      rest_frames=2, blend_frames=0, texture_size=256)
    synth = render_take(builtin_model, np.zeros((2, builtin_model.n_dofs)), cfg, progress=False)
    take = open_take(synth.take)
    result = auto_initialise_take(take, builtin_model, AutoInitConfig(keep_best=2))
    root, angle, mpjpe = _placement_errors(builtin_model, take.init.world_from_model, result.world_from_model)
    assert root < ROOT_TOL_M and angle < ROTATION_TOL_DEG and mpjpe < MPJPE_TOL_M, (root, angle, mpjpe)


def test_bad_input(builtin_model, cameras):
    m = builtin_model
    W = upright_placement(m, UP, 0.0, np.zeros(3), 0.0)
    masks = _exact_masks(m, W, cameras)
    with pytest.raises(InputError, match="one mask per camera"):
        auto_initialise(m, cameras, masks[:2])
    with pytest.raises(InputError, match="expected"):
        auto_initialise(m, cameras, [masks[0][:-1]] + masks[1:])
    with pytest.raises(InputError, match="empty"):
        auto_initialise(m, cameras, [np.zeros_like(x) for x in masks])
    with pytest.raises(InputError, match="search_scale"):
        AutoInitConfig(search_scale=0.0)
    with pytest.raises(InputError, match="hull_min_views"):
        visual_hull(cameras, masks, AutoInitConfig(hull_min_views=5))


def test_read_start_auto_logs_the_placement(builtin_model, monkeypatch, caplog):
    """The placement's log line formats (it gave a logging TypeError: a tuple for %d)."""
    import logging
    from types import SimpleNamespace

    from skintrack.track import autoinit, run

    placement = autoinit.AutoInit(np.eye(4), np.zeros(builtin_model.n_dofs), np.array([12.0, np.nan, 14.0]),
                                  candidates=(None, None, None), headings_tried=8,
                                  hull_centroid_world=np.zeros(3), floor_height=0.0, up_world=UP)
    monkeypatch.setattr(autoinit, "auto_initialise_take",
                        lambda take, model, frame=0, cue_config=None, solver=None: placement)
    with caplog.at_level(logging.INFO, logger="skintrack.track.run"):
        start = run.read_start("auto", SimpleNamespace(path="take", init=None), builtin_model)
    assert start.source == "auto"
    assert "automatic placement: PDE 13.0% after 3 candidates" in caplog.text


def test_the_runs_solver_settings_reach_the_placements_solves(builtin_model, cameras, monkeypatch):
    """A user's --robust cauchy and --iterations reach the refinement of the placement, with its own rounds
    (it built its solver settings from the defaults before)."""
    from skintrack.track import autoinit
    from skintrack.track.solver import SolverConfig

    m = builtin_model
    W = _random_placement(m, np.random.default_rng(3))
    seen = []
    real = autoinit.solve_frame

    def solve(*args, **kwargs):
        seen.append(args[6])
        return real(*args, **kwargs)

    monkeypatch.setattr(autoinit, "solve_frame", solve)
    config = AutoInitConfig(keep_best=1)
    auto_initialise(m, cameras, _exact_masks(m, W, cameras), config,
                    solver=SolverConfig(robust_loss="cauchy", inner_iterations=3))
    assert seen and all(c.robust_loss == "cauchy" and c.inner_iterations == 3 for c in seen)
    assert all(c.outer_iterations == config.refine_rounds and c.raster_scale == config.refine_raster_scale
               for c in seen)
