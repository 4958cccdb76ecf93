"""A random synthetic Rig and DoF spec (no files) covering every kind of DoF, for the model tests."""

from __future__ import annotations

import numpy as np

from skintrack.geometry import so3
from skintrack.model.rig import Rig
from skintrack.model.spec import parse_spec

#: name, parent
BONES = [
    ("hips", -1),
    ("spine", 0),
    ("chest", 1),
    ("arm", 2),
    ("forearm", 3),
    ("hand", 4),
    ("finger", 5),
    ("leg", 0),
    ("shin", 7),
]


def random_rig(rng: np.random.Generator, n_vertices: int = 300, k: int = 4) -> Rig:
    B = len(BONES)
    parents = np.array([p for _, p in BONES], dtype=np.int64)
    rest = np.zeros((B, 4, 4))
    for b, p in enumerate(parents):
        local = np.eye(4)
        local[:3, :3] = so3.exp(rng.normal(size=3))
        local[:3, 3] = rng.normal(size=3) * 0.3
        rest[b] = local if p < 0 else rest[p] @ local
    home = rng.integers(0, B, size=n_vertices)
    verts = rest[home, :3, 3] + rng.normal(size=(n_vertices, 3)) * 0.2
    bones = np.empty((n_vertices, k), dtype=np.int64)
    bones[:, 0] = home
    bones[:, 1] = np.where(parents[home] >= 0, parents[home], home)  # parent influence
    bones[:, 2:] = rng.integers(0, B, size=(n_vertices, k - 2))
    weights = rng.uniform(0.05, 1.0, size=(n_vertices, k))
    weights /= weights.sum(axis=1, keepdims=True)
    tris = rng.integers(0, n_vertices, size=(50, 3))
    return Rig(
        bone_names=tuple(n for n, _ in BONES),
        parents=parents,
        model_from_bone_rest=rest,
        vertices_rest=verts,
        triangles=tris,
        uvs=None,
        skin_bones=bones,
        skin_weights=weights,
        source="synthetic",
    )


def _rot(name, axis, lo=-180, hi=180):
    return {"name": name, "kind": "rot", "axis": axis, "limits": [lo, hi]}


def _trans(name, axis):
    return {"name": name, "kind": "trans", "axis": axis, "limits": [-5, 5]}


SPEC = {
    "format": 1,
    "tracked": {
        "hips": [_trans("tx", "x"), _trans("ty", "y"), _trans("tz", "z"), _rot("rx", "x"), _rot("ry", "y"), _rot("rz", "z")],
        "spine": [_rot("flex", [1, 0.2, 0]), _rot("twist", [0, 1, 0.3])],
        "chest": [_rot("a", "x"), _rot("b", "-y"), _rot("c", [0.3, 0.4, 1.0])],
        "arm": [_rot("a", "x"), _rot("b", "y"), _rot("c", "z"), _trans("slide", [0.2, 1.0, 0.1])],
        "forearm": [_rot("flex", [0.1, 0.0, 1.0], 0, 150)],
        "hand": [],
        "leg": [_rot("a", "x"), _rot("b", "y"), _rot("c", "z")],
        "shin": [_rot("flex", "x", 0, 140)],
    },
}


def spec():
    return parse_spec(SPEC, "synthetic.yaml")
