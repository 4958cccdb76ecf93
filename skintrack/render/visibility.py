"""Visibility from a depth buffer: visible vertices, silhouette mask, contour (outline) vertices.

The tracker uses, per camera and frame, the vertices it can see (flow correspondences) and the
visible vertices on the outline of the rendered silhouette with the outline's outward 2D normal
(matched to the observed silhouette border).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from skintrack.errors import InputError
from skintrack.geometry.mesh import mesh_edges, weld_map
from skintrack.render.raster import Raster

#: Default depth tolerance of `visible_vertices`, relative to the vertex depth (1.2 cm at 3 m).
VISIBLE_REL_TOL = 4e-3
#: Default absolute part of the depth tolerance of `visible_vertices`, metres.
VISIBLE_ABS_TOL = 2e-3


def _check_verts(verts_px: np.ndarray) -> np.ndarray:
    verts = np.ascontiguousarray(verts_px, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise InputError(f"verts_px must have shape (V, 3), got {verts.shape}")
    return verts


def _check_triangles(triangles: np.ndarray, n_vertices: int) -> np.ndarray:
    tris = np.asarray(triangles)
    if tris.size == 0:
        tris = tris.reshape(0, 3)
    if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
        raise InputError(f"triangles must be an integer array of shape (T, 3), got {tris.dtype} {tris.shape}")
    if tris.size and (tris.min() < 0 or tris.max() >= n_vertices):
        raise InputError(f"triangle vertex indices must lie in [0, {n_vertices})")
    return np.ascontiguousarray(tris, dtype=np.int64)


def silhouette_mask(raster: Raster) -> np.ndarray:
    """(H, W) bool: pixels covered by the mesh."""
    return raster.tri_id >= 0


@numba.njit(cache=True, nogil=True)
def _visible_kernel(verts, depth, rel_tol, abs_tol, out):
    height, width = depth.shape
    for i in range(verts.shape[0]):
        u = verts[i, 0]
        v = verts[i, 1]
        z = verts[i, 2]
        if not (z > 0.0) or not (u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5):
            continue
        cu = int(np.floor(u + 0.5))
        cv = int(np.floor(v + 0.5))
        deepest = -np.inf
        for y in range(max(cv - 1, 0), min(cv + 2, height)):
            for x in range(max(cu - 1, 0), min(cu + 2, width)):
                deepest = max(deepest, depth[y, x])
        out[i] = z <= deepest + abs_tol + rel_tol * z


def visible_vertices(
    verts_px: np.ndarray,
    raster: Raster,
    *,
    rel_tol: float = VISIBLE_REL_TOL,
    abs_tol: float = VISIBLE_ABS_TOL,
) -> np.ndarray:
    """Vertices seen by the camera, judged against the depth buffer.

    A vertex is visible when it projects inside the image and z <= d_max + abs_tol + rel_tol * z,
    where d_max is the largest depth in the 3x3 neighbourhood of its pixel (+inf for background).
    Taking the neighbourhood's deepest pixel keeps the vertices on the silhouette's edge, where the
    depth changes fast from pixel to pixel or background is next door, and those beside an
    occluder's edge; the price is that hidden vertices within a pixel of such an edge count too.

    Args:
        verts_px: (V, 3) float64 [u, v, z_cam], as given to `rasterize`.
        raster: the mesh rasterized from these positions.
        rel_tol: depth tolerance relative to z_cam.
        abs_tol: absolute depth tolerance, metres.

    Returns:
        (V,) bool.
    """
    verts = _check_verts(verts_px)
    out = np.zeros(verts.shape[0], dtype=np.bool_)
    _visible_kernel(verts, raster.depth, float(rel_tol), float(abs_tol), out)
    return out


@dataclass(frozen=True, eq=False)
class EdgeAdjacency:
    """Edges of a triangle mesh after welding coincident vertices, and the triangles around each.

    Attributes:
        weld: (V,) int64, the representative (smallest index) of each vertex's group of coincident
            vertices (meshes are split at UV seams; welding restores their topology).
        edges: (E, 2) int64 welded vertex ids, each unordered edge once.
        halfedge_edge: (3T,) int64, the edge of each triangle side: side k of triangle t is row 3 t + k
            (side k joins corners k and k + 1 mod 3).
    """

    weld: np.ndarray
    edges: np.ndarray
    halfedge_edge: np.ndarray


def edge_adjacency(triangles: np.ndarray, positions: np.ndarray | None = None) -> EdgeAdjacency:
    """Build the welded edge structure used by `contour_vertices` (do it once per mesh).

    Args:
        triangles: (T, 3) int vertex indices.
        positions: (V, 3) float64 vertex positions in any frame (e.g. the rest pose); vertices with
            identical positions are welded. None: vertices are welded only by index.

    Returns:
        EdgeAdjacency.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n_vertices = int(tris.max()) + 1 if tris.size else 0
    if positions is not None:
        weld = weld_map(positions)
    else:
        weld = np.arange(n_vertices, dtype=np.int64)
    edges, halfedge_edge = mesh_edges(weld[tris])
    return EdgeAdjacency(weld=weld, edges=edges, halfedge_edge=halfedge_edge)


@dataclass(frozen=True, eq=False)
class ContourVertices:
    """Visible vertices on the outline of the rendered silhouette.

    Attributes:
        ids: (M,) int64 vertex indices (welded representatives, see `EdgeAdjacency.weld`).
        normals_px: (M, 2) float64 unit outward normals of the silhouette outline there, image (u, v).
    """

    ids: np.ndarray
    normals_px: np.ndarray


@numba.njit(cache=True, nogil=True)
def _silhouette_edge_vertices(verts, tris, halfedge_edge, edges, weld, visible, near):
    """Visible (welded) end points of edges between a front- and a back-facing triangle, or of one."""
    n_edges = edges.shape[0]
    n_front = np.zeros(n_edges, dtype=np.int32)
    n_back = np.zeros(n_edges, dtype=np.int32)
    n_all = np.zeros(n_edges, dtype=np.int32)
    for t in range(tris.shape[0]):
        i0, i1, i2 = tris[t, 0], tris[t, 1], tris[t, 2]
        area = (verts[i1, 0] - verts[i0, 0]) * (verts[i2, 1] - verts[i0, 1]) - (verts[i1, 1] - verts[i0, 1]) * (
            verts[i2, 0] - verts[i0, 0]
        )
        valid = verts[i0, 2] > near and verts[i1, 2] > near and verts[i2, 2] > near and np.isfinite(area)
        for k in range(3):
            e = halfedge_edge[3 * t + k]
            n_all[e] += 1
            if valid and area < 0:
                n_front[e] += 1
            elif valid and area > 0:
                n_back[e] += 1
    vis_welded = np.zeros(weld.shape[0], dtype=np.bool_)
    for i in range(visible.shape[0]):
        if visible[i]:
            vis_welded[weld[i]] = True
    chosen = np.zeros(weld.shape[0], dtype=np.bool_)
    for e in range(n_edges):
        if (n_front[e] > 0 and n_back[e] > 0) or (n_all[e] == 1 and n_front[e] + n_back[e] == 1):
            for k in range(2):
                if vis_welded[edges[e, k]]:
                    chosen[edges[e, k]] = True
    return np.nonzero(chosen)[0]


@numba.njit(cache=True, nogil=True)
def _outline_kernel(verts, ids, tri_id, max_dist, normal_radius, keep, normals):
    height, width = tri_id.shape
    reach = int(np.ceil(max_dist))
    r2_normal = normal_radius * normal_radius
    for j in range(ids.shape[0]):
        i = ids[j]
        u = verts[i, 0]
        v = verts[i, 1]
        if not (u >= -0.5 and u < width - 0.5 and v >= -0.5 and v < height - 0.5):
            continue
        cu = int(np.floor(u + 0.5))
        cv = int(np.floor(v + 0.5))
        # Near the outline: a background pixel centre within max_dist (outside the image is unknown).
        near_bg = False
        for y in range(max(cv - reach, 0), min(cv + reach + 1, height)):
            for x in range(max(cu - reach, 0), min(cu + reach + 1, width)):
                if tri_id[y, x] < 0 and (x - u) ** 2 + (y - v) ** 2 <= max_dist * max_dist:
                    near_bg = True
        if not near_bg:
            continue
        # Outward normal: from the covered pixels of a disc around the vertex towards the others.
        r = int(np.ceil(normal_radius))
        nu = 0.0
        nv = 0.0
        for y in range(max(cv - r, 0), min(cv + r + 1, height)):
            for x in range(max(cu - r, 0), min(cu + r + 1, width)):
                du = x - u
                dv = y - v
                if du * du + dv * dv > r2_normal:
                    continue
                sign = -1.0 if tri_id[y, x] >= 0 else 1.0
                nu += sign * du
                nv += sign * dv
        n = np.sqrt(nu * nu + nv * nv)
        if n == 0.0:
            continue
        keep[j] = True
        normals[j, 0] = nu / n
        normals[j, 1] = nv / n


def contour_vertices(
    verts_px: np.ndarray,
    triangles: np.ndarray,
    raster: Raster,
    visible: np.ndarray,
    *,
    adjacency: EdgeAdjacency | None = None,
    max_dist_px: float = 1.5,
    normal_radius_px: float = 3.0,
    near: float = 1e-3,
) -> ContourVertices:
    """Visible vertices of silhouette edges that lie on the outline of the rendered silhouette.

    A silhouette edge joins a front-facing and a back-facing triangle (or borders a single triangle).
    Its end points are kept when visible and within `max_dist_px` of a background pixel centre (an
    occluding contour inside the silhouette, such as an arm's limb in front of the torso, is not on
    the outline). The outward normal is the direction from the covered pixels of a disc of radius
    `normal_radius_px` around the vertex towards the uncovered ones; pixels outside the image are
    unknown and left out, so the image border is never taken for an outline.

    Args:
        verts_px: (V, 3) float64 [u, v, z_cam] as given to `rasterize`.
        triangles: (T, 3) int, the rasterized triangles.
        raster: the rasterized mesh.
        visible: (V,) bool, e.g. from `visible_vertices` (a welded group counts as visible when
            any of its vertices is).
        adjacency: `edge_adjacency(triangles, rest_positions)`, built once per mesh; None builds it
            here, welding vertices whose verts_px coincide (slower).
        max_dist_px: outline distance threshold, pixels.
        normal_radius_px: radius of the disc used for the normal, pixels.
        near: triangles with a vertex at z_cam <= near are ignored (as in `rasterize`).

    Returns:
        ContourVertices with ids (M,) and normals_px (M, 2).
    """
    verts = _check_verts(verts_px)
    tris = _check_triangles(triangles, verts.shape[0])
    vis = np.asarray(visible, dtype=bool)
    if vis.shape != (verts.shape[0],):
        raise InputError(f"visible must have shape ({verts.shape[0]},), got {vis.shape}")
    if adjacency is None:
        adjacency = edge_adjacency(tris, verts)
    elif adjacency.halfedge_edge.shape[0] != 3 * tris.shape[0] or adjacency.weld.shape[0] < verts.shape[0]:
        raise InputError("adjacency was built for another mesh")
    candidates = _silhouette_edge_vertices(
        verts, tris, adjacency.halfedge_edge, adjacency.edges, adjacency.weld, vis, float(near)
    )
    keep = np.zeros(candidates.shape[0], dtype=np.bool_)
    normals = np.zeros((candidates.shape[0], 2), dtype=np.float64)
    _outline_kernel(verts, candidates, raster.tri_id, float(max_dist_px), float(normal_radius_px), keep, normals)
    return ContourVertices(ids=candidates[keep], normals_px=normals[keep])
