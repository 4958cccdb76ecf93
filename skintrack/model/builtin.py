"""The built-in procedural subject: a skinned human generated from a body plan, no data files needed.

`build_builtin_rig(height, resolution)` returns a `Rig` over exactly the tracked skeleton of the
paper's 46-DoF structure, with the bone names of the Anny rig (so the DoF spec format and retargeting
maps are shared; its spec is ``skintrack/data/builtin_46dof.yaml``; ``load_model("builtin")`` in
`skintrack.model.load` builds the BodyModel).

Conventions as the shared Anny models (`skintrack.conventions`): metres, +Y up, facing +Z, the
subject's left at +X, A-pose (arms 45 degrees down), the root (pelvis) joint at the origin, the soles
on the floor below it. Bone frames: origin at the bone's head (its joint), local +Y along the bone
towards its child; +X the subject's left for the spine, legs and feet (so a knee flexes about +X,
the shin swinging backwards), +Z forward for the clavicles and arms (so an elbow flexes about the
bone's +X, the forearm swinging forwards); the root's frame is Anny's (+X left, +Y backward, +Z up).

How it is made: the body plan (`skintrack.model._builtin_shape`) is a smooth union of round cones and
ellipsoids around the joints, each owned by a bone; its zero level set is polygonised with surface nets
and relaxed on the surface (`skintrack.model._builtin_mesh`). Skin weights fall off with the distance
to each bone's primitives (only the owning bone and its tree neighbours), diffused over the mesh and
cut to the 4 largest. UVs: one cylindrical chart per body part packed in a 4 x 3 atlas; vertices on
chart seams are duplicated (identical positions and weights).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError
from skintrack.model import _builtin_mesh as mesh
from skintrack.model import _builtin_shape as shape
from skintrack.model.rig import Rig

#: Skin influences per vertex.
MAX_INFLUENCES = 4

#: Default grid cell (metres, of the generated subject): about 11k vertices for a 1.70 m subject.
DEFAULT_RESOLUTION = 0.015

#: Accepted ranges of the arguments (metres).
HEIGHT_RANGE = (0.5, 2.5)
RESOLUTION_RANGE = (0.004, 0.05)

#: Skin-weight fall-off length (metres, reference subject) and mesh diffusion rounds.
_WEIGHT_FALLOFF = 0.025
_WEIGHT_DIFFUSION_ROUNDS = 20


@dataclass(frozen=True)
class _Bone:
    name: str
    parent: str | None
    tail: str  # landmark the bone's +Y points at
    frame: str  # "root", "lateral" (+X towards the subject's left) or "frontal" (+Z forward)


def _skeleton() -> tuple[_Bone, ...]:
    bones = [
        _Bone("root", None, "spine05", "root"),
        _Bone("spine05", "root", "spine03", "lateral"),
        _Bone("spine03", "spine05", "spine01", "lateral"),
        _Bone("spine01", "spine03", "neck01", "lateral"),
        _Bone("neck01", "spine01", "head", "lateral"),
        _Bone("head", "neck01", "head_top", "lateral"),
    ]
    for s in ("L", "R"):
        bones += [
            _Bone(f"clavicle.{s}", "spine01", f"upperarm01.{s}", "frontal"),
            _Bone(f"upperarm01.{s}", f"clavicle.{s}", f"lowerarm01.{s}", "frontal"),
            _Bone(f"lowerarm01.{s}", f"upperarm01.{s}", f"wrist.{s}", "frontal"),
            _Bone(f"wrist.{s}", f"lowerarm01.{s}", f"hand_tip.{s}", "frontal"),
        ]
    for s in ("L", "R"):
        bones += [
            _Bone(f"upperleg01.{s}", "root", f"lowerleg01.{s}", "lateral"),
            _Bone(f"lowerleg01.{s}", f"upperleg01.{s}", f"foot.{s}", "lateral"),
            _Bone(f"foot.{s}", f"lowerleg01.{s}", f"toe1-1.{s}", "lateral"),
            _Bone(f"toe1-1.{s}", f"foot.{s}", f"toe_tip.{s}", "lateral"),
        ]
    return tuple(bones)


#: The skeleton, in topological order (parents before children).
SKELETON = _skeleton()
BONE_NAMES: tuple[str, ...] = tuple(b.name for b in SKELETON)


def build_builtin_rig(height: float = 1.70, resolution: float = DEFAULT_RESOLUTION) -> Rig:
    """The built-in procedural subject as a `Rig` (deterministic; cached, arrays read-only).

    Args:
        height: stature in metres (floor to the top of the head), within `HEIGHT_RANGE`.
        resolution: grid cell of the polygonisation in metres of the generated subject, within
            `RESOLUTION_RANGE`; the vertex count grows as (height / resolution)^2.

    Returns:
        Rig with `BONE_NAMES`, its mesh closed and counter-clockwise from outside, UVs in [0, 1],
        4 skin influences per vertex; `source` is "builtin".

    Raises:
        InputError: if an argument is not a finite number in its range.
    """
    height = _checked(height, "height", HEIGHT_RANGE)
    resolution = _checked(resolution, "resolution", RESOLUTION_RANGE)
    return _build(height, resolution)


def _checked(value: object, what: str, bounds: tuple[float, float]) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"builtin subject: {what} must be a number, got {value!r}") from None
    if not (np.isfinite(x) and bounds[0] <= x <= bounds[1]):
        raise InputError(f"builtin subject: {what} must be in [{bounds[0]:g}, {bounds[1]:g}] m, got {value!r}")
    return x


@functools.lru_cache(maxsize=4)
def _build(height: float, resolution: float) -> Rig:
    prims = shape.body_primitives(neck_bone="neck01")
    packed = shape.pack_primitives(prims)
    scale_guess = height / shape.REFERENCE_HEIGHT
    cell = resolution / scale_guess

    def field(points: np.ndarray) -> np.ndarray:
        return shape.field_at(packed, points)

    vertices, triangles = _polygonise(prims, field, cell)
    bone_index = {n: i for i, n in enumerate(BONE_NAMES)}
    parents = np.array([-1 if b.parent is None else bone_index[b.parent] for b in SKELETON], dtype=np.int64)
    skin_bones, skin_weights = skin_weights_from_primitives(prims, parents, vertices, triangles)
    landmarks = shape.joint_positions()
    vertices, triangles, uvs, keep = cylindrical_atlas(vertices, triangles, skin_bones[:, 0], landmarks)
    skin_bones, skin_weights = skin_bones[keep], skin_weights[keep]

    origin = landmarks["root"]
    scale = height / float(np.ptp(vertices[:, 1]))
    model_from_bone_rest = bone_frames(landmarks)
    model_from_bone_rest[:, :3, 3] = (model_from_bone_rest[:, :3, 3] - origin) * scale
    vertices = (vertices - origin) * scale
    arrays = (parents, model_from_bone_rest, vertices, triangles, uvs, skin_bones, skin_weights)
    for a in arrays:
        a.flags.writeable = False
    return Rig(
        bone_names=BONE_NAMES,
        parents=parents,
        model_from_bone_rest=model_from_bone_rest,
        vertices_rest=vertices,
        triangles=triangles,
        uvs=uvs,
        skin_bones=skin_bones,
        skin_weights=skin_weights,
        source="builtin",
    )


def _polygonise(prims: tuple[shape.Primitive, ...], field: mesh.FieldFn,
                cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed mesh (vertices (V, 3), triangles (T, 3)) of the body plan's surface, grid cell `cell`."""
    lo = np.min([p.bounds()[0] for p in prims], axis=0) - 3.0 * cell - 0.03
    hi = np.max([p.bounds()[1] for p in prims], axis=0) + 3.0 * cell + 0.03
    counts = np.ceil((hi - lo) / cell).astype(np.int64) + 1
    axes = [lo[i] + cell * np.arange(counts[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = mesh.disambiguate(field(grid).reshape(tuple(counts)))
    vertices, triangles = mesh.surface_nets(values, lo, cell)
    vertices = mesh.smooth_on_surface(vertices, triangles, field, step=0.1 * cell)
    return vertices, triangles


def bone_frames(landmarks: dict[str, np.ndarray]) -> np.ndarray:
    """(B, 4, 4) float64 model_from_bone_rest of `SKELETON` from the landmarks (reference frame)."""
    out = np.zeros((len(SKELETON), 4, 4))
    out[:, 3, 3] = 1.0
    for i, bone in enumerate(SKELETON):
        head = landmarks[bone.name]
        if bone.frame == "root":
            rot = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        else:
            y = landmarks[bone.tail] - head
            y = y / np.linalg.norm(y)
            if bone.frame == "lateral":
                x = np.array([1.0, 0.0, 0.0]) - y[0] * y
                x /= np.linalg.norm(x)
                rot = np.stack([x, y, np.cross(x, y)], axis=1)
            else:
                z = np.array([0.0, 0.0, 1.0]) - y[2] * y
                z /= np.linalg.norm(z)
                rot = np.stack([np.cross(y, z), y, z], axis=1)
        out[i, :3, :3] = rot
        out[i, :3, 3] = head
    return out


def skin_weights_from_primitives(prims: tuple[shape.Primitive, ...], parents: np.ndarray, vertices: np.ndarray,
                                 triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smooth skin weights from the distances to each bone's primitives.

    A vertex is owned by the bone with the nearest primitive; it may be influenced by that bone, its
    parent and its children only (so that, e.g., one thigh never pulls the other), each with weight
    exp(-distance / fall-off). The weights are then diffused over the mesh (keeping to the allowed
    bones), cut to the `MAX_INFLUENCES` largest and renormalised.

    Args:
        prims: the body plan's primitives (their `bone` names are in `BONE_NAMES`).
        parents: (B,) int64 parent of each bone of `SKELETON`, -1 for the root.
        vertices: (V, 3) float64 rest positions, reference frame. triangles: (T, 3) int64.

    Returns:
        skin_bones (V, K) int64 (largest weight first) and skin_weights (V, K) float64, rows summing to 1.
    """
    n_bones = len(BONE_NAMES)
    dist = shape.bone_distances(prims, BONE_NAMES, vertices, reach=8.0 * _WEIGHT_FALLOFF)
    owner = np.argmin(dist, axis=1)
    allowed = np.eye(n_bones, dtype=bool)
    child = np.flatnonzero(parents >= 0)
    allowed[child, parents[child]] = True
    allowed[parents[child], child] = True
    mask = allowed[owner]
    w = np.where(mask, np.exp(-np.maximum(dist, 0.0) / _WEIGHT_FALLOFF), 0.0)
    w /= w.sum(axis=1, keepdims=True)
    average = mesh.umbrella_operator(triangles, vertices.shape[0])
    for _ in range(_WEIGHT_DIFFUSION_ROUNDS):
        w = np.where(mask, 0.5 * w + 0.5 * (average @ w), 0.0)
        w /= w.sum(axis=1, keepdims=True)
    order = np.argsort(-w, axis=1, kind="stable")[:, :MAX_INFLUENCES]
    top = np.take_along_axis(w, order, axis=1)
    top /= top.sum(axis=1, keepdims=True)
    return order.astype(np.int64), top


@dataclass(frozen=True)
class _Chart:
    bones: tuple[str, ...]
    start: str  # landmark at v = 0
    end: str  # landmark at v = 1
    front: tuple[float, float, float]  # direction of u = 0.5 (the seam is opposite)


def _charts() -> tuple[_Chart, ...]:
    fwd, up = (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)
    charts = [
        _Chart(("root", "spine05", "spine03", "spine01", "clavicle.L", "clavicle.R"), "root", "neck01", fwd),
        _Chart(("neck01", "head"), "neck01", "head_top", fwd),
    ]
    for s in ("L", "R"):
        charts += [
            _Chart((f"upperarm01.{s}",), f"upperarm01.{s}", f"lowerarm01.{s}", fwd),
            _Chart((f"lowerarm01.{s}", f"wrist.{s}"), f"lowerarm01.{s}", f"hand_tip.{s}", fwd),
            _Chart((f"upperleg01.{s}",), f"upperleg01.{s}", f"lowerleg01.{s}", fwd),
            _Chart((f"lowerleg01.{s}",), f"lowerleg01.{s}", f"foot.{s}", fwd),
            _Chart((f"foot.{s}", f"toe1-1.{s}"), f"heel.{s}", f"toe_tip.{s}", up),
        ]
    return tuple(charts)


#: Atlas layout: charts in a grid of this many columns and rows, each tile inset by the padding.
_ATLAS_COLUMNS, _ATLAS_ROWS, _ATLAS_PADDING = 4, 3, 0.02


def cylindrical_atlas(vertices: np.ndarray, triangles: np.ndarray, main_bone: np.ndarray,
                      landmarks: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """UV atlas of cylindrical charts per body part, splitting vertices along chart seams.

    Each triangle takes the chart of most of its corners (by each vertex's main bone); a corner's UV is
    (angle about the chart's axis, position along it), normalised to the chart's tile. A triangle
    straddling a chart's angular seam gets its low-angle corners shifted by a full turn, so no
    triangle spans the tile. Each distinct (vertex, chart, shift) becomes one output vertex.

    Args:
        vertices: (V, 3) float64, triangles (T, 3) int64, main_bone (V,) int64 index into `BONE_NAMES`.
        landmarks: `_builtin_shape.joint_positions()` (same frame as `vertices`).

    Returns:
        vertices (V2, 3), triangles (T, 3), uvs (V2, 2) in [0, 1], source (V2,) int64: the input vertex
        each output vertex copies.
    """
    charts = _charts()
    chart_of_bone = np.zeros(len(BONE_NAMES), dtype=np.int64)
    for c, chart in enumerate(charts):
        for b in chart.bones:
            chart_of_bone[BONE_NAMES.index(b)] = c
    corner_chart = chart_of_bone[main_bone[triangles]]
    a, b, c = corner_chart[:, 0], corner_chart[:, 1], corner_chart[:, 2]
    tri_chart = np.where((b == c) & (a != b), b, a)
    corner = triangles.ravel()
    chart = np.repeat(tri_chart, 3)

    starts = np.array([landmarks[ch.start] for ch in charts])
    axes = np.array([landmarks[ch.end] for ch in charts]) - starts
    lengths = np.linalg.norm(axes, axis=1)
    axes /= lengths[:, None]
    fronts = np.array([ch.front for ch in charts])
    fronts -= np.sum(fronts * axes, axis=1, keepdims=True) * axes
    fronts /= np.linalg.norm(fronts, axis=1, keepdims=True)
    sides = np.cross(axes, fronts)
    rel = vertices[corner] - starts[chart]
    along = np.sum(rel * axes[chart], axis=1)
    angle = np.arctan2(np.sum(rel * sides[chart], axis=1), np.sum(rel * fronts[chart], axis=1))
    u = ((angle / (2.0 * np.pi) + 0.5) % 1.0).reshape(-1, 3)
    wrap = (u.max(axis=1) - u.min(axis=1)) > 0.5
    shifted = wrap[:, None] & (u < 0.5)
    u = (u + shifted).ravel()
    shifted = shifted.ravel()

    n_charts = len(charts)
    u_max = np.ones(n_charts)
    np.maximum.at(u_max, chart, u)
    v_lo = np.full(n_charts, np.inf)
    v_hi = np.full(n_charts, -np.inf)
    np.minimum.at(v_lo, chart, along)
    np.maximum.at(v_hi, chart, along)
    u_tile = u / u_max[chart]
    v_tile = (along - v_lo[chart]) / np.maximum(v_hi[chart] - v_lo[chart], 1e-9)
    inner = 1.0 - 2.0 * _ATLAS_PADDING
    col = chart % _ATLAS_COLUMNS
    row = chart // _ATLAS_COLUMNS
    uv = np.stack([(col + _ATLAS_PADDING + inner * u_tile) / _ATLAS_COLUMNS,
                   (row + _ATLAS_PADDING + inner * v_tile) / _ATLAS_ROWS], axis=1)

    key = (corner * n_charts + chart) * 2 + shifted
    uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    source = corner[first]
    return vertices[source], inverse.reshape(-1, 3).astype(np.int64), np.clip(uv[first], 0.0, 1.0), source
