import copy

import numpy as np
import pygltflib
import pytest

from skintrack.errors import InputError
from skintrack.model.gltf import bind_pose_error, node_world_transforms, read_gltf
from tests.conftest import shared_path
from tests.model import gltf_factory as gf
from tests.tolerances import BIND_POSE_ATOL

MODELS = ["anny_neutral.glb", "anny_female_short.glb"]


@pytest.mark.parametrize("name", MODELS)
def test_shared_models_bind_pose_is_consistent(name):
    path = shared_path("models", name)
    doc = pygltflib.GLTF2().load(str(path))
    world = node_world_transforms(doc)
    skin = doc.skins[0]
    acc = doc.accessors[skin.inverseBindMatrices]
    view = doc.bufferViews[acc.bufferView]
    raw = doc.binary_blob()[(view.byteOffset or 0) + (acc.byteOffset or 0) :][: acc.count * 64]
    ibm = np.frombuffer(raw, dtype="<f4").reshape(-1, 4, 4).transpose(0, 2, 1)
    G = world[skin.joints] @ ibm
    assert np.max(np.abs(G - np.eye(4))) < BIND_POSE_ATOL
    assert bind_pose_error(path) < BIND_POSE_ATOL


@pytest.mark.parametrize("name", MODELS)
def test_shared_models_import(name):
    rig = read_gltf(shared_path("models", name))
    assert rig.n_bones == 104 and rig.n_vertices == 14898 and rig.triangles.shape == (27420, 3)
    assert rig.uvs.shape == (14898, 2)
    assert np.all(rig.parents < np.arange(rig.n_bones))
    assert rig.bone_names[rig.parents[rig.bone_index("lowerleg01.L")]] == "upperleg02.L"
    np.testing.assert_allclose(rig.skin_weights.sum(axis=1), 1.0, atol=1e-12)
    R = rig.model_from_bone_rest[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    # Anny faces +z with +y up: the left (.L) side is at +x, the feet at the bottom.
    assert rig.joints_rest()[rig.bone_index("wrist.L"), 0] > 0.3
    assert rig.joints_rest()[rig.bone_index("foot.L"), 1] < -0.6


def _check_rig_matches_scene(rig, scene):
    np.testing.assert_allclose(rig.vertices_rest, gf.rendered_rest(scene), atol=1e-5)
    worlds = gf.bone_worlds(scene)
    for b, bone in enumerate(scene.bones):
        i = rig.bone_index(bone.name)
        np.testing.assert_allclose(rig.model_from_bone_rest[i, :3, 3], worlds[b, :3, 3], atol=1e-5)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
@pytest.mark.parametrize("trs", [False, True])
def test_two_bone_roundtrip(tmp_path, rng, suffix, trs):
    scene = gf.two_bone_scene(rng)
    scene.use_trs = trs
    rig = read_gltf(gf.write(scene, tmp_path / f"limb{suffix}"))
    assert rig.bone_names == ("base", "tip")
    assert list(rig.parents) == [-1, 0]
    assert rig.skin_bones.shape == (24, 4)
    _check_rig_matches_scene(rig, scene)
    np.testing.assert_allclose(rig.uvs, scene.primitives[0].uvs, atol=1e-7)
    np.testing.assert_array_equal(rig.triangles, scene.primitives[0].triangles)


@pytest.mark.parametrize("ibm_include_ancestor", [True, False])
def test_skeleton_ancestor_and_mesh_node_transform(tmp_path, rng, ibm_include_ancestor):
    """The armature's transform is applied; the skinned mesh node's own transform is ignored (glTF spec)."""
    scene = gf.two_bone_scene(rng)
    scene.ancestor = gf.translate(0.5, -0.2, 1.0) @ gf.rot_x(0.7)
    scene.mesh_node = gf.translate(3.0, 3.0, 3.0) @ gf.rot_z(1.0)
    scene.ibm_include_ancestor = ibm_include_ancestor
    rig = read_gltf(gf.write(scene, tmp_path / "armature.glb"))
    _check_rig_matches_scene(rig, scene)


def test_joint_order_made_topological(tmp_path, rng):
    scene = gf.two_bone_scene(rng)
    scene.joint_order = [1, 0]
    rig = read_gltf(gf.write(scene, tmp_path / "order.glb"))
    assert rig.bone_names == ("base", "tip") and list(rig.parents) == [-1, 0]
    _check_rig_matches_scene(rig, scene)


@pytest.mark.parametrize("split", [False, True])
def test_primitives_and_meshes_merged_with_two_weight_sets(tmp_path, rng, split):
    scene = gf.two_bone_scene(rng)
    p0 = scene.primitives[0]
    second = copy.deepcopy(p0)
    second.positions = p0.positions + [0.0, 0.0, 0.5]
    # Two influence sets, unnormalised: the second set's weights sit on the base bone.
    second.joints = [p0.joints[0], np.zeros_like(p0.joints[0])]
    second.weights = [p0.weights[0] * 2.0, np.tile([0.5, 0.0, 0.0, 0.0], (len(p0.positions), 1))]
    scene.primitives = [p0, second]
    scene.meshes_split = split
    rig = read_gltf(gf.write(scene, tmp_path / "two.glb"))
    n = len(p0.positions)
    assert rig.n_vertices == 2 * n and rig.skin_weights.shape == (2 * n, 8)
    np.testing.assert_array_equal(rig.triangles[len(p0.triangles) :], p0.triangles + n)
    np.testing.assert_allclose(rig.skin_weights.sum(axis=1), 1.0, atol=1e-12)
    base_w = np.where(rig.skin_bones[n:] == 0, rig.skin_weights[n:], 0).sum(axis=1)
    np.testing.assert_allclose(base_w, (2 * p0.weights[0][:, 0] + 0.5) / 2.5, atol=1e-6)
    _check_rig_matches_scene(rig, scene)


def _one_line(err: pytest.ExceptionInfo, path) -> str:
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_no_skin(tmp_path, rng):
    scene = gf.two_bone_scene(rng)
    scene.skin = False
    path = gf.write(scene, tmp_path / "noskin.glb")
    with pytest.raises(InputError) as e:
        read_gltf(path)
    assert "no skin" in _one_line(e, path)


def test_vertex_with_zero_weights(tmp_path, rng):
    scene = gf.two_bone_scene(rng)
    scene.primitives[0].weights[0][5] = 0.0
    path = gf.write(scene, tmp_path / "zero.glb")
    with pytest.raises(InputError) as e:
        read_gltf(path)
    assert "vertex 5 has all skin weights zero" in _one_line(e, path)


@pytest.mark.parametrize("what", ["positions", "weights"])
def test_nan(tmp_path, rng, what):
    scene = gf.two_bone_scene(rng)
    p = scene.primitives[0]
    if what == "positions":
        p.positions[3, 1] = np.nan
    else:
        p.weights[0][3, 0] = np.nan
    path = gf.write(scene, tmp_path / "nan.glb")
    with pytest.raises(InputError) as e:
        read_gltf(path)
    msg = _one_line(e, path)
    assert "NaN" in msg and "vertex 3" in msg


def test_not_a_file(tmp_path):
    with pytest.raises(InputError) as e:
        read_gltf(tmp_path)
    assert "not a file" in _one_line(e, tmp_path)
    with pytest.raises(InputError) as e:
        read_gltf(tmp_path / "missing.glb")
    assert "does not exist" in _one_line(e, tmp_path / "missing.glb")


def test_garbage_file(tmp_path):
    path = tmp_path / "junk.glb"
    path.write_bytes(b"this is not a glb file at all")
    with pytest.raises(InputError) as e:
        read_gltf(path)
    _one_line(e, path)


def _edited(tmp_path, rng, edit):
    """The two-bone glb with its document edited by `edit(doc)` (pygltflib), saved again."""
    path = gf.write(gf.two_bone_scene(rng), tmp_path / "model.glb")
    doc = pygltflib.GLTF2().load(str(path))
    edit(doc)
    out = tmp_path / "edited.glb"
    doc.save_binary(str(out))
    return out


def _cycle(doc):
    a, b = doc.skins[0].joints[:2]
    doc.nodes[b].children = [a]  # a is b's parent already: a -> b -> a


def _huge_accessor(doc):
    acc = doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION]
    acc.bufferView, acc.count = None, 10**12  # 12 TB of zeros if allocated


def _two_parents(doc):
    doc.nodes.append(pygltflib.Node(name="extra", children=[doc.skins[0].joints[1]]))


@pytest.mark.parametrize("edit, match", [
    (_cycle, "cycle|more than one parent"),
    (_huge_accessor, "declares 1000000000000 elements"),
    (_two_parents, "more than one parent"),
    (lambda d: setattr(d.nodes[d.skins[0].joints[0]], "matrix", [1.0] * 15), "16 finite numbers"),
    (lambda d: [setattr(d.nodes[j], "matrix", [1e200] * 16) for j in d.skins[0].joints], "overflow"),
    (lambda d: setattr(d.nodes[0], "children", [-1]), "not a node index"),
    (lambda d: setattr(d.skins[0], "joints", [0, 10**9]), "not a node index"),
    (lambda d: setattr(d.accessors[0], "componentType", 1), "unsupported componentType"),
    (lambda d: setattr(d.bufferViews[0], "byteStride", -4), "byteStride"),
])
def test_malformed_documents_are_refused_before_use(tmp_path, rng, edit, match):
    """The classes the fuzzer found: a cycle looped forever, a bad count allocated terabytes, bad
    indices and types raised IndexError / TypeError deep in the reader."""
    path = _edited(tmp_path, rng, edit)
    with pytest.raises(InputError, match=match) as e:
        read_gltf(path)
    _one_line(e, path)


def test_a_singular_inverse_bind_matrix_is_refused(tmp_path, rng):
    scene = gf.two_bone_scene(rng)
    path = gf.write(scene, tmp_path / "model.glb")
    doc = pygltflib.GLTF2().load(str(path))
    acc = doc.accessors[doc.skins[0].inverseBindMatrices]
    view = doc.bufferViews[acc.bufferView]
    blob = bytearray(doc.binary_blob())
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    blob[start:start + 64] = np.zeros(16, np.float32).tobytes()  # the first joint's matrix all zero
    doc.set_binary_blob(bytes(blob))
    doc.save_binary(str(tmp_path / "singular.glb"))
    with pytest.raises(InputError, match="inverse bind matrix 0 is singular"):
        read_gltf(tmp_path / "singular.glb")
