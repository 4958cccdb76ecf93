"""Mesh decimation for tracking: fewer triangles over a subset of the original vertices.

The tracker renders the model several times per frame to find its outline; a coarser mesh renders
faster. `decimate` removes vertices by half-edge collapses (a vertex u moves onto a neighbour v, which
stays where it is) in the order of a quadric error (Garland & Heckbert 1997) plus a skin-weight term,
so every kept vertex is an original vertex, with its own position and skin weights: the decimated
mesh is just another triangle list over the same `BodyModel`, and nothing is interpolated.

A collapse is refused when it would make the surface non-manifold (the link condition), flip or
flatten a triangle. The input must be a closed, welded, manifold triangle mesh (`weld_triangles`
welds a mesh split at UV seams).
"""

from __future__ import annotations

import hashlib
import heapq
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.geometry.mesh import mesh_edges, weld_map

log = logging.getLogger(__name__)

#: Bump when the algorithm changes (part of the cache key).
ALGORITHM_VERSION = 1

#: Squared-distance equivalent (m^2) of a skin-weight difference of 1 between the two ends of a
#: collapsed edge: collapsing across a weight gradient moves the posed surface by about
#: |delta w| x (the two bones' relative motion, ~5 cm at a bent joint) over ~6 triangles.
WEIGHT_PENALTY_M2 = 6 * 0.05 ** 2

#: Smallest triangle quality 4 sqrt(3) area / sum(edge^2) (1 for equilateral) a collapse may create.
MIN_QUALITY = 0.08


def weld_triangles(triangles: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(T, 3) triangles with every vertex replaced by the smallest index at the same position.

    Args:
        triangles: (T, 3) int; positions: (V, 3) float64 (rest pose, any frame).
    """
    return weld_map(positions)[np.asarray(triangles, dtype=np.int64)]


def _plane_quadrics(pos: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(V, 4, 4) sum over each vertex's triangles of p p^T, p = (unit normal, -normal . corner)."""
    a, b, c = pos[tris[:, 0]], pos[tris[:, 1]], pos[tris[:, 2]]
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.maximum(length, 1e-300)
    p = np.concatenate([n, -np.sum(n * a, axis=1, keepdims=True)], axis=1)
    K = p[:, :, None] * p[:, None, :]
    Q = np.zeros((pos.shape[0], 4, 4))
    for k in range(3):
        np.add.at(Q, tris[:, k], K)
    return Q


def _collapse_costs(Q: np.ndarray, pos_h: np.ndarray, attr: np.ndarray | None, u: np.ndarray,
                    v: np.ndarray) -> np.ndarray:
    """Cost of moving each u onto its v: quadric error at v plus the attribute penalty."""
    q = Q[u] + Q[v]
    x = pos_h[v]
    cost = np.einsum("ni,nij,nj->n", x, q, x)
    if attr is not None:
        cost = cost + WEIGHT_PENALTY_M2 * np.sum((attr[u] - attr[v]) ** 2, axis=1)
    return np.maximum(cost, 0.0)


def _sub(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _quality(p0, p1, p2) -> float:
    """4 sqrt(3) area / sum(edge^2) of the triangle of corners p0, p1, p2 (3-tuples of floats; 1 for
    an equilateral one, 0 for a degenerate one). Plain floats: this runs once per candidate triangle,
    where numpy's per-call cost on 3-vectors was most of the decimation's time."""
    e1, e2, e3 = _sub(p1, p0), _sub(p2, p0), _sub(p2, p1)
    n = _cross(e1, e2)
    area2 = math.sqrt(_dot(n, n))
    s = _dot(e1, e1) + _dot(e2, e2) + _dot(e3, e3)
    return 0.0 if s == 0.0 else 2.0 * math.sqrt(3.0) * area2 / s


@dataclass(frozen=True, eq=False)
class _Collapses:
    """The mesh while half-edges are collapsed (its arrays and sets updated in place by `_collapse`).

    Attributes:
        points: (V,) 3-tuples of floats, the vertex positions (never moved), for the per-triangle tests.
        pos_h: (V, 4) float64 the same, homogeneous.
        attr: (V, A) float64 per-vertex attributes, or None.
        Q: (V, 4, 4) float64 accumulated plane quadric of each vertex.
        faces: (T, 3) int64 triangles, their corners rewritten by the collapses.
        face_alive: (T,) bool triangles not yet removed.
        vf: (V,) set of the alive triangles around each vertex.
        version: (V,) int64 collapses each vertex has received (stale heap entries carry an older one).
        alive: (V,) bool vertices not yet collapsed away.
    """

    points: list[tuple[float, float, float]]
    pos_h: np.ndarray
    attr: np.ndarray | None
    Q: np.ndarray
    faces: np.ndarray
    face_alive: np.ndarray
    vf: list[set[int]]
    version: np.ndarray
    alive: np.ndarray

    def neighbours(self, x: int) -> set[int]:
        """Vertices sharing an alive triangle with vertex `x`."""
        out: set[int] = set()
        for f in self.vf[x]:
            out.update(self.faces[f].tolist())
        out.discard(x)
        return out


def decimate(
    positions: np.ndarray,
    triangles: np.ndarray,
    target_vertices: int,
    attributes: np.ndarray | None = None,
) -> np.ndarray:
    """Decimate a closed manifold mesh to about `target_vertices` vertices by half-edge collapses.

    Args:
        positions: (V, 3) float64 vertex positions (metres).
        triangles: (T, 3) int, welded (see `weld_triangles`), closed and manifold.
        target_vertices: stop when this many vertices are left (fewer collapses happen when every
            remaining one is refused).
        attributes: (V, A) float64 per-vertex values collapses should not cross (dense skin
            weights), or None.
    Returns:
        (T', 3) int64 triangles over a subset of the original vertex indices, same orientation.
    """
    pos, tris, used, edges = _checked_mesh(positions, triangles)
    if target_vertices >= len(used):
        return tris.copy()
    attr = None if attributes is None else np.asarray(attributes, dtype=np.float64)
    state = _start_collapses(pos, tris, used, attr)
    heap = _edge_heap(state, edges)
    n_alive = len(used)
    while heap and n_alive > target_vertices:
        _, u, v, vu, vv = heapq.heappop(heap)
        if not (state.alive[u] and state.alive[v]) or state.version[u] != vu or state.version[v] != vv:
            continue
        shared = _allowed_collapse(state, u, v)
        if shared is None:
            continue
        _collapse(state, u, v, shared)
        n_alive -= 1
        _push_ring(heap, state, v)
    return state.faces[state.face_alive].copy()


def _checked_mesh(positions: np.ndarray,
                  triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mesh as arrays, refused unless closed and manifold.

    Args:
        positions: (V, 3) float vertex positions; triangles: (T, 3) int vertex indices.
    Returns:
        pos (V, 3) float64, tris (T, 3) int64, used (U,) int64 sorted vertices of the triangles,
        edges (E, 2) int64 (`mesh_edges`).
    """
    pos = np.asarray(positions, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InputError(f"positions must have shape (V, 3), got {pos.shape}")
    if tris.size and (tris.min() < 0 or tris.max() >= len(pos)):
        raise InputError("triangle indices out of range")
    used = np.unique(tris)
    edges, halfedge_edge = mesh_edges(tris)
    if np.any(np.bincount(halfedge_edge, minlength=len(edges)) != 2):
        raise InputError("decimation needs a closed manifold mesh (every edge shared by two triangles)")
    return pos, tris, used, edges


def _start_collapses(pos: np.ndarray, tris: np.ndarray, used: np.ndarray, attr: np.ndarray | None) -> _Collapses:
    """The state before any collapse: plane quadrics, the triangles around each vertex, `used` (U,) alive.

    Args:
        pos: (V, 3) float64; tris: (T, 3) int64; attr: (V, A) float64 or None.
    """
    faces = tris.copy()
    vf: list[set[int]] = [set() for _ in range(len(pos))]
    for t, (a, b, c) in enumerate(faces.tolist()):
        vf[a].add(t)
        vf[b].add(t)
        vf[c].add(t)
    alive = np.zeros(len(pos), dtype=bool)
    alive[used] = True
    return _Collapses(points=[tuple(p) for p in pos.tolist()], pos_h=np.concatenate([pos, np.ones((len(pos), 1))], axis=1),
                      attr=attr, Q=_plane_quadrics(pos, tris), faces=faces, face_alive=np.ones(len(faces), dtype=bool),
                      vf=vf, version=np.zeros(len(pos), dtype=np.int64), alive=alive)


def _edge_heap(state: _Collapses, edges: np.ndarray) -> list[tuple[float, int, int, int, int]]:
    """Heap of (cost, u, v, version of u, version of v) for both half-edges of each of `edges` (E, 2) int64."""
    u0 = np.concatenate([edges[:, 0], edges[:, 1]])
    v0 = np.concatenate([edges[:, 1], edges[:, 0]])
    costs = _collapse_costs(state.Q, state.pos_h, state.attr, u0, v0)
    heap = [(c, int(a), int(b), 0, 0) for c, a, b in zip(costs.tolist(), u0.tolist(), v0.tolist())]
    heapq.heapify(heap)
    return heap


def _allowed_collapse(state: _Collapses, u: int, v: int) -> set[int] | None:
    """The two triangles of edge (u, v) when u may move onto v, else None.

    Refused: (u, v) no longer an edge of two triangles, the link condition broken, a tetrahedron, or a
    triangle moved with u that would flip or fall below `MIN_QUALITY`.
    """
    shared = state.vf[u] & state.vf[v]
    if len(shared) != 2:
        return None  # not an edge any more, or a collapse that would pinch the surface
    nu, nv = state.neighbours(u), state.neighbours(v)
    if len(nu & nv) != 2 or len(nu) <= 3 or len(nv) <= 3:
        return None  # link condition; and never collapse a tetrahedron
    pos = state.points
    moved_to = pos[v]
    for f in state.vf[u] - shared:
        old = [pos[x] for x in state.faces[f].tolist()]
        new = [moved_to if x == u else p for x, p in zip(state.faces[f].tolist(), old)]
        n_old = _cross(_sub(old[1], old[0]), _sub(old[2], old[0]))
        n_new = _cross(_sub(new[1], new[0]), _sub(new[2], new[0]))
        if _dot(n_old, n_new) <= 0.0 or _quality(new[0], new[1], new[2]) < MIN_QUALITY:
            return None
    return shared


def _collapse(state: _Collapses, u: int, v: int, shared: set[int]) -> None:
    """Move vertex u onto v: the `shared` triangles go, u's other triangles take v, v takes u's quadric."""
    moved = state.vf[u] - shared
    for f in shared:
        state.face_alive[f] = False
        for x in state.faces[f].tolist():
            state.vf[x].discard(f)
    for f in moved:
        state.faces[f][state.faces[f] == u] = v
        state.vf[v].add(f)
    state.vf[u] = set()
    state.alive[u] = False
    state.Q[v] += state.Q[u]
    state.version[v] += 1


def _push_ring(heap: list[tuple[float, int, int, int, int]], state: _Collapses, v: int) -> None:
    """Push both half-edges between `v` and each of its neighbours, with their new costs and versions."""
    ring = np.fromiter(state.neighbours(v), dtype=np.int64)
    if len(ring):
        vs = np.full(len(ring), v)
        costs = _collapse_costs(state.Q, state.pos_h, state.attr, np.concatenate([vs, ring]),
                                np.concatenate([ring, vs]))
        c_out, c_in = costs[:len(ring)], costs[len(ring):]
        ver_v = int(state.version[v])
        for n, co, ci in zip(ring.tolist(), c_out.tolist(), c_in.tolist()):
            ver_n = int(state.version[n])
            heapq.heappush(heap, (co, v, n, ver_v, ver_n))
            heapq.heappush(heap, (ci, n, v, ver_n, ver_v))


def cache_dir() -> Path:
    """Where decimated meshes are kept between runs: $SKINTRACK_CACHE_DIR, else ~/.cache/skintrack."""
    env = os.environ.get("SKINTRACK_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "skintrack"


def decimate_cached(positions: np.ndarray, triangles: np.ndarray, target_vertices: int,
                    attributes: np.ndarray | None = None) -> np.ndarray:
    """`decimate`, remembered on disk under `cache_dir()` by a hash of its inputs.

    A cache that cannot be read or written is ignored (the mesh is decimated again).
    """
    h = hashlib.sha256()
    for a in (np.asarray(positions, np.float64), np.asarray(triangles, np.int64),
              np.zeros(0) if attributes is None else np.asarray(attributes, np.float64)):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(f"{target_vertices}/{ALGORITHM_VERSION}/{WEIGHT_PENALTY_M2}/{MIN_QUALITY}".encode())
    path = cache_dir() / f"decimated-{h.hexdigest()[:24]}.npy"
    try:
        cached = np.load(path)
        if cached.ndim == 2 and cached.shape[1] == 3:
            return cached.astype(np.int64)
    except (OSError, ValueError):
        pass
    result = decimate(positions, triangles, target_vertices, attributes)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.npy")
        np.save(tmp, result)
        os.replace(tmp, path)
    except OSError as e:
        log.debug("decimation cache not written (%s)", e)
    return result
