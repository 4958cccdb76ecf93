"""`Rig`: a skinned triangle mesh over a bone hierarchy, as imported, before reduction to tracked bones.

This is the common currency of the importers (`skintrack.model.gltf`, the built-in procedural subject)
and of rig reduction. All arrays are in the model frame (see `skintrack.conventions`), metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Rig:
    """A skinned mesh over a bone tree.

    Attributes:
        bone_names: (B,) unique bone names.
        parents: (B,) int64, index of each bone's parent, -1 for a root; parents[b] < b (topological).
        model_from_bone_rest: (B, 4, 4) float64, bind pose of each bone (origin at its head).
        vertices_rest: (V, 3) float64, rest (bind) positions in the model frame.
        triangles: (T, 3) int64 vertex indices, counter-clockwise seen from outside.
        uvs: (V, 2) float64 texture coordinates in [0, 1] (glTF convention: v down), or None.
        skin_bones: (V, K) int64 bone index of each influence.
        skin_weights: (V, K) float64 weights, >= 0, each row summing to 1.
        source: where it came from (a path or "builtin"), for messages.
    """

    bone_names: tuple[str, ...]
    parents: np.ndarray
    model_from_bone_rest: np.ndarray
    vertices_rest: np.ndarray
    triangles: np.ndarray
    uvs: np.ndarray | None
    skin_bones: np.ndarray
    skin_weights: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        # A rig is shared (cached models, reshaped copies that keep its skin): its arrays are frozen
        # here, whichever importer made them, so every rig reaches the numba kernels with the same
        # array types (one compiled specialisation, not one per importer).
        for a in (self.parents, self.model_from_bone_rest, self.vertices_rest, self.triangles, self.uvs,
                  self.skin_bones, self.skin_weights):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False

    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices_rest.shape[0])

    def bone_index(self, name: str) -> int:
        """Index of bone `name` (KeyError if absent)."""
        return self.bone_names.index(name)

    def joints_rest(self) -> np.ndarray:
        """(B, 3) float64 bone heads at rest, model frame."""
        return self.model_from_bone_rest[:, :3, 3].copy()
