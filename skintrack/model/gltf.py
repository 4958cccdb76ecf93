"""glTF 2.0 import (.glb / .gltf, via pygltflib) of a skinned mesh into a `Rig`.

What is read: every node of the scene that has both a mesh and a skin; all their triangle primitives
(merged into one mesh), POSITION, TEXCOORD_0, JOINTS_n / WEIGHTS_n (all sets, K = 4 x sets), the skins'
joints and inverseBindMatrices, and the node hierarchy (nodes given by ``matrix`` or by TRS).

Frames. glTF renders a skinned vertex v (stored in the mesh's bind-shape space) as
``sum_k w_k world_from_joint_k @ inverse_bind_k @ v``; the skinned mesh node's own transform is ignored
(glTF 2.0 spec, "Skins"). skintrack's model frame is glTF's scene (world) frame, with the skeleton's
ancestors applied. Per skin, ``model_from_bind = world_from_joint_r @ inverse_bind_r`` of its topmost
joint r maps the bind-shape space into the model frame; then

    model_from_bone_rest_k = model_from_bind @ inv(inverse_bind_k),   vertices_rest = model_from_bind @ v.

When the file's node pose is its bind pose (``world_from_joint_k @ inverse_bind_k`` the same for every
k: `bind_pose_error`), model_from_bone_rest_k are the joints' node world transforms. Bone frames are
made rigid (closest rotation, origin kept): LBS only needs each bone's origin and orientation, and the
rotational DoF axes must live in orthonormal frames.
"""

from __future__ import annotations

import base64
import logging
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib

from skintrack.documents import read_bytes
from skintrack.errors import InputError, require_file
from skintrack.model.rig import Rig

log = logging.getLogger(__name__)

_COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
#: Primitive modes: 4 triangles, 5 triangle strip, 6 triangle fan.
_TRIANGLE_MODES = (4, 5, 6)
#: Weights below this (negative rounding noise) are clamped to zero; below minus this they are an error.
_WEIGHT_NOISE = 1e-6


@dataclass(frozen=True)
class _Source:
    """A loaded glTF document with its buffers."""

    path: Path
    doc: pygltflib.GLTF2
    buffers: tuple[bytes, ...]


def _load(path: str | Path) -> _Source:
    p = require_file(path, "glTF model")
    if p.suffix.lower() not in (".glb", ".gltf"):
        raise InputError("not a glTF model: expected a .glb or .gltf file", p)
    if p.stat().st_size > MAX_BUFFER_BYTES:
        raise InputError(f"is {p.stat().st_size / 1e9:.1f} GB, more than a body model can need "
                         f"({MAX_BUFFER_BYTES / 1e9:.1f} GB)", p)
    try:
        doc = pygltflib.GLTF2().load(str(p))
    except Exception as e:  # pygltflib raises assorted exceptions on malformed files
        raise InputError(f"cannot read glTF: {type(e).__name__}: {e}", p) from None
    if doc is None:
        raise InputError("cannot read glTF (not a glTF 2.0 file)", p)
    buffers = []
    for i, buf in enumerate(doc.buffers):
        if buf.uri is None:
            blob = doc.binary_blob()
            if blob is None:
                raise InputError(f"buffer {i} has no uri and the file has no binary chunk", p)
            buffers.append(bytes(blob))
        elif buf.uri.startswith("data:"):
            try:
                buffers.append(base64.b64decode(buf.uri.split(",", 1)[1]))
            except (IndexError, ValueError):
                raise InputError(f"buffer {i} has a malformed data URI", p) from None
        else:
            if not isinstance(buf.uri, str):
                raise InputError(f"buffer {i}'s uri is not a string", p)
            f = p.parent / urllib.parse.unquote(buf.uri)
            if not f.is_file():
                raise InputError(f"buffer {i} refers to missing file '{buf.uri}'", p)
            buffers.append(read_bytes(f, f"buffer {i} of {p.name}", MAX_BUFFER_BYTES))
    _validate(doc, p, buffers)
    return _Source(path=p, doc=doc, buffers=tuple(buffers))


#: Largest external buffer read, and largest array an accessor may declare (a scanned body of a million
#: vertices needs about 100 MB).
MAX_BUFFER_BYTES = 1 << 30


def _index(value, n: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < n


def _count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _numbers(value, length: int) -> bool:
    return (isinstance(value, (list, tuple)) and len(value) == length
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in value))


def _validate(doc: pygltflib.GLTF2, p: Path, buffers: list[bytes]) -> None:
    """Check the document's structure where skintrack reads it, before anything is computed or
    allocated from it: indices in range and of the right type, sizes within the file's buffers, the
    node hierarchy a forest (one parent each, no cycle), node transforms finite."""
    lists = {"nodes": doc.nodes, "meshes": doc.meshes, "skins": doc.skins, "accessors": doc.accessors,
             "bufferViews": doc.bufferViews, "scenes": doc.scenes}
    for key, value in lists.items():
        if not isinstance(value, list):
            raise InputError(f"'{key}' is not a list", p)
    _validate_buffer_views(doc, p, buffers)
    _validate_accessors(doc, p, buffers)
    parent = _validate_nodes(doc, p)
    _validate_forest(parent, p)
    _validate_scenes(doc, p)
    _validate_skins(doc, p)
    _validate_meshes(doc, p)


def _validate_buffer_views(doc: pygltflib.GLTF2, p: Path, buffers: list[bytes]) -> None:
    """Each bufferView names an existing buffer and has sane offset, length and stride."""
    for i, view in enumerate(doc.bufferViews):
        if not _index(view.buffer, len(buffers)):
            raise InputError(f"bufferView {i} refers to buffer {view.buffer!r}, which does not exist", p)
        if not _count(view.byteLength) or not (view.byteOffset is None or _count(view.byteOffset)):
            raise InputError(f"bufferView {i} has a bad byteOffset or byteLength", p)
        if view.byteStride is not None and not (_count(view.byteStride) and 1 <= view.byteStride <= 252):
            raise InputError(f"bufferView {i} has a bad byteStride {view.byteStride!r}", p)


def _validate_accessors(doc: pygltflib.GLTF2, p: Path, buffers: list[bytes]) -> None:
    """Each accessor has a known type, an existing bufferView, a size the buffers can hold (at most
    `MAX_BUFFER_BYTES`) and a well-formed sparse part."""
    n_views = len(doc.bufferViews)
    total_bytes = sum(len(b) for b in buffers)
    for i, acc in enumerate(doc.accessors):
        if acc.componentType not in _COMPONENT_DTYPES or acc.type not in _TYPE_SIZES:
            raise InputError(f"accessor {i} has an unsupported componentType {acc.componentType!r} or type "
                             f"{acc.type!r}", p)
        if not _count(acc.count) or not (acc.byteOffset is None or _count(acc.byteOffset)):
            raise InputError(f"accessor {i} has a bad count or byteOffset", p)
        if acc.bufferView is not None and not _index(acc.bufferView, n_views):
            raise InputError(f"accessor {i} refers to bufferView {acc.bufferView!r}, which does not exist", p)
        nbytes = acc.count * _TYPE_SIZES[acc.type] * np.dtype(_COMPONENT_DTYPES[acc.componentType]).itemsize
        if nbytes > MAX_BUFFER_BYTES or (acc.bufferView is None and nbytes > 16 * total_bytes + (1 << 20)):
            raise InputError(f"accessor {i} declares {acc.count} elements ({nbytes / 1e6:.0f} MB), more than "
                             f"the file's buffers can hold", p)
        if acc.normalized is not None and not isinstance(acc.normalized, bool):
            raise InputError(f"accessor {i}: 'normalized' is not true or false", p)
        sp = acc.sparse
        if sp is not None:
            ok = (_count(sp.count) and sp.count <= acc.count and sp.indices is not None and sp.values is not None
                  and _index(sp.indices.bufferView, n_views) and _index(sp.values.bufferView, n_views)
                  and sp.indices.componentType in (5121, 5123, 5125)
                  and all(o is None or _count(o) for o in (sp.indices.byteOffset, sp.values.byteOffset)))
            if not ok:
                raise InputError(f"accessor {i} has a malformed sparse part", p)


def _validate_nodes(doc: pygltflib.GLTF2, p: Path) -> list[int]:
    """Each node's children, mesh, skin, name and transform; returns the parent node of each node (-1
    for none), every node having at most one."""
    n_nodes = len(doc.nodes)
    parent = [-1] * n_nodes
    for i, node in enumerate(doc.nodes):
        children = node.children or []
        if not isinstance(children, list) or not all(_index(c, n_nodes) for c in children):
            raise InputError(f"node {i} has a child that is not a node index", p)
        for c in children:
            if parent[c] != -1 or c == i:
                raise InputError(f"node {c} has more than one parent (the nodes must form trees)", p)
            parent[c] = i
        if node.mesh is not None and not _index(node.mesh, len(doc.meshes)):
            raise InputError(f"node {i} refers to mesh {node.mesh!r}, which does not exist", p)
        if node.skin is not None and not _index(node.skin, len(doc.skins)):
            raise InputError(f"node {i} refers to skin {node.skin!r}, which does not exist", p)
        if node.name is not None and not isinstance(node.name, str):
            raise InputError(f"node {i}'s name is not a string", p)
        for key, length in (("matrix", 16), ("translation", 3), ("rotation", 4), ("scale", 3)):
            value = getattr(node, key)
            if value is not None and not _numbers(value, length):
                raise InputError(f"node {i}: '{key}' must be {length} finite numbers", p)
        if node.rotation is not None and not np.linalg.norm(node.rotation) > 0:
            raise InputError(f"node {i}: 'rotation' is a zero quaternion", p)
    return parent


def _validate_forest(parent: list[int], p: Path) -> None:
    """No cycle in the node hierarchy given by `parent` (one parent each: a cycle is a chain that comes back)."""
    n_nodes = len(parent)
    for i in range(n_nodes):
        seen, k = 0, i
        while k >= 0:
            k = parent[k]
            seen += 1
            if seen > n_nodes:
                raise InputError(f"the node hierarchy has a cycle (through node {i})", p)


def _validate_scenes(doc: pygltflib.GLTF2, p: Path) -> None:
    """Scenes list existing nodes; the default scene is an index."""
    n_nodes = len(doc.nodes)
    for i, scene in enumerate(doc.scenes):
        if scene.nodes is not None and (not isinstance(scene.nodes, list)
                                        or not all(_index(n, n_nodes) for n in scene.nodes)):
            raise InputError(f"scene {i} lists a node that does not exist", p)
    if doc.scene is not None and not isinstance(doc.scene, int):
        raise InputError("'scene' is not a scene index", p)


def _validate_skins(doc: pygltflib.GLTF2, p: Path) -> None:
    """Skins name existing joint nodes and an existing inverseBindMatrices accessor."""
    n_nodes, n_acc = len(doc.nodes), len(doc.accessors)
    for i, skin in enumerate(doc.skins):
        if not isinstance(skin.joints, list) or not all(_index(j, n_nodes) for j in skin.joints):
            raise InputError(f"skin {i} names a joint that is not a node index", p)
        if skin.inverseBindMatrices is not None and not _index(skin.inverseBindMatrices, n_acc):
            raise InputError(f"skin {i}'s inverseBindMatrices is not an accessor index", p)


def _validate_meshes(doc: pygltflib.GLTF2, p: Path) -> None:
    """Mesh primitives have attributes and indices that are accessor indices, and a mode 0-6."""
    n_acc = len(doc.accessors)
    for i, mesh in enumerate(doc.meshes):
        if not isinstance(mesh.primitives, list):
            raise InputError(f"mesh {i} has no list of primitives", p)
        for k, prim in enumerate(mesh.primitives):
            attrs = prim.attributes
            values = dict(vars(attrs)) if attrs is not None and hasattr(attrs, "__dict__") else None
            if values is None:
                raise InputError(f"mesh {i} primitive {k} has no attributes", p)
            for name, value in values.items():
                if value is not None and not _index(value, n_acc):
                    raise InputError(f"mesh {i} primitive {k}: attribute {str(name)[:40]} is not an accessor "
                                     f"index", p)
            if prim.indices is not None and not _index(prim.indices, n_acc):
                raise InputError(f"mesh {i} primitive {k}: 'indices' is not an accessor index", p)
            if prim.mode is not None and not _index(prim.mode, 7):
                raise InputError(f"mesh {i} primitive {k}: 'mode' must be 0-6", p)


def _read_accessor(src: _Source, index: int, what: str) -> np.ndarray:
    """Accessor `index` as a (count, n) array (float64 if normalised or float, else its integer type)."""
    doc = src.doc
    if index is None or not (0 <= index < len(doc.accessors)):
        raise InputError(f"{what}: accessor {index} does not exist", src.path)
    acc = doc.accessors[index]
    dtype = _COMPONENT_DTYPES.get(acc.componentType)
    n = _TYPE_SIZES.get(acc.type)
    if dtype is None or n is None:
        raise InputError(f"{what}: unsupported accessor component type {acc.componentType} / type {acc.type}", src.path)
    dtype = np.dtype(dtype).newbyteorder("<")
    out = np.zeros((acc.count, n), dtype=dtype)
    if acc.bufferView is not None:
        out = _read_view(src, acc.bufferView, acc.byteOffset or 0, acc.count, n, dtype, what)
    if acc.sparse is not None and acc.sparse.count:
        sp = acc.sparse
        idx_dtype = np.dtype(_COMPONENT_DTYPES[sp.indices.componentType]).newbyteorder("<")
        idx = _read_view(src, sp.indices.bufferView, sp.indices.byteOffset or 0, sp.count, 1, idx_dtype, what)[:, 0]
        vals = _read_view(src, sp.values.bufferView, sp.values.byteOffset or 0, sp.count, n, dtype, what)
        if np.any(idx >= acc.count):
            raise InputError(f"{what}: sparse accessor index out of range", src.path)
        out = out.copy()
        out[idx.astype(np.int64)] = vals
    if dtype.kind == "f":
        return out.astype(np.float64)
    if acc.normalized:
        info = np.iinfo(dtype)
        return np.maximum(out.astype(np.float64) / info.max, -1.0)
    return out


def _read_view(src: _Source, view_index: int, offset: int, count: int, n: int, dtype: np.dtype, what: str) -> np.ndarray:
    doc = src.doc
    if not (0 <= view_index < len(doc.bufferViews)):
        raise InputError(f"{what}: bufferView {view_index} does not exist", src.path)
    view = doc.bufferViews[view_index]
    if not (0 <= view.buffer < len(src.buffers)):
        raise InputError(f"{what}: buffer {view.buffer} does not exist", src.path)
    data = src.buffers[view.buffer]
    elem = dtype.itemsize * n
    stride = view.byteStride or elem
    start = (view.byteOffset or 0) + offset
    need = start + (stride * (count - 1) + elem if count else 0)
    if need > len(data) or need > (view.byteOffset or 0) + view.byteLength:
        raise InputError(f"{what}: accessor data runs past the end of its buffer", src.path)
    arr = np.ndarray(shape=(count, n), dtype=dtype, buffer=data, offset=start, strides=(stride, dtype.itemsize))
    return arr.copy()


def _local_matrix(node: pygltflib.Node) -> np.ndarray:
    """(4, 4) float64 parent_from_node of a glTF node (``matrix`` column-major, or T @ R @ S)."""
    if node.matrix is not None and len(node.matrix) == 16:
        return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T.copy()
    M = np.eye(4)
    if node.scale is not None:
        M = np.diag([*map(float, node.scale), 1.0])
    if node.rotation is not None:
        x, y, z, w = map(float, node.rotation)
        q = np.array([x, y, z, w]) / np.linalg.norm([x, y, z, w])
        x, y, z, w = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        RM = np.eye(4)
        RM[:3, :3] = R
        M = RM @ M
    if node.translation is not None:
        T = np.eye(4)
        T[:3, 3] = np.asarray(node.translation, dtype=np.float64)
        M = T @ M
    return M


def node_parents(doc: pygltflib.GLTF2) -> np.ndarray:
    """(Nn,) int64 parent node index of every node, -1 for roots."""
    parents = np.full(len(doc.nodes), -1, dtype=np.int64)
    for i, node in enumerate(doc.nodes):
        for c in node.children or []:
            parents[c] = i
    return parents


def node_world_transforms(doc: pygltflib.GLTF2) -> np.ndarray:
    """(Nn, 4, 4) float64 world_from_node of every node of `doc` at the file's pose (no animation)."""
    parents = node_parents(doc)
    world = np.full((len(doc.nodes), 4, 4), np.nan)
    done = np.zeros(len(doc.nodes), dtype=bool)

    def resolve(i: int) -> np.ndarray:
        chain = []
        while i >= 0 and not done[i]:
            chain.append(i)
            i = int(parents[i])
        base = np.eye(4) if i < 0 else world[i]
        for j in reversed(chain):
            base = base @ _local_matrix(doc.nodes[j])
            world[j] = base
            done[j] = True
        return base

    with np.errstate(over="ignore", invalid="ignore"):  # huge transforms: read_gltf refuses the non-finite
        for i in range(len(doc.nodes)):
            if not done[i]:
                resolve(i)
    return world


def _inverse_binds(src: _Source, skin_index: int) -> np.ndarray:
    skin = src.doc.skins[skin_index]
    n = len(skin.joints)
    if skin.inverseBindMatrices is None:
        return np.tile(np.eye(4), (n, 1, 1))
    m = _read_accessor(src, skin.inverseBindMatrices, f"skin {skin_index} inverseBindMatrices")
    if m.shape != (n, 16):
        raise InputError(f"skin {skin_index}: inverseBindMatrices has {m.shape[0]} matrices for {n} joints", src.path)
    if not np.all(np.isfinite(m)):
        raise InputError(f"skin {skin_index}: inverseBindMatrices contain NaN or inf", src.path)
    m = m.reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)
    scale = np.abs(np.linalg.det(m[:, :3, :3]))
    if not np.all((scale > 1e-12) & (scale < 1e12)):
        bad = int(np.flatnonzero(~((scale > 1e-12) & (scale < 1e12)))[0])
        raise InputError(f"skin {skin_index}: inverse bind matrix {bad} is singular or degenerate", src.path)
    return m


def bind_pose_error(path: str | Path) -> float:
    """max |world_from_joint_k @ inverse_bind_k - world_from_joint_r @ inverse_bind_r| over each skin's joints.

    r is the skin's topmost joint. Zero when the file's node pose is its bind pose (for the usual files
    whose skeleton has no transformed ancestor, world_from_joint_k @ inverse_bind_k = I).
    """
    src = _load(path)
    world = node_world_transforms(src.doc)
    parents = node_parents(src.doc)
    err = 0.0
    for s, skin in enumerate(src.doc.skins):
        G = world[list(skin.joints)] @ _inverse_binds(src, s)
        r = _topmost(list(skin.joints), parents)
        err = max(err, float(np.max(np.abs(G - G[r]))))
    return err


def _topmost(joints: list[int], node_parent: np.ndarray) -> int:
    """Position in `joints` of the joint node with the smallest depth in the node tree."""

    def depth(i: int) -> int:
        d = 0
        while node_parent[i] >= 0:
            i = int(node_parent[i])
            d += 1
        return d

    depths = [depth(j) for j in joints]
    return int(np.argmin(depths))


def _rigid(M: np.ndarray) -> np.ndarray:
    """(..., 4, 4) closest rigid transforms (rotation by SVD, det +1), origins kept."""
    U, _, Vt = np.linalg.svd(M[..., :3, :3])
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    out = np.zeros_like(M)
    out[..., :3, :3] = U @ Vt
    out[..., :3, 3] = M[..., :3, 3]
    out[..., 3, 3] = 1.0
    return out


def _triangles_from(indices: np.ndarray, mode: int) -> np.ndarray:
    if mode == 4:
        return indices[: len(indices) // 3 * 3].reshape(-1, 3)
    if len(indices) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    k = np.arange(len(indices) - 2)
    if mode == 5:  # strip: every other triangle flips its winding
        tris = np.stack([indices[k], indices[k + 1], indices[k + 2]], axis=1)
        odd = k % 2 == 1
        tris[odd] = tris[odd][:, [1, 0, 2]]
        return tris
    return np.stack([np.full(len(k), indices[0]), indices[k + 1], indices[k + 2]], axis=1)


@dataclass(frozen=True)
class _Bones:
    """The rig's bones: the used skins' joint nodes in topological order.

    Attributes:
        nodes: (B,) node index of each bone, parents before children.
        parents: (B,) int64 parent bone (the nearest ancestor node that is a joint), -1 for a root.
        names: (B,) unique bone names (node names, ``node<i>`` for unnamed nodes).
        bone_of_node: joint node -> bone index.
    """

    nodes: tuple[int, ...]
    parents: np.ndarray
    names: tuple[str, ...]
    bone_of_node: dict[int, int]


@dataclass(frozen=True, eq=False)
class _SkinBind:
    """A skin's bind pose in the model frame.

    Attributes:
        model_from_bind: (4, 4) float64 maps the skin's bind-shape space into the model frame.
        inverse_binds: (n, 4, 4) float64 joint_from_bind of each of the skin's n joints.
    """

    model_from_bind: np.ndarray
    inverse_binds: np.ndarray


@dataclass(frozen=True, eq=False)
class _SkinnedMesh:
    """The merged triangle primitives of the skinned mesh nodes, in the model frame.

    Attributes:
        vertices: (V, 3) float64 rest positions, model frame, metres.
        triangles: (T, 3) int64 vertex indices.
        uvs: (V, 2) float64 TEXCOORD_0, or None when some primitive has none.
        skin_bones: (V, K) int64 bone indices.
        skin_weights: (V, K) float64 weights, each row summing to 1.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uvs: np.ndarray | None
    skin_bones: np.ndarray
    skin_weights: np.ndarray


def read_gltf(path: str | Path) -> Rig:
    """Read a skinned glTF 2.0 model (.glb or .gltf) into a `Rig` (model frame = glTF scene frame, metres).

    Bones are the joints of the skins used by the scene's skinned mesh nodes, ordered topologically
    (parents[b] < b, each bone's parent its nearest ancestor node that is a joint). Skin weights are
    renormalised per vertex; K = 4 x (most JOINTS_n/WEIGHTS_n sets of any primitive), padded with zero
    weights. Raises InputError (one line naming `path`) on a file without a skinned mesh, NaN/inf
    positions or weights, negative weights, a vertex whose weights are all zero, bad indices.
    """
    src = _load(path)
    doc, p = src.doc, src.path
    mesh_nodes = _skinned_mesh_nodes(doc, p)
    world = node_world_transforms(doc)
    if not np.all(np.isfinite(world)):
        raise InputError("the node transforms overflow (NaN or inf when composed)", p)
    node_parent = node_parents(doc)
    skins_used = sorted({int(doc.nodes[i].skin) for i in mesh_nodes})
    for s in skins_used:
        if not (0 <= s < len(doc.skins)) or not doc.skins[s].joints:
            raise InputError(f"skin {s} does not exist or has no joints", p)
    bones = _bones(doc, skins_used, node_parent, p)
    binds = {s: _skin_bind(src, s, world, node_parent) for s in skins_used}
    model_from_bone_rest = _bone_rest_transforms(doc, binds, bones)
    mesh = _skinned_mesh(src, mesh_nodes, bones, binds)
    return Rig(
        bone_names=bones.names,
        parents=bones.parents,
        model_from_bone_rest=model_from_bone_rest,
        vertices_rest=mesh.vertices,
        triangles=mesh.triangles,
        uvs=mesh.uvs,
        skin_bones=mesh.skin_bones,
        skin_weights=mesh.skin_weights,
        source=str(p),
    )


def _skinned_mesh_nodes(doc: pygltflib.GLTF2, p: Path) -> list[int]:
    """The default scene's nodes that have both a mesh and a skin (mesh nodes without a skin are
    ignored, with a warning)."""
    if not doc.skins:
        raise InputError("glTF has no skin: skintrack needs a skinned mesh (a mesh node with a 'skin')", p)
    scene_nodes = _scene_nodes(doc)
    mesh_nodes = [i for i in scene_nodes if doc.nodes[i].mesh is not None and doc.nodes[i].skin is not None]
    if not mesh_nodes:
        raise InputError("glTF has no skinned mesh node (no node has both 'mesh' and 'skin')", p)
    for i in scene_nodes:
        if doc.nodes[i].mesh is not None and doc.nodes[i].skin is None:
            log.warning("%s: mesh node %d ('%s') has no skin and is ignored", p, i, doc.nodes[i].name)
    return mesh_nodes


def _bones(doc: pygltflib.GLTF2, skins_used: list[int], node_parent: np.ndarray, p: Path) -> _Bones:
    """The union of the used skins' joint nodes, in topological order.

    Args:
        skins_used: skin indices, each existing and with joints.
        node_parent: (Nn,) int64 parent node of each node, -1 for roots.
    """
    joint_nodes: list[int] = []
    for s in skins_used:
        for j in doc.skins[s].joints:
            if not (0 <= j < len(doc.nodes)):
                raise InputError(f"skin {s} names joint node {j}, which does not exist", p)
            if j not in joint_nodes:
                joint_nodes.append(int(j))
    joint_set = set(joint_nodes)

    def joint_parent(j: int) -> int:
        k = int(node_parent[j])
        while k >= 0 and k not in joint_set:
            k = int(node_parent[k])
        return k

    order: list[int] = []
    placed: set[int] = set()
    for j in joint_nodes:
        chain = []
        k = j
        while k >= 0 and k not in placed:
            chain.append(k)
            k = joint_parent(k)
        for k in reversed(chain):
            order.append(k)
            placed.add(k)
    bone_of_node = {n: b for b, n in enumerate(order)}
    parents = np.array([bone_of_node.get(joint_parent(n), -1) for n in order], dtype=np.int64)
    names = _unique_names([doc.nodes[n].name or f"node{n}" for n in order])
    return _Bones(nodes=tuple(order), parents=parents, names=tuple(names), bone_of_node=bone_of_node)


def _skin_bind(src: _Source, skin: int, world: np.ndarray, node_parent: np.ndarray) -> _SkinBind:
    """`skin`'s inverse bind matrices and model_from_bind = world_from_joint_r @ inverse_bind_r of its
    topmost joint r; warns when the file's node pose is not the skin's bind pose.

    Args:
        world: (Nn, 4, 4) float64 world_from_node of every node at the file's pose.
        node_parent: (Nn,) int64 parent node of each node, -1 for roots.
    """
    joints = list(src.doc.skins[skin].joints)
    ibm = _inverse_binds(src, skin)
    r = _topmost(joints, node_parent)
    M = world[joints[r]] @ ibm[r]
    G = world[joints] @ ibm
    err = float(np.max(np.abs(G - M)))
    if err > 1e-4:
        log.warning("%s: skin %d's node pose differs from its bind pose (max deviation %.3g); using the bind pose",
                    src.path, skin, err)
    return _SkinBind(model_from_bind=M, inverse_binds=ibm)


def _bone_rest_transforms(doc: pygltflib.GLTF2, binds: dict[int, _SkinBind], bones: _Bones) -> np.ndarray:
    """(B, 4, 4) float64 model_from_bone_rest, made rigid: model_from_bind @ inv(inverse_bind) of each
    bone, from the first skin of `binds` (in its order) that has it as a joint."""
    model_from_bone_rest = np.full((len(bones.nodes), 4, 4), np.nan)
    for s, bind in binds.items():
        for k, n in enumerate(doc.skins[s].joints):
            b = bones.bone_of_node[n]
            if np.isnan(model_from_bone_rest[b, 0, 0]):
                model_from_bone_rest[b] = bind.model_from_bind @ np.linalg.inv(bind.inverse_binds[k])
    return _rigid(model_from_bone_rest)


def _skinned_mesh(src: _Source, mesh_nodes: list[int], bones: _Bones, binds: dict[int, _SkinBind]) -> _SkinnedMesh:
    """The triangle primitives of `mesh_nodes`, each moved into the model frame by its skin's
    model_from_bind and its skin joints turned into bone indices, merged.

    Point and line primitives are ignored (with a warning); K is the largest of the primitives'.
    """
    doc, p = src.doc, src.path
    verts, tris, uvs, skin_bones, weights = [], [], [], [], []
    n_uv_missing = 0
    offset = 0
    for i in mesh_nodes:
        node = doc.nodes[i]
        s = int(node.skin)
        skin_bone = np.array([bones.bone_of_node[int(n)] for n in doc.skins[s].joints], dtype=np.int64)
        M = binds[s].model_from_bind
        if not (0 <= node.mesh < len(doc.meshes)):
            raise InputError(f"node {i} refers to mesh {node.mesh}, which does not exist", p)
        mesh = doc.meshes[node.mesh]
        for pi, prim in enumerate(mesh.primitives):
            what = f"mesh '{mesh.name or node.mesh}' primitive {pi}"
            mode = 4 if prim.mode is None else int(prim.mode)
            if mode not in _TRIANGLE_MODES:
                log.warning("%s: %s has mode %d (points/lines) and is ignored", p, what, mode)
                continue
            v, t, uv, jb, jw = _read_primitive(src, prim, what, len(skin_bone), mode)
            v = v @ M[:3, :3].T + M[:3, 3]
            if np.linalg.det(M[:3, :3]) < 0:
                t = t[:, [0, 2, 1]]
            verts.append(v)
            tris.append(t + offset)
            uvs.append(uv)
            n_uv_missing += uv is None
            skin_bones.append(skin_bone[jb])
            weights.append(jw)
            offset += len(v)
    if not verts:
        raise InputError("glTF skinned mesh has no triangle primitives", p)
    K = max(w.shape[1] for w in weights)
    skin_bones = [np.pad(b, ((0, 0), (0, K - b.shape[1]))) for b in skin_bones]
    weights = [np.pad(w, ((0, 0), (0, K - w.shape[1]))) for w in weights]
    if n_uv_missing and n_uv_missing < len(uvs):
        log.warning("%s: only some primitives have TEXCOORD_0; the model gets no UVs", p)
    return _SkinnedMesh(
        vertices=np.concatenate(verts),
        triangles=np.concatenate(tris).astype(np.int64),
        uvs=None if n_uv_missing else np.concatenate(uvs),
        skin_bones=np.concatenate(skin_bones).astype(np.int64),
        skin_weights=np.concatenate(weights),
    )


def _scene_nodes(doc: pygltflib.GLTF2) -> list[int]:
    """Nodes of the default scene (scene 0 if none is set; all nodes if there is no scene), depth first."""
    if doc.scenes:
        idx = doc.scene if doc.scene is not None and 0 <= doc.scene < len(doc.scenes) else 0
        stack = list(reversed(doc.scenes[idx].nodes or []))
    else:
        stack = [i for i in reversed(range(len(doc.nodes))) if i not in set(c for n in doc.nodes for c in (n.children or []))]
    out, seen = [], set()
    while stack:
        i = stack.pop()
        if i in seen or not (0 <= i < len(doc.nodes)):
            continue
        seen.add(i)
        out.append(i)
        stack.extend(reversed(doc.nodes[i].children or []))
    return out


def _unique_names(names: list[str]) -> list[str]:
    out, seen = [], set()
    for n in names:
        m, k = n, 1
        while m in seen:
            k += 1
            m = f"{n}#{k}"
        seen.add(m)
        out.append(m)
    return out


def _read_primitive(src: _Source, prim, what: str, n_joints: int, mode: int):
    """Positions (V,3), triangles (T,3) local, uvs (V,2)|None, joints (V,K) local joint ids, weights (V,K)."""
    p = src.path
    attrs = prim.attributes
    if attrs.POSITION is None:
        raise InputError(f"{what} has no POSITION", p)
    v = _read_accessor(src, attrs.POSITION, f"{what} POSITION")
    if v.shape[1] != 3:
        raise InputError(f"{what}: POSITION must be VEC3", p)
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
        raise InputError(f"{what}: POSITION has NaN or inf values (vertex {bad})", p)
    nv = len(v)
    if prim.indices is not None:
        idx = _read_accessor(src, prim.indices, f"{what} indices")[:, 0].astype(np.int64)
    else:
        idx = np.arange(nv, dtype=np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= nv):
        raise InputError(f"{what}: triangle index out of range (0..{nv - 1})", p)
    tris = _triangles_from(idx, mode)
    uv = None
    if attrs.TEXCOORD_0 is not None:
        uv = _read_accessor(src, attrs.TEXCOORD_0, f"{what} TEXCOORD_0")
        if uv.shape != (nv, 2):
            raise InputError(f"{what}: TEXCOORD_0 must be VEC2 with one entry per vertex", p)
    sets = []
    k = 0
    while True:
        j_acc = getattr(attrs, f"JOINTS_{k}", None) if k < 2 else _extra_attr(attrs, f"JOINTS_{k}")
        w_acc = getattr(attrs, f"WEIGHTS_{k}", None) if k < 2 else _extra_attr(attrs, f"WEIGHTS_{k}")
        if j_acc is None and w_acc is None:
            break
        if j_acc is None or w_acc is None:
            raise InputError(f"{what}: JOINTS_{k} and WEIGHTS_{k} must come together", p)
        jj = _read_accessor(src, j_acc, f"{what} JOINTS_{k}")
        ww = _read_accessor(src, w_acc, f"{what} WEIGHTS_{k}").astype(np.float64)
        if jj.shape != (nv, 4) or ww.shape != (nv, 4):
            raise InputError(f"{what}: JOINTS_{k}/WEIGHTS_{k} must be VEC4 with one entry per vertex", p)
        sets.append((jj.astype(np.int64), ww))
        k += 1
    if not sets:
        raise InputError(f"{what} has no JOINTS_0/WEIGHTS_0 skin attributes", p)
    jb = np.concatenate([s[0] for s in sets], axis=1)
    jw = np.concatenate([s[1] for s in sets], axis=1)
    if not np.all(np.isfinite(jw)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(jw), axis=1))[0])
        raise InputError(f"{what}: skin weights have NaN or inf values (vertex {bad})", p)
    if np.any(jw < -_WEIGHT_NOISE):
        bad = int(np.flatnonzero(np.any(jw < -_WEIGHT_NOISE, axis=1))[0])
        raise InputError(f"{what}: negative skin weight (vertex {bad})", p)
    jw = np.maximum(jw, 0.0)
    used = jw > 0
    if np.any(used & ((jb < 0) | (jb >= n_joints))):
        bad = int(np.flatnonzero(np.any(used & ((jb < 0) | (jb >= n_joints)), axis=1))[0])
        raise InputError(f"{what}: skin joint index out of range 0..{n_joints - 1} (vertex {bad})", p)
    jb = np.where(used, jb, 0)
    total = jw.sum(axis=1)
    if np.any(total <= 0):
        bad = int(np.flatnonzero(total <= 0)[0])
        raise InputError(f"{what}: vertex {bad} has all skin weights zero", p)
    return v, tris, uv, jb, jw / total[:, None]


def _extra_attr(attrs, name: str):
    """Attribute beyond the fields pygltflib declares (JOINTS_2, ...), or None."""
    return getattr(attrs, name, None) or (attrs.__dict__.get(name) if hasattr(attrs, "__dict__") else None)
