"""glTF export: read back by hand with pygltflib (accessors, animation samplers, node hierarchy)."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from skintrack.export.axes import yup_from_world
from skintrack.export.gltf import write_glb
from tests.export.kinematic_chain import chain_model, make_motion, smooth_theta, world_from_model_zup

#: Joints and skinned vertices read back against motion.npz / the model (metres); float32 storage.
JOINT_ATOL = 1e-3
JOINT_TIGHT = 2e-5

_COMPONENTS = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_SHORT: np.uint16, pygltflib.UNSIGNED_INT: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_accessor(doc: pygltflib.GLTF2, blob: bytes, index: int) -> np.ndarray:
    acc = doc.accessors[index]
    view = doc.bufferViews[acc.bufferView]
    dtype = np.dtype(_COMPONENTS[acc.componentType])
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    width = _WIDTH[acc.type]
    arr = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return arr.reshape(acc.count, width) if width > 1 else arr


def trs(t, q) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = Rotation.from_quat(q).as_matrix()
    M[:3, 3] = t
    return M


def node_world(doc, locals_: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    out: dict[int, np.ndarray] = {}

    def visit(n: int, parent: np.ndarray) -> None:
        out[n] = parent @ locals_[n]
        for c in doc.nodes[n].children:
            visit(c, out[n])

    for n in doc.scenes[doc.scene].nodes:
        visit(n, np.eye(4))
    return out


def test_glb_animation_reproduces_motion(tmp_path):
    rng = np.random.default_rng(21)
    model = chain_model(rng)
    theta = smooth_theta(rng, 30, len(model.dof_names), amplitude=2.0)
    motion = make_motion(model, theta, world_from_model_zup(rng), 24.0, tmp_path / "motion.npz")
    path = write_glb(tmp_path / "m.glb", model, motion)
    doc = pygltflib.GLTF2().load(str(path))
    blob = doc.binary_blob()
    names = [n.name for n in doc.nodes]
    assert names[: len(model.bone_names)] == list(model.bone_names)
    anim = doc.animations[0]
    sampled: dict[tuple[int, str], np.ndarray] = {}
    for ch in anim.channels:
        s = anim.samplers[ch.sampler]
        assert s.interpolation == "LINEAR"
        times = read_accessor(doc, blob, s.input)
        assert np.allclose(times, np.arange(30) / 24.0, atol=1e-6)
        sampled[(ch.target.node, ch.target.path)] = read_accessor(doc, blob, s.output).astype(np.float64)
    joint_nodes = doc.skins[0].joints
    R_out = yup_from_world("z")[:3, :3]
    worst = 0.0
    ibm = read_accessor(doc, blob, doc.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    prim = doc.meshes[0].primitives[0]
    rest_v = read_accessor(doc, blob, prim.attributes.POSITION).astype(np.float64)
    sets = [(read_accessor(doc, blob, getattr(prim.attributes, f"JOINTS_{s}")),
             read_accessor(doc, blob, getattr(prim.attributes, f"WEIGHTS_{s}"))) for s in range(2)]
    posed = model.pose(theta)
    out_from_model = yup_from_world("z") @ motion.world_from_model
    for f in range(30):
        locals_ = {}
        for i, node in enumerate(doc.nodes):
            t = sampled.get((i, "translation"), [node.translation or [0, 0, 0]] * 30)[f]
            q = sampled.get((i, "rotation"), [node.rotation or [0, 0, 0, 1]] * 30)[f]
            locals_[i] = trs(t, q)
        world = node_world(doc, locals_)
        heads_out = np.array([world[j][:3, 3] for j in joint_nodes])
        worst = max(worst, np.abs(heads_out @ R_out - motion.bone_heads_world[f]).max())
        # Skinning with the file's joints, weights and inverse bind matrices gives the model's vertices.
        skin = np.array([world[j] for j in joint_nodes]) @ ibm
        vh = np.concatenate([rest_v, np.ones((len(rest_v), 1))], axis=1)
        v = np.zeros((len(rest_v), 3))
        for joints, weights in sets:
            for k in range(4):
                v += weights[:, k, None] * np.einsum("vij,vj->vi", skin[joints[:, k]], vh)[:, :3]
        expected = posed.vertices[f] @ out_from_model[:3, :3].T + out_from_model[:3, 3]
        assert np.abs(v - expected).max() < JOINT_ATOL
    assert worst < JOINT_TIGHT


def test_glb_rest_pose_matches_inverse_bind_matrices(tmp_path):
    rng = np.random.default_rng(22)
    model = chain_model(rng)
    motion = make_motion(model, smooth_theta(rng, 3, len(model.dof_names)), world_from_model_zup(rng), 30.0,
                         tmp_path / "motion.npz")
    doc = pygltflib.GLTF2().load(str(write_glb(tmp_path / "m.glb", model, motion)))
    blob = doc.binary_blob()
    locals_ = {i: trs(n.translation or [0, 0, 0], n.rotation or [0, 0, 0, 1]) for i, n in enumerate(doc.nodes)}
    world = node_world(doc, locals_)
    ibm = read_accessor(doc, blob, doc.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    for b, j in enumerate(doc.skins[0].joints):
        assert np.allclose(world[j] @ ibm[b], np.eye(4), atol=1e-5)
    pos = doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION]
    assert pos.min is not None and pos.max is not None
    # Weights of each vertex sum to 1 over its influence sets.
    prim = doc.meshes[0].primitives[0]
    total = sum(read_accessor(doc, blob, getattr(prim.attributes, f"WEIGHTS_{s}")).sum(axis=1) for s in range(2))
    assert np.allclose(total, 1.0, atol=1e-6)


@pytest.mark.parametrize("up", ["y", "-y"])
def test_glb_other_up_axes(tmp_path, up):
    rng = np.random.default_rng(23)
    model = chain_model(rng)
    motion = make_motion(model, smooth_theta(rng, 2, len(model.dof_names)), np.eye(4), 30.0, tmp_path / "m.npz")
    doc = pygltflib.GLTF2().load(str(write_glb(tmp_path / "m.glb", model, motion, up=up)))
    root = doc.nodes[0]
    expected = yup_from_world(up)[:3, :3] @ model.rig.model_from_bone_rest[0, :3, 3]
    assert np.allclose(root.translation, expected, atol=1e-9)
