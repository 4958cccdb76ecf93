"""Building correspondences from image cues at the current model pose.

* Flow (paper, Sec. optical flow): each KLT track starting at y(t-1) is attached to the model at
  theta(t-1): mode "vertex" takes the visible vertex projecting nearest to y(t-1) (the paper); mode
  "surface" takes the exact surface point under y(t-1) from the depth buffer (its triangle and
  barycentrics), which removes the vertex-spacing offset. The correspondence is (point, camera, y(t)).
* Silhouette (paper, Sec. silhouettes): each contour vertex of the model in a camera is matched,
  ICP-style in image space, to the nearest observed border pixel whose outward normal agrees
  (angle below a threshold) within a distance. Optionally also the reverse: observed border pixels
  matched to the nearest model contour vertex, which pulls the model towards limbs it misses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np
from scipy.spatial import cKDTree

from skintrack.cues.border import nearest_kernel
from skintrack.track.correspondence import Correspondences
from skintrack.track.views import ModelView, to_raster_px


@dataclass(frozen=True)
class FlowMatchConfig:
    """How flow tracks become correspondences."""

    #: "surface" (exact point under the track start) or "vertex" (nearest visible vertex, the paper).
    mode: str = "surface"
    #: Vertex mode: largest distance in pixels between a track start and its vertex.
    max_vertex_distance_px: float = 3.0
    #: Drop tracks starting this close (raster pixels) to the model's outline, where depth jumps.
    edge_margin_px: int = 2


@dataclass(frozen=True)
class SilhouetteMatchConfig:
    """How contour vertices meet the observed silhouette border."""

    #: Farthest a contour point and its observed border pixel may be apart (pixels). Higher: follows larger
    #: misses, and takes more wrong matches.
    max_distance_px: float = 40.0
    #: Largest angle between their outward normals (degrees). Lower: fewer matches, fewer wrong ones.
    max_normal_angle_deg: float = 60.0
    #: Use at most this many model contour vertices per camera (uniformly subsampled along the list).
    max_per_camera: int = 300
    #: Also match observed border pixels to the model's contour (observed -> model).
    symmetric: bool = True
    #: Keep at most this many observed-border matches per camera (uniformly subsampled).
    max_reverse_per_camera: int = 150
    #: Move observed border pixels this far (pixels) along their outward normal: a border pixel's centre lies
    #: half a pixel inside an exact mask's outline. Keyed silhouettes use `TrackConfig.keyed_border_offset_px`.
    border_offset_px: float = 0.5
    #: Point-to-line residuals along the observed normal instead of point-to-point (the paper).
    #: Measurements: docs/history/settings.md.
    point_to_line: bool = True


def _interior_mask(tri_id: np.ndarray, margin: int) -> np.ndarray:
    """Pixels whose (2 margin + 1)^2 neighbourhood is all covered by the model."""
    import cv2

    covered = (tri_id >= 0).astype(np.uint8)
    if margin <= 0:
        return covered.astype(bool)
    k = np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)
    return cv2.erode(covered, k, borderValue=0).astype(bool)


def flow_correspondences(
    views_prev: Sequence[ModelView],
    tracks: Sequence,
    config: FlowMatchConfig = FlowMatchConfig(),
) -> Correspondences:
    """Attach each camera's flow tracks to the model rendered at theta(t-1).

    Args:
        views_prev: one `ModelView` per camera at theta(t-1) (tracks attach to its triangles).
        tracks: per camera (start, end), two (N, 2) pixel arrays (y(t-1), y(t)), e.g.
            `FlowTracks.valid()`, or None.
    """
    vids, barys, cams, targets = [], [], [], []
    for c, (view, tr) in enumerate(zip(views_prev, tracks)):
        if tr is None or len(tr[0]) == 0:
            continue
        start = np.asarray(tr[0], dtype=np.float64)
        end = np.asarray(tr[1], dtype=np.float64)
        rpx = to_raster_px(start, view.scale)
        # The view's raster is a window of the image; outside it the model covers nothing.
        h, w = view.raster.tri_id.shape
        col = np.rint(rpx[:, 0]).astype(np.int64) - view.origin[0]
        row = np.rint(rpx[:, 1]).astype(np.int64) - view.origin[1]
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        interior = _interior_mask(view.raster.tri_id, config.edge_margin_px)
        ok = np.zeros(len(start), bool)
        ok[inside] = interior[row[inside], col[inside]]
        if config.mode == "vertex":
            vis = np.flatnonzero(view.visible)
            if vis.size == 0:
                continue
            tree = cKDTree(view.verts_px[vis, :2])
            dist, idx = tree.query(start)
            ok &= dist <= config.max_vertex_distance_px
            v = vis[idx[ok]]
            vids.append(np.repeat(v[:, None], 3, axis=1))
            b = np.zeros((len(v), 3))
            b[:, 0] = 1.0
            barys.append(b)
        elif config.mode == "surface":
            tri = view.raster.tri_id[row[ok], col[ok]]
            tv = view.triangles[tri]
            # Screen-space barycentrics of the exact start point in its triangle.
            p = view.verts_px[tv][:, :, :2]
            y = start[ok]
            v0, v1 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
            q = y - p[:, 0]
            den = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
            good = np.abs(den) > 1e-12
            safe = np.where(good, den, 1.0)
            b1 = (q[:, 0] * v1[:, 1] - q[:, 1] * v1[:, 0]) / safe
            b2 = (v0[:, 0] * q[:, 1] - v0[:, 1] * q[:, 0]) / safe
            b = np.column_stack([1.0 - b1 - b2, b1, b2])
            # A pixel-centre lookup can land the exact point just outside its triangle: clamp lightly.
            good &= np.all(b > -0.5, axis=1)
            b = np.clip(b, 0.0, None)
            # Screen-space -> surface barycentrics (perspective correction: weights / z, renormalised).
            b = b / view.verts_px[tv][:, :, 2]
            b /= np.sum(b, axis=1, keepdims=True)
            idx_ok = np.flatnonzero(ok)
            ok[idx_ok[~good]] = False
            vids.append(tv[good])
            barys.append(b[good])
        else:
            raise ValueError(f"unknown flow match mode {config.mode!r}")
        cams.append(np.full(int(ok.sum()), c, np.int64))
        targets.append(end[ok])
    if not cams:
        return Correspondences.empty()
    return Correspondences(
        vertex_ids=np.concatenate(vids).astype(np.int64),
        bary=np.concatenate(barys),
        camera_ids=np.concatenate(cams),
        targets_px=np.concatenate(targets),
        weights=np.ones(sum(len(c) for c in cams)),
    )


@dataclass(frozen=True, eq=False)
class ContourPoints:
    """Model contour vertices to be matched to the observed borders, one camera each.

    Attributes:
        vertex_ids: (N,) int64 model vertices; camera_ids: (N,) int64 index into the cameras.
        normals_px: (N, 2) float64 unit outward normals of the model's outline at the vertices, image
            axes, at the pose they were found at (they gate the matches, `max_normal_angle_deg`).
    """

    vertex_ids: np.ndarray
    camera_ids: np.ndarray
    normals_px: np.ndarray

    def __len__(self) -> int:
        return int(self.vertex_ids.shape[0])


def contour_points(views: Sequence[ModelView], borders: Sequence,
                   config: SilhouetteMatchConfig = SilhouetteMatchConfig()) -> ContourPoints:
    """The contour vertices of every view whose camera has an observed border, at most
    `max_per_camera` each (uniformly subsampled along the contour)."""
    ids, cams, normals = [], [], []
    for c, (view, border) in enumerate(zip(views, borders)):
        if border is None or len(border.points) == 0 or len(view.contour.ids) == 0:
            continue
        every = max(1, -(-len(view.contour.ids) // config.max_per_camera))
        ids.append(view.contour.ids[::every])
        cams.append(np.full(len(ids[-1]), c, np.int64))
        normals.append(view.contour.normals_px[::every])
    if not ids:
        return ContourPoints(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
    return ContourPoints(np.concatenate(ids).astype(np.int64), np.concatenate(cams), np.concatenate(normals))


@numba.njit(cache=True, nogil=True)
def _append_match(row, k, normals, border_points, border_normals, cos_max, offset, rows_out, targets_out,
                  normals_out, count):
    """Append the match of contour point `row` and border pixel `k` if their normals agree within
    cos_max (target: the pixel moved `offset` along its normal); returns the new count."""
    if normals[row, 0] * border_normals[k, 0] + normals[row, 1] * border_normals[k, 1] < cos_max:
        return count
    rows_out[count] = row
    for a in range(2):
        normals_out[count, a] = border_normals[k, a]
        targets_out[count, a] = border_points[k, a] + offset * border_normals[k, a]
    return count + 1


@numba.njit(cache=True, nogil=True)
def _camera_matches_kernel(uv_all, normals_all, sel, index_map, origin_u, origin_v, border_points, border_normals,
                           sub, cos_max, max_distance, offset, rows_f, targets_f, normals_f, n_f,
                           rows_r, targets_r, normals_r, n_r):
    """One camera's matches, appended to the forward outputs from n_f and to the reverse ones from n_r;
    returns the new (n_f, n_r). The camera's contour points are sel (N,) (rows of uv_all (P, 2) and
    normals_all (P, 2)). Forward: each of them to the border pixel the border map gives as nearest,
    kept if within `max_distance` with agreeing normals. Reverse: each border pixel of `sub` to the
    nearest finite contour point (looked up in a grid of the points), kept on the same conditions.
    A match's row is its contour point; its target the border pixel moved `offset` along its normal."""
    n = sel.shape[0]
    uv = np.empty((n, 2))
    for i in range(n):
        uv[i, 0] = uv_all[sel[i], 0]
        uv[i, 1] = uv_all[sel[i], 1]
    index = np.full(n, -1, np.int64)
    distance = np.full(n, np.inf)
    nearest_kernel(uv, index_map, border_points, origin_u, origin_v, index, distance)
    for i in range(n):
        k = index[i]
        if k < 0 or not distance[i] <= max_distance:
            continue
        n_f = _append_match(sel[i], k, normals_all, border_points, border_normals, cos_max, offset, rows_f,
                            targets_f, normals_f, n_f)
    # Reverse: the finite contour points in a grid of cells at least max_distance wide, so that every
    # point within max_distance of a border pixel lies in the 3 x 3 cells around it. The nearest of
    # those (the first of equals) is the nearest of all whenever it is within max_distance, as a brute
    # force over all points finds it; otherwise neither is kept.
    u0, v0, u1, v1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        if np.isfinite(uv[i, 0]) and np.isfinite(uv[i, 1]):
            u0, v0 = min(u0, uv[i, 0]), min(v0, uv[i, 1])
            u1, v1 = max(u1, uv[i, 0]), max(v1, uv[i, 1])
    if sub.shape[0] == 0 or not u0 <= u1:
        return n_f, n_r
    cell = max(max_distance, (u1 - u0) / 64.0, (v1 - v0) / 64.0, 1e-6)
    gw = int((u1 - u0) / cell) + 1
    gh = int((v1 - v0) / cell) + 1
    starts = np.zeros(gw * gh + 1, np.int64)
    cell_of = np.full(n, -1, np.int64)
    for i in range(n):
        if np.isfinite(uv[i, 0]) and np.isfinite(uv[i, 1]):
            cell_of[i] = min(int((uv[i, 1] - v0) / cell), gh - 1) * gw + min(int((uv[i, 0] - u0) / cell), gw - 1)
            starts[cell_of[i] + 1] += 1
    for c in range(gw * gh):
        starts[c + 1] += starts[c]
    members = np.empty(n, np.int64)
    filled = starts[:-1].copy()
    for i in range(n):  # in index order: each cell's members ascending
        if cell_of[i] >= 0:
            members[filled[cell_of[i]]] = i
            filled[cell_of[i]] += 1
    for q in range(sub.shape[0]):
        p = sub[q]
        bu, bv = border_points[p, 0], border_points[p, 1]
        cu = int(np.floor((bu - u0) / cell))
        cv = int(np.floor((bv - v0) / cell))
        best, best_d2 = -1, np.inf
        for gy in range(max(cv - 1, 0), min(cv + 2, gh)):
            for gx in range(max(cu - 1, 0), min(cu + 2, gw)):
                c = gy * gw + gx
                for m in range(starts[c], starts[c + 1]):
                    i = members[m]
                    d2 = (uv[i, 0] - bu) ** 2 + (uv[i, 1] - bv) ** 2
                    if d2 < best_d2 or (d2 == best_d2 and i < best):
                        best, best_d2 = i, d2
        if best < 0 or not np.sqrt(best_d2) <= max_distance:
            continue
        n_r = _append_match(sel[best], p, normals_all, border_points, border_normals, cos_max, offset, rows_r,
                            targets_r, normals_r, n_r)
    return n_f, n_r


def contour_uv(points: ContourPoints, views: Sequence[ModelView]) -> np.ndarray:
    """(N, 2) float64 where the views project the contour points (full-resolution pixels)."""
    uv = np.zeros((len(points), 2))
    for c in np.unique(points.camera_ids):
        sel = points.camera_ids == c
        uv[sel] = views[c].verts_px[points.vertex_ids[sel], :2]
    return uv


def contour_matches(points: ContourPoints, uv: np.ndarray, borders: Sequence,
                    config: SilhouetteMatchConfig = SilhouetteMatchConfig()) -> tuple[Correspondences, np.ndarray]:
    """The silhouette correspondences of contour points projected at `uv` (N, 2) float64, camera by camera.

    Each contour point is matched to the nearest observed border pixel (`BorderMap`'s O(1) lookup)
    whose outward normal agrees within `max_normal_angle_deg`, no farther than `max_distance_px`;
    with `symmetric`, also each of up to `max_reverse_per_camera` border pixels to the nearest contour
    point on the same conditions (this pulls the model towards parts of the silhouette it misses).
    Targets are the border pixels moved `border_offset_px` along their normals.

    Returns:
        The correspondences (forward ones first, then reverse ones), and rows: (M,) int64 the contour
        point of each (index into `points`).
    """
    cos_max = float(np.cos(np.deg2rad(config.max_normal_angle_deg)))
    n = len(points)
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    normals = np.ascontiguousarray(points.normals_px, dtype=np.float64)
    cams = [c for c in np.unique(points.camera_ids) if borders[c] is not None and len(borders[c].points)]
    subs = {}
    for c in cams:
        n_border = len(borders[c].points)
        step = max(1, n_border // config.max_reverse_per_camera)
        subs[c] = np.arange(0, n_border, step) if config.symmetric else np.zeros(0, np.int64)
    n_rev = sum(len(v) for v in subs.values())
    rows_f, targets_f, normals_f = np.empty(n, np.int64), np.empty((n, 2)), np.empty((n, 2))
    rows_r, targets_r, normals_r = np.empty(n_rev, np.int64), np.empty((n_rev, 2)), np.empty((n_rev, 2))
    n_f = n_r = 0
    for c in cams:
        border = borders[c]
        n_f, n_r = _camera_matches_kernel(
            uv, normals, np.flatnonzero(points.camera_ids == c), border.index_map, float(border.origin[0]),
            float(border.origin[1]), border.points, border.normals, subs[c], cos_max,
            float(config.max_distance_px), float(config.border_offset_px), rows_f, targets_f, normals_f, n_f,
            rows_r, targets_r, normals_r, n_r)
    if not cams:
        return Correspondences.empty(config.point_to_line), np.zeros(0, np.int64)
    rows = np.concatenate([rows_f[:n_f], rows_r[:n_r]])
    return Correspondences.at_vertices(
        points.vertex_ids[rows], points.camera_ids[rows], np.concatenate([targets_f[:n_f], targets_r[:n_r]]),
        normals_px=np.concatenate([normals_f[:n_f], normals_r[:n_r]]) if config.point_to_line else None,
    ), rows


def silhouette_correspondences(
    views: Sequence[ModelView],
    borders: Sequence,
    config: SilhouetteMatchConfig = SilhouetteMatchConfig(),
) -> Correspondences:
    """Match model contour vertices to the observed silhouette borders at the views' projections
    (`contour_points`, then `contour_matches`).

    Args:
        views: one `ModelView` per camera at the current pose.
        borders: per camera a `BorderMap` (points (M, 2), normals (M, 2), nearest(points) -> (index,
            distance)) of the observed silhouette, or None for a camera without one.
    """
    points = contour_points(views, borders, config)
    return contour_matches(points, contour_uv(points, views), borders, config)[0]
