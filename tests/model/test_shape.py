"""Subject shape: per-bone scales of the rest skeleton and skin (`skintrack.model.shape`)."""

import numpy as np
import pytest

from skintrack.model.load import load_model
from skintrack.model.shape import reshape_rig, rest_joints, rest_points, scale_groups, shaped_points_jacobian


@pytest.fixture(scope="module")
def model():
    return load_model("builtin")


def _random_pose(model, rng):
    rot = np.array([d.kind == "rot" for d in model.dofs])
    return model.clip(rng.normal(0, 0.4, model.n_dofs) * rot + (~rot) * rng.normal(0, 0.1, model.n_dofs))


def test_unit_scales_are_the_model_itself(model):
    same = model.reshaped(np.ones((model.n_bones, 3)))
    assert same is model and same.bone_scales is None
    assert np.array_equal(model.scales, np.ones((model.n_bones, 3)))
    assert np.allclose(rest_points(model.rig, np.ones((model.n_bones, 3))), model.rig.vertices_rest, atol=1e-12)


def test_uniform_scale_is_a_similarity_about_the_root(model):
    u = 1.07
    scaled = model.reshaped(np.full((model.n_bones, 3), u))
    root = model.rig.model_from_bone_rest[0, :3, 3]
    assert np.allclose(scaled.rig.vertices_rest, root + u * (model.rig.vertices_rest - root), atol=1e-12)
    assert np.allclose(scaled.rig.joints_rest(), root + u * (model.rig.joints_rest() - root), atol=1e-12)
    assert np.isclose(scaled.subject_height(), u * model.subject_height())
    # Orientations, DoFs and topology are kept; a pose moves the scaled body as it moves the model.
    assert np.array_equal(scaled.rig.model_from_bone_rest[:, :3, :3], model.rig.model_from_bone_rest[:, :3, :3])
    assert scaled.dof_names == model.dof_names and np.array_equal(scaled.rig.triangles, model.rig.triangles)


def test_bone_length_scale_moves_children_only(model):
    names = model.bone_names
    thigh, knee = names.index("upperleg01.L"), names.index("lowerleg01.L")
    R = model.rig.model_from_bone_rest[thigh, :3, :3]
    s = np.ones((model.n_bones, 3))
    s[thigh] = (1.0, 1.2, 1.0)
    j, j2 = model.rig.joints_rest(), rest_joints(model.rig, s)
    local = R.T @ (j[knee] - j[thigh])
    assert np.allclose(j2[knee] - j2[thigh], R @ (local * s[thigh]), atol=1e-12)
    below = [b for b in range(model.n_bones) if model.rig.parents[b] == knee]
    for b in below:  # the shin keeps its own length, shifted with the knee
        assert np.allclose(j2[b] - j2[knee], j[b] - j[knee], atol=1e-12)
    others = [b for b in range(model.n_bones) if names[b].endswith(".R") or names[b].startswith("spine")]
    assert np.allclose(j2[others], j[others], atol=1e-12)


def test_posed_points_are_affine_in_the_scales_and_scales_do_not_compound(model, rng):
    theta = _random_pose(model, rng)
    ids = rng.choice(model.n_vertices, 300, replace=False)
    shapes = rng.uniform(0.8, 1.25, size=(3, model.n_bones, 3))
    pts = [model.reshaped(s).vertices(theta, ids) for s in shapes]
    # Affine in the scales at a fixed pose (the shape fit's derivatives rely on it).
    mix = model.reshaped(0.3 * shapes[0] + 0.7 * shapes[1]).vertices(theta, ids)
    assert np.allclose(mix, 0.3 * pts[0] + 0.7 * pts[1], atol=1e-12)
    # Scales are against the model as loaded, not compounded.
    twice = model.reshaped(shapes[0]).reshaped(shapes[1])
    assert twice.unscaled is model and np.allclose(twice.rig.vertices_rest, model.reshaped(shapes[1]).rig.vertices_rest)
    # A model reshaped at chosen vertices poses those as the whole reshaped one does.
    assert np.allclose(model.reshaped(shapes[2], ids).vertices(theta, ids), pts[2], atol=1e-12)


def test_reshaping_chosen_vertices_scales_those_alone(model, rng):
    s = rng.uniform(0.8, 1.25, size=(model.n_bones, 3))
    ids = rng.choice(model.n_vertices, 200, replace=False)
    full, part = reshape_rig(model.rig, s), reshape_rig(model.rig, s, ids)
    assert np.allclose(part.vertices_rest[ids], full.vertices_rest[ids], atol=1e-12)
    others = np.setdiff1d(np.arange(model.n_vertices), ids)
    assert np.array_equal(part.vertices_rest[others], model.rig.vertices_rest[others])
    assert np.array_equal(part.model_from_bone_rest, full.model_from_bone_rest)


@pytest.mark.parametrize("where", ["random", "rest"])
def test_shaped_points_jacobian_matches_central_differences(model, rng, where):
    theta = _random_pose(model, rng) if where == "random" else np.zeros(model.n_dofs)
    ids = rng.choice(model.n_vertices, 150, replace=False)
    s0 = rng.uniform(0.85, 1.2, size=(model.n_bones, 3)) if where == "random" else np.ones((model.n_bones, 3))
    jac = shaped_points_jacobian(model, theta, ids)
    h = 1e-6
    fd = np.zeros((len(ids), 3, model.n_bones, 3))
    for b in range(model.n_bones):
        for a in range(3):
            up, down = s0.copy(), s0.copy()
            up[b, a] += h
            down[b, a] -= h
            fd[:, :, b, a] = (model.reshaped(up, ids).vertices(theta, ids)
                              - model.reshaped(down, ids).vertices(theta, ids)) / (2 * h)
    np.testing.assert_allclose(jac, fd, atol=1e-8)
    assert np.abs(jac).max() > 0.01


def test_scale_groups_tie_sides_and_end_bones(model):
    names = model.bone_names
    groups = scale_groups(names)
    by_bone = {b: g for g in groups for b in g}
    assert set(by_bone[names.index("upperarm01.L")]) == {names.index("upperarm01.L"), names.index("upperarm01.R")}
    assert by_bone[names.index("spine03")] == (names.index("spine03"),)
    assert sorted(b for g in groups for b in g) == list(range(model.n_bones))
    tied = {b: g for g in scale_groups(names, model.parents) for b in g}
    toe, foot = names.index("toe1-1.L"), names.index("foot.L")
    assert tied[toe] == tied[foot] and names.index("toe1-1.R") in tied[toe]
    assert tied[names.index("head")] == tied[names.index("neck01")]
    assert tied[names.index("upperleg01.L")] != tied[names.index("lowerleg01.L")]


def test_bad_scales_raise(model):
    for bad in (np.ones((model.n_bones, 2)), np.zeros((model.n_bones, 3)), np.full((model.n_bones, 3), np.nan)):
        with pytest.raises(ValueError, match="bone_scales"):
            model.reshaped(bad)
