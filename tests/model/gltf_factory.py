"""Small skinned glTF files written with pygltflib, for the importer's tests (good and deliberately bad)."""

from __future__ import annotations

import base64
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib

FLOAT, USHORT, UINT = 5126, 5123, 5125


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    M = np.eye(4)
    M[1:3, 1:3] = [[c, -s], [s, c]]
    return M


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    M = np.eye(4)
    M[:2, :2] = [[c, -s], [s, c]]
    return M


def translate(x: float, y: float, z: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = [x, y, z]
    return M


def quat_from_matrix(R: np.ndarray) -> list[float]:
    """glTF quaternion [x, y, z, w] of a rotation matrix (w > 0 branch suffices for the tests' angles)."""
    w = np.sqrt(max(1.0 + np.trace(R), 1e-12)) / 2.0
    return [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w]


@dataclass
class Bone:
    name: str
    parent: int  # index into the bone list, -1 for the skeleton root
    local: np.ndarray  # (4, 4) parent_from_bone (for the root: from the ancestor node, or the scene)


@dataclass
class Primitive:
    positions: np.ndarray  # (V, 3) bind-shape positions
    triangles: np.ndarray  # (T, 3)
    joints: list[np.ndarray]  # per set (V, 4) joint indices into the skin's joint list
    weights: list[np.ndarray]  # per set (V, 4)
    uvs: np.ndarray | None = None


@dataclass
class Scene:
    bones: list[Bone]
    primitives: list[Primitive]
    ancestor: np.ndarray | None = None  # (4, 4) local transform of a non-joint node above the skeleton root
    mesh_node: np.ndarray = field(default_factory=lambda: np.eye(4))  # ignored by glTF for skinned meshes
    ibm_include_ancestor: bool = True  # IBMs = inv(world_from_joint) (True) or inv(skeleton-local) (False)
    use_trs: bool = False
    skin: bool = True
    joint_order: list[int] | None = None  # order of bones in skin.joints (default: as listed)
    meshes_split: bool = False  # one mesh node per primitive (same skin) instead of one mesh


def bone_worlds(scene: Scene, with_ancestor: bool = True) -> np.ndarray:
    out = []
    base = scene.ancestor if (scene.ancestor is not None and with_ancestor) else np.eye(4)
    for b in scene.bones:
        parent = base if b.parent < 0 else out[b.parent]
        out.append(parent @ b.local)
    return np.array(out)


def rendered_rest(scene: Scene) -> np.ndarray:
    """What a glTF viewer shows at the file's node pose: sum_k w_k world_from_joint_k @ ibm_k @ v, all primitives."""
    worlds = bone_worlds(scene)
    ibms = np.linalg.inv(bone_worlds(scene, with_ancestor=scene.ibm_include_ancestor))
    out = []
    for p in scene.primitives:
        h = np.concatenate([p.positions, np.ones((len(p.positions), 1))], axis=1)
        W = np.concatenate(p.weights, axis=1)
        J = np.concatenate(p.joints, axis=1)
        W = W / W.sum(axis=1, keepdims=True)
        G = worlds @ ibms
        out.append(np.einsum("vk,vkij,vj->vi", W, G[J], h)[:, :3])
    return np.concatenate(out)


def write(scene: Scene, path: Path) -> Path:
    """Write `scene` as .glb or .gltf (buffer as a data URI) depending on `path`'s suffix."""
    blob = bytearray()
    accessors, views = [], []

    def add(arr: np.ndarray, ctype: int, atype: str, target: int | None = None) -> int:
        data = np.ascontiguousarray(arr).tobytes()
        while len(blob) % 4:
            blob.append(0)
        views.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        a = np.asarray(arr)
        acc = pygltflib.Accessor(bufferView=len(views) - 1, componentType=ctype, count=int(a.shape[0]), type=atype)
        if atype == "VEC3" and ctype == FLOAT and np.all(np.isfinite(a)):
            acc.min = a.min(axis=0).tolist()
            acc.max = a.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    nodes: list[pygltflib.Node] = []
    first_bone = 1 if scene.ancestor is not None else 0
    if scene.ancestor is not None:
        nodes.append(pygltflib.Node(name="armature", matrix=scene.ancestor.T.ravel().tolist(), children=[first_bone]))
    for i, b in enumerate(scene.bones):
        node = pygltflib.Node(name=b.name)
        if scene.use_trs:
            node.translation = b.local[:3, 3].tolist()
            node.rotation = quat_from_matrix(b.local[:3, :3])
        else:
            node.matrix = b.local.T.ravel().tolist()
        node.children = [first_bone + j for j, c in enumerate(scene.bones) if c.parent == i]
        nodes.append(node)
    order = scene.joint_order or list(range(len(scene.bones)))
    remap = {bone: k for k, bone in enumerate(order)}
    ibms = np.linalg.inv(bone_worlds(scene, with_ancestor=scene.ibm_include_ancestor))[order]
    ibm_acc = add(ibms.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), FLOAT, "MAT4")

    prims = []
    for p in scene.primitives:
        attrs = pygltflib.Attributes(POSITION=add(p.positions.astype(np.float32), FLOAT, "VEC3", 34962))
        if p.uvs is not None:
            attrs.TEXCOORD_0 = add(p.uvs.astype(np.float32), FLOAT, "VEC2", 34962)
        for k, (j, w) in enumerate(zip(p.joints, p.weights)):
            jj = np.vectorize(remap.get)(j).astype(np.uint16)
            setattr(attrs, f"JOINTS_{k}", add(jj, USHORT, "VEC4", 34962))
            setattr(attrs, f"WEIGHTS_{k}", add(w.astype(np.float32), FLOAT, "VEC4", 34962))
        idx = add(p.triangles.astype(np.uint32).reshape(-1), UINT, "SCALAR", 34963)
        prims.append(pygltflib.Primitive(attributes=attrs, indices=idx, mode=4))
    meshes = [pygltflib.Mesh(name=f"m{i}", primitives=[pr]) for i, pr in enumerate(prims)] if scene.meshes_split else [
        pygltflib.Mesh(name="body", primitives=prims)
    ]
    mesh_nodes = []
    for m in range(len(meshes)):
        nodes.append(
            pygltflib.Node(name=f"mesh{m}", mesh=m, skin=0 if scene.skin else None, matrix=scene.mesh_node.T.ravel().tolist())
        )
        mesh_nodes.append(len(nodes) - 1)
    skins = [pygltflib.Skin(joints=[first_bone + b for b in order], inverseBindMatrices=ibm_acc)] if scene.skin else []
    doc = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0] + mesh_nodes)],
        nodes=nodes,
        meshes=meshes,
        skins=skins,
        accessors=accessors,
        bufferViews=views,
        buffers=[pygltflib.Buffer(byteLength=len(blob))],
    )
    path = Path(path)
    if path.suffix == ".glb":
        doc.set_binary_blob(bytes(blob))
        doc.save_binary(str(path))
    else:
        doc.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(blob)).decode()
        doc.save_json(str(path))
    return path


def two_bone_scene(rng: np.random.Generator, n: int = 12) -> Scene:
    """A bent two-bone 'limb' (root at the origin, child 1 m up) with a ribbon of 2n vertices skinned to both."""
    bones = [
        Bone("base", -1, rot_z(0.3) @ rot_x(-0.2)),
        Bone("tip", 0, translate(0.0, 1.0, 0.0) @ rot_x(0.4)),
    ]
    worlds = np.array([bones[0].local, bones[0].local @ bones[1].local])
    s = np.linspace(0.0, 2.0, n)
    pts = []
    for x in (-0.1, 0.1):
        for si in s:
            b = 0 if si <= 1.0 else 1
            local = np.array([x, si - b, rng.normal() * 0.01, 1.0])
            pts.append((worlds[b] @ local)[:3])
    pos = np.array(pts)
    tris = []
    for i in range(n - 1):
        a, b, c, d = i, i + 1, n + i, n + i + 1
        tris += [[a, c, b], [b, c, d]]
    t = np.concatenate([s, s]) / 2.0
    w_tip = np.clip(t * 1.6 - 0.3, 0.0, 1.0)
    joints = np.zeros((2 * n, 4), dtype=np.int64)
    joints[:, 1] = 1
    weights = np.zeros((2 * n, 4))
    weights[:, 0] = 1.0 - w_tip
    weights[:, 1] = w_tip
    uvs = np.stack([np.repeat([0.0, 1.0], n), t], axis=1)
    return Scene(bones=bones, primitives=[Primitive(pos, np.array(tris), [joints], [weights], uvs)])
