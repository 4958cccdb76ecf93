"""Polygonising an implicit surface: naive surface nets on a regular grid, smoothing and re-projection.

Vectorised numpy; used by the built-in subject (`skintrack.model.builtin`) to turn its signed distance
field into a closed triangle mesh.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse

#: Signed distance field at points: (N, 3) float64 -> (N,) float64, negative inside.
FieldFn = Callable[[np.ndarray], np.ndarray]


#: Cube corners (i, j, k) offsets in bit order: corner c has offset ((c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1).
_CORNERS = np.array([[(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)])


def _ambiguous_patterns() -> np.ndarray:
    """(256,) bool: corner sign patterns whose inside or outside corners are not edge-connected.

    In such a cell the surface has more than one sheet, which one surface-nets vertex cannot
    represent (it would make a non-manifold edge or vertex).
    """
    neighbours = [[c ^ (1 << a) for a in range(3)] for c in range(8)]

    def components(members: list[int]) -> int:
        seen: set[int] = set()
        count = 0
        for start in members:
            if start in seen:
                continue
            count += 1
            stack = [start]
            while stack:
                c = stack.pop()
                if c in seen:
                    continue
                seen.add(c)
                stack.extend(n for n in neighbours[c] if n in members and n not in seen)
        return count

    table = np.zeros(256, dtype=bool)
    for pattern in range(256):
        inside = [c for c in range(8) if pattern >> c & 1]
        outside = [c for c in range(8) if not pattern >> c & 1]
        table[pattern] = components(inside) > 1 or components(outside) > 1
    return table


_AMBIGUOUS = _ambiguous_patterns()


def disambiguate(values: np.ndarray, max_rounds: int = 20) -> np.ndarray:
    """Copy of `values` (nx, ny, nz) with the fewest samples nudged so that no cell is ambiguous.

    In every cell whose corner signs make more than one surface sheet (a sliver thinner than a
    cell, or two sheets touching), the corner closest to the surface (smallest |value|) changes sign
    (to a tiny value), which removes the sliver or joins the sheets. Repeated until no cell is left.

    Raises:
        RuntimeError: if cells are still ambiguous after `max_rounds` rounds.
    """
    v = values.copy()
    nx, ny, nz = v.shape
    for _ in range(max_rounds):
        inside = v < 0.0
        pattern = np.zeros((nx - 1, ny - 1, nz - 1), dtype=np.int64)
        for c, (i, j, k) in enumerate(_CORNERS):
            pattern |= inside[i:nx - 1 + i, j:ny - 1 + j, k:nz - 1 + k].astype(np.int64) << c
        bad = np.argwhere(_AMBIGUOUS[pattern])
        if bad.size == 0:
            return v
        corner_ijk = bad[:, None, :] + _CORNERS[None, :, :]
        corner_values = v[corner_ijk[..., 0], corner_ijk[..., 1], corner_ijk[..., 2]]
        pick = np.argmin(np.abs(corner_values), axis=1)
        target = np.unique(corner_ijk[np.arange(bad.shape[0]), pick], axis=0)
        old = v[target[:, 0], target[:, 1], target[:, 2]]
        v[target[:, 0], target[:, 1], target[:, 2]] = np.where(old < 0.0, 1e-9, -1e-9)
    raise RuntimeError(f"surface nets: cells still ambiguous after {max_rounds} rounds")


def surface_nets(values: np.ndarray, origin: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of the zero level set of a sampled field (naive surface nets).

    One vertex per grid cell that the surface crosses (the mean of the crossings on the cell's edges),
    one quad (two triangles, split along the shorter diagonal) per crossed grid edge.

    Args:
        values: (nx, ny, nz) float64, field at origin + cell * (i, j, k); negative inside. The surface
            must not reach the outermost layer of samples (pad the grid), and no cell may be
            ambiguous (see `disambiguate`) for the mesh to be a closed 2-manifold.
        origin: (3,) float64 position of sample (0, 0, 0), same frame as the output.
        cell: grid spacing (same unit as the output).

    Returns:
        vertices (V, 3) float64 and triangles (T, 3) int64, counter-clockwise seen from outside
        (where the field is positive).
    """
    inside = values < 0.0
    shape = np.array(values.shape)
    cells_shape = tuple(shape - 1)
    n_cells = int(np.prod(cells_shape))
    sums = np.zeros((n_cells, 3))
    counts = np.zeros(n_cells)
    edges_per_axis = []
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        crossing = inside[tuple(lo)] != inside[tuple(hi)]
        ijk = np.argwhere(crossing)
        f0 = values[tuple(lo)][crossing]
        f1 = values[tuple(hi)][crossing]
        t = f0 / (f0 - f1)
        point = ijk.astype(np.float64)
        point[:, axis] += t
        point = origin + cell * point
        others = [a for a in range(3) if a != axis]
        for d0 in (0, 1):
            for d1 in (0, 1):
                c = ijk.copy()
                c[:, others[0]] -= d0
                c[:, others[1]] -= d1
                ok = np.all((c >= 0) & (c < np.array(cells_shape)), axis=1)
                flat = np.ravel_multi_index(c[ok].T, cells_shape)
                counts += np.bincount(flat, minlength=n_cells)
                for k in range(3):
                    sums[:, k] += np.bincount(flat, weights=point[ok, k], minlength=n_cells)
        edges_per_axis.append((ijk, inside[tuple(lo)][crossing]))
    active = counts > 0
    vertex_of_cell = np.full(n_cells, -1, dtype=np.int64)
    vertex_of_cell[active] = np.arange(int(active.sum()))
    vertices = sums[active] / counts[active, None]

    quads = []
    for axis, (ijk, inner_low) in enumerate(edges_per_axis):
        a1, a2 = (axis + 1) % 3, (axis + 2) % 3
        # Around an edge along `axis`, cells at offsets (a1, a2) in -(1,1), -(0,1), 0, -(1,0) run
        # counter-clockwise seen from +axis (a1, a2, axis is a right-handed permutation).
        corners = []
        for d1, d2 in ((1, 1), (0, 1), (0, 0), (1, 0)):
            c = ijk.copy()
            c[:, a1] -= d1
            c[:, a2] -= d2
            corners.append(vertex_of_cell[np.ravel_multi_index(c.T, cells_shape)])
        q = np.stack(corners, axis=1)
        q[~inner_low] = q[~inner_low][:, ::-1]
        quads.append(q)
    q = np.concatenate(quads, axis=0)
    d02 = np.sum((vertices[q[:, 0]] - vertices[q[:, 2]]) ** 2, axis=1)
    d13 = np.sum((vertices[q[:, 1]] - vertices[q[:, 3]]) ** 2, axis=1)
    split02 = d02 <= d13
    tri_a = np.where(split02[:, None], q[:, [0, 1, 2]], q[:, [0, 1, 3]])
    tri_b = np.where(split02[:, None], q[:, [0, 2, 3]], q[:, [1, 2, 3]])
    triangles = np.concatenate([tri_a, tri_b], axis=0).astype(np.int64)
    return vertices, triangles


def vertex_neighbours(triangles: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges as (rows (E2,), cols (E2,)) int64, both directions, sorted by row."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]], axis=0)
    e = np.concatenate([e, e[:, ::-1]], axis=0)
    key = np.unique(e[:, 0] * n_vertices + e[:, 1])
    return key // n_vertices, key % n_vertices


def umbrella_operator(triangles: np.ndarray, n_vertices: int) -> scipy.sparse.csr_matrix:
    """(V, V) sparse matrix whose product with per-vertex values (V, C) averages each vertex's neighbours."""
    rows, cols = vertex_neighbours(triangles, n_vertices)
    degree = np.bincount(rows, minlength=n_vertices).astype(np.float64)
    weights = 1.0 / np.maximum(degree, 1.0)[rows]
    return scipy.sparse.csr_matrix((weights, (rows, cols)), shape=(n_vertices, n_vertices))


def project_to_surface(points: np.ndarray, field: FieldFn, step: float, iterations: int = 3) -> np.ndarray:
    """Move `points` (N, 3) float64 onto the zero level set by Newton steps along the field gradient.

    The gradient is taken by forward differences with spacing `step`. Each step is clamped to
    `4 * step` so that a point never jumps onto another part of the surface.
    """
    offsets = np.concatenate([np.zeros((1, 3)), np.eye(3) * step])
    p = points.copy()
    for _ in range(iterations):
        samples = field((p[:, None, :] + offsets[None]).reshape(-1, 3)).reshape(-1, 4)
        f = samples[:, 0]
        grad = (samples[:, 1:] - f[:, None]) / step
        g2 = np.maximum(np.sum(grad * grad, axis=1), 1e-12)
        move = -(f / g2)[:, None] * grad
        length = np.linalg.norm(move, axis=1)
        scale = np.minimum(1.0, 4.0 * step / np.maximum(length, 1e-300))
        p = p + move * scale[:, None]
    return p


def smooth_on_surface(vertices: np.ndarray, triangles: np.ndarray, field: FieldFn, step: float,
                      rounds: int = 3, relax: float = 0.5) -> np.ndarray:
    """Relax vertex spacing (umbrella smoothing) while keeping the vertices on the implicit surface.

    Args:
        vertices: (V, 3) float64 initial positions near the surface.
        triangles: (T, 3) int64.
        field: the signed distance field the surface is the zero set of.
        step: finite-difference spacing for the field gradient (about a tenth of the grid cell).
        rounds: smoothing + re-projection rounds.
        relax: fraction of the way each vertex moves towards its neighbours' mean per round.

    Returns:
        (V, 3) float64 positions on the surface.
    """
    average = umbrella_operator(triangles, vertices.shape[0])
    v = project_to_surface(vertices, field, step)
    for _ in range(rounds):
        v = v + relax * (average @ v - v)
        v = project_to_surface(v, field, step)
    return v


def edge_use_counts(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every directed edge of `triangles` (T, 3): how often it and its reverse occur.

    Returns (same (3T,), reverse (3T,)) int64; a closed, consistently oriented 2-manifold has
    same == 1 and reverse == 1 everywhere.
    """
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]], axis=0)
    n = int(triangles.max()) + 1
    key = e[:, 0] * n + e[:, 1]
    rkey = e[:, 1] * n + e[:, 0]
    uniq, counts = np.unique(key, return_counts=True)
    same = counts[np.searchsorted(uniq, key)]
    pos = np.searchsorted(uniq, rkey)
    pos = np.minimum(pos, uniq.size - 1)
    reverse = np.where(uniq[pos] == rkey, counts[pos], 0)
    return same, reverse
