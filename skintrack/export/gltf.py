"""glTF 2.0 binary (.glb) export: the skinned (reduced) model with the tracked motion as an animation.

* One scene: the skeleton (one node per bone, named after it, in the model's tree) and the skinned
  mesh (a root node, as glTF recommends for skinned meshes).
* Everything is in the Y-up output frame (`skintrack.export.axes`), metres: the rest vertices, the
  bones' rest transforms (node TRS) and the inverse bind matrices inv(out_from_bone_rest).
* One animation "capture": per bone a translation and a rotation channel (unit quaternions x, y, z, w,
  kept in one hemisphere from frame to frame), LINEAR, one key per frame at t = f / fps.
* Skin influences: K per vertex from the reduced rig, written as ceil(K / 4) JOINTS_n/WEIGHTS_n sets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from skintrack.errors import InputError
from skintrack.export.skeleton import PosedSkeleton, local_transforms, pose_skeleton
from skintrack.io_utils import atomic_path


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals of a mesh (vertices (V, 3), triangles (T, 3))."""
    v = vertices[triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, triangles[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(length > 0, out / np.where(length > 0, length, 1.0), np.array([0.0, 1.0, 0.0]))


def quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    """(F, 4) unit quaternions (x, y, z, w) of rotations (F, 3, 3), sign-continuous over F."""
    q = Rotation.from_matrix(R).as_quat()
    for f in range(1, q.shape[0]):
        if np.dot(q[f], q[f - 1]) < 0:
            q[f] = -q[f]
    return q


class _Blob:
    """Accumulates buffer views and accessors into one binary buffer."""

    def __init__(self, gltf: pygltflib.GLTF2):
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None, bounds: bool = False) -> int:
        arr = np.ascontiguousarray(array)
        while len(self.data) % 4:
            self.data.append(0)
        offset = len(self.data)
        self.data += arr.tobytes()
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=offset, byteLength=arr.nbytes, target=target)
        )
        count = arr.shape[0]
        acc = pygltflib.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1, componentType=component, count=count, type=kind
        )
        if bounds:
            flat = arr.reshape(count, -1)
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def _rigid_rotation(M: np.ndarray, what: str) -> np.ndarray:
    R = M[..., :3, :3]
    eye = np.broadcast_to(np.eye(3), R.shape)
    if not np.allclose(R @ np.swapaxes(R, -1, -2), eye, atol=1e-6):
        raise InputError(f"{what} are not rigid transforms; glTF nodes here carry rotation and translation only")
    return R


def gltf_document(model, skeleton: PosedSkeleton) -> pygltflib.GLTF2:
    """Build the glTF document (with its binary blob set) of `model` animated by `skeleton`."""
    B = len(skeleton.bone_names)
    rest_local = local_transforms(skeleton.out_from_bone_rest, skeleton.parents)
    anim_local = local_transforms(skeleton.out_from_bone, skeleton.parents)
    _rigid_rotation(rest_local, "the rest bone frames")
    _rigid_rotation(anim_local, "the posed bone frames")

    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="skintrack"))
    blob = _Blob(gltf)
    _add_bone_nodes(gltf, skeleton, rest_local)
    attrs, indices = _add_mesh_arrays(blob, model.rig, skeleton.out_from_model)
    gltf.materials.append(
        pygltflib.Material(name="skin", pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            baseColorFactor=[0.8, 0.62, 0.52, 1.0], metallicFactor=0.0, roughnessFactor=0.8))
    )
    gltf.meshes.append(pygltflib.Mesh(name="body", primitives=[
        pygltflib.Primitive(attributes=attrs, indices=indices, material=0, mode=pygltflib.TRIANGLES)]))
    ibm = np.linalg.inv(skeleton.out_from_bone_rest)
    # glTF matrices are column-major: write each matrix transposed, row by row.
    ibm_acc = blob.add(np.swapaxes(ibm, -1, -2).reshape(B, 16).astype(np.float32), pygltflib.MAT4, pygltflib.FLOAT)
    roots = [int(b) for b in np.flatnonzero(skeleton.parents < 0)]
    gltf.skins.append(pygltflib.Skin(name="skeleton", joints=list(range(B)), inverseBindMatrices=ibm_acc,
                                     skeleton=roots[0] if len(roots) == 1 else None))
    mesh_node = len(gltf.nodes)
    gltf.nodes.append(pygltflib.Node(name="body", mesh=0, skin=0))
    gltf.animations.append(_animation(blob, anim_local, skeleton.n_frames, skeleton.fps))
    gltf.scenes.append(pygltflib.Scene(name="capture", nodes=roots + [mesh_node]))
    gltf.scene = 0
    gltf.buffers.append(pygltflib.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    return gltf


def _add_bone_nodes(gltf: pygltflib.GLTF2, skeleton: PosedSkeleton, rest_local: np.ndarray) -> None:
    """One node per bone (nodes 0..B-1), named after it, with its rest TRS and its children.

    Args:
        rest_local: (B, 4, 4) float64 parent_from_bone at rest (rigid), output frame, metres.
    """
    children: list[list[int]] = [[] for _ in range(len(skeleton.bone_names))]
    for b, p in enumerate(skeleton.parents):
        if p >= 0:
            children[p].append(int(b))
    rest_q = Rotation.from_matrix(rest_local[:, :3, :3]).as_quat()
    for b, name in enumerate(skeleton.bone_names):
        gltf.nodes.append(
            pygltflib.Node(
                name=name,
                translation=[float(x) for x in rest_local[b, :3, 3]],
                rotation=[float(x) for x in rest_q[b]],
                children=children[b],
            )
        )


def _add_mesh_arrays(blob: _Blob, rig, out_from_model: np.ndarray) -> tuple[pygltflib.Attributes, int]:
    """The rest mesh's vertex attributes (POSITION, NORMAL, TEXCOORD_0 when the rig has UVs, the skin
    influences as JOINTS_n/WEIGHTS_n sets of 4) and triangle indices, added to `blob`.

    Args:
        rig: the model's `Rig` (vertices_rest (V, 3) float64 model frame, triangles (T, 3), skin (V, K)).
        out_from_model: (4, 4) float64 the output frame's transform of the model frame.
    Returns:
        the primitive's attributes and its indices accessor.
    """
    R_out, t_out = out_from_model[:3, :3], out_from_model[:3, 3]
    verts = np.asarray(rig.vertices_rest, dtype=np.float64) @ R_out.T + t_out
    tris = np.asarray(rig.triangles, dtype=np.int64)
    attrs = pygltflib.Attributes()
    attrs.POSITION = blob.add(verts.astype(np.float32), pygltflib.VEC3, pygltflib.FLOAT, pygltflib.ARRAY_BUFFER, True)
    attrs.NORMAL = blob.add(
        vertex_normals(verts, tris).astype(np.float32), pygltflib.VEC3, pygltflib.FLOAT, pygltflib.ARRAY_BUFFER
    )
    if rig.uvs is not None:
        attrs.TEXCOORD_0 = blob.add(
            np.asarray(rig.uvs, dtype=np.float32), pygltflib.VEC2, pygltflib.FLOAT, pygltflib.ARRAY_BUFFER
        )
    sb, sw = _skin_sets(rig.skin_bones, rig.skin_weights)
    for s in range(sb.shape[1] // 4):
        j = blob.add(sb[:, 4 * s : 4 * s + 4].astype(np.uint16), pygltflib.VEC4, pygltflib.UNSIGNED_SHORT,
                     pygltflib.ARRAY_BUFFER)
        w = blob.add(sw[:, 4 * s : 4 * s + 4].astype(np.float32), pygltflib.VEC4, pygltflib.FLOAT,
                     pygltflib.ARRAY_BUFFER)
        setattr(attrs, f"JOINTS_{s}", j)
        setattr(attrs, f"WEIGHTS_{s}", w)
    indices = blob.add(tris.reshape(-1).astype(np.uint32), pygltflib.SCALAR, pygltflib.UNSIGNED_INT,
                       pygltflib.ELEMENT_ARRAY_BUFFER, True)
    return attrs, indices


def _skin_sets(skin_bones: np.ndarray, skin_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Skin influences padded to a multiple of 4 per vertex, unused slots on bone 0 with weight 0,
    weights renormalised.

    Args:
        skin_bones: (V, K) int bone indices; skin_weights: (V, K) float weights.
    Returns:
        (V, 4 ceil(K / 4)) int64 bones and float64 weights.
    """
    sb = np.asarray(skin_bones, dtype=np.int64)
    sw = np.asarray(skin_weights, dtype=np.float64)
    k_sets = (sb.shape[1] + 3) // 4
    pad = 4 * k_sets - sb.shape[1]
    sb = np.pad(sb, ((0, 0), (0, pad)))
    sw = np.pad(sw, ((0, 0), (0, pad)))
    sw = np.where(sw > 0, sw, 0.0)
    sb = np.where(sw > 0, sb, 0)
    return sb, sw / sw.sum(axis=1, keepdims=True)


def _animation(blob: _Blob, anim_local: np.ndarray, n_frames: int, fps: float) -> pygltflib.Animation:
    """The "capture" animation: per bone b (node b) a LINEAR translation and rotation channel, a key per frame.

    Args:
        anim_local: (F, B, 4, 4) float64 parent_from_bone per frame (rigid), output frame, metres.
        n_frames: F; fps: frames per second (key f at t = f / fps).
    """
    times = (np.arange(n_frames) / fps).astype(np.float32)
    t_acc = blob.add(times, pygltflib.SCALAR, pygltflib.FLOAT, None, True)
    animation = pygltflib.Animation(name="capture")
    for b in range(anim_local.shape[1]):
        tr = blob.add(anim_local[:, b, :3, 3].astype(np.float32), pygltflib.VEC3, pygltflib.FLOAT)
        rq = blob.add(quaternions_xyzw(anim_local[:, b, :3, :3]).astype(np.float32), pygltflib.VEC4, pygltflib.FLOAT)
        for out_acc, path in ((tr, "translation"), (rq, "rotation")):
            animation.samplers.append(pygltflib.AnimationSampler(input=t_acc, output=out_acc,
                                                                 interpolation=pygltflib.ANIM_LINEAR))
            animation.channels.append(pygltflib.AnimationChannel(
                sampler=len(animation.samplers) - 1, target=pygltflib.AnimationChannelTarget(node=b, path=path)))
    return animation


def write_glb(path: str | Path, model, motion, up: str = "z") -> Path:
    """Write `motion` (a `Motion`) on `model` (a `BodyModel`) as a .glb at `path`, atomically."""
    gltf = gltf_document(model, pose_skeleton(model, motion, up))
    with atomic_path(path, suffix=".glb") as tmp:
        gltf.save_binary(str(tmp))
    return Path(path)
