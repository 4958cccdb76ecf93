"""Triangle-mesh topology (pure numpy): welding coincident vertices, the edges of a triangle list."""

from __future__ import annotations

import numpy as np

from skintrack.errors import InputError


def weld_map(positions: np.ndarray) -> np.ndarray:
    """(V,) int64 representative (smallest index) of each vertex's group of identical positions.

    Args:
        positions: (V, 3) float64 vertex positions in any frame (meshes are split at UV seams;
            welding restores their topology).
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InputError(f"positions must have shape (V, 3), got {pos.shape}")
    _, first, inverse = np.unique(pos, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)].astype(np.int64)


def mesh_edges(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique edges of a triangle list and the edge of each triangle side.

    Args:
        triangles: (T, 3) int vertex indices.
    Returns:
        (edges (E, 2) int64, each unordered edge once with the smaller index first;
         halfedge_edge (3T,) int64: side k of triangle t, joining corners k and k + 1 mod 3, is row 3 t + k).
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    sides = np.stack([tris, np.roll(tris, -1, axis=1)], axis=2).reshape(-1, 2)
    sides.sort(axis=1)
    edges, halfedge_edge = np.unique(sides, axis=0, return_inverse=True)
    return edges.reshape(-1, 2), halfedge_edge.reshape(-1).astype(np.int64)
