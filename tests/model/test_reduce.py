import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.model.body import BodyModel
from skintrack.model.gltf import read_gltf
from skintrack.model.reduce import combine_influences, merge_targets, reduce_rig
from skintrack.model.spec import default_spec_path, parse_spec, read_spec
from tests.conftest import shared_path
from tests.model import synthetic


@pytest.fixture(scope="module")
def anny_rig():
    return read_gltf(shared_path("models", "anny_neutral.glb"))


def test_combine_influences_sums_duplicates():
    bones = np.array([[3, 1, 3, 2], [0, 0, 0, 0], [5, 4, 4, 5]])
    weights = np.array([[0.1, 0.2, 0.3, 0.4], [0.25, 0.25, 0.25, 0.25], [0.1, 0.2, 0.3, 0.4]])
    b, w = combine_influences(bones, weights)
    assert b.shape == (3, 3)
    assert {int(k): round(float(v), 12) for k, v in zip(b[0], w[0])} == {3: 0.4, 2: 0.4, 1: 0.2}
    assert np.all(np.diff(w, axis=1) <= 0)  # sorted by decreasing weight
    np.testing.assert_allclose(w[1], [1.0, 0.0, 0.0])
    assert b[1, 0] == 0
    np.testing.assert_allclose(w[2, :2], [0.5, 0.5])
    assert set(b[2, :2]) == {4, 5}


def test_anny_reduction(anny_rig):
    spec = read_spec(default_spec_path())
    reduced, merges = reduce_rig(anny_rig, spec)
    assert set(reduced.bone_names) == set(spec.tracked_bones)
    assert np.all(reduced.parents < np.arange(reduced.n_bones))
    np.testing.assert_allclose(reduced.skin_weights.sum(axis=1), 1.0, atol=1e-12)
    assert reduced.skin_weights.shape[1] <= anny_rig.skin_weights.shape[1]
    merged = dict(merges)
    assert len(merges) == anny_rig.n_bones - reduced.n_bones
    assert merged["upperarm02.L"] == "upperarm01.L" and merged["shoulder01.R"] == "clavicle.R"
    assert merged["toe3-2.L"] == "toe1-1.L" and merged["toe5-1.R"] == "toe1-1.R"
    assert merged["finger2-3.L"] == "wrist.L" and merged["eye.L"] == "head" and merged["pelvis.R"] == "root"
    assert reduced.bone_names[reduced.parents[reduced.bone_index("lowerleg01.L")]] == "upperleg01.L"
    # Per vertex, each tracked bone's weight is the sum of the weights of the bones merged into it.
    target = merge_targets(anny_rig, spec)
    V = anny_rig.n_vertices
    dense_orig = np.zeros((V, anny_rig.n_bones))
    np.add.at(dense_orig, (np.repeat(np.arange(V), 4), target[anny_rig.skin_bones].ravel()), anny_rig.skin_weights.ravel())
    dense_red = np.zeros((V, reduced.n_bones))
    K = reduced.skin_bones.shape[1]
    np.add.at(dense_red, (np.repeat(np.arange(V), K), reduced.skin_bones.ravel()), reduced.skin_weights.ravel())
    keep = [anny_rig.bone_index(n) for n in reduced.bone_names]
    np.testing.assert_allclose(dense_red, dense_orig[:, keep], atol=1e-12)


def test_anny_zero_pose_reproduces_rest_mesh(anny_rig):
    model = BodyModel.from_rig(anny_rig, read_spec(default_spec_path()))
    pose = model.pose(np.zeros(model.n_dofs))
    np.testing.assert_allclose(pose.vertices, anny_rig.vertices_rest, atol=1e-12)
    np.testing.assert_allclose(pose.model_from_bone, model.rig.model_from_bone_rest, atol=1e-12)


def test_untracked_bone_without_ancestor_is_an_error(rng):
    rig = synthetic.random_rig(rng)
    spec = parse_spec({"format": 1, "tracked": {"spine": []}}, "s.yaml")
    with pytest.raises(InputError, match="'hips' has no tracked ancestor"):
        reduce_rig(rig, spec)


def test_merge_rule_matching_nothing_is_an_error(rng):
    rig = synthetic.random_rig(rng)
    spec = parse_spec({"format": 1, "tracked": {"hips": []}, "merge": [{"bones": "tail*", "into": "hips"}]}, "s.yaml")
    with pytest.raises(InputError, match="matches no bone"):
        reduce_rig(rig, spec)


def test_merge_rule_overrides_ancestor(rng):
    rig = synthetic.random_rig(rng)
    spec = parse_spec({"format": 1, "tracked": {"hips": [], "chest": [], "leg": []},
                       "merge": [{"bones": ["fing*", "hand"], "into": "leg"}]}, "s.yaml")
    reduced, merges = reduce_rig(rig, spec)
    m = dict(merges)
    assert m == {"spine": "hips", "arm": "chest", "forearm": "chest", "hand": "leg", "finger": "leg", "shin": "leg"}
    assert reduced.bone_names == ("hips", "chest", "leg") and list(reduced.parents) == [-1, 0, 0]
    np.testing.assert_allclose(reduced.skin_weights.sum(axis=1), 1.0, atol=1e-12)
