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

import numpy as np
from scipy.spatial import cKDTree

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

    max_distance_px: float = 40.0
    max_normal_angle_deg: float = 60.0
    #: Use at most this many model contour vertices per camera (uniformly subsampled along the list).
    max_per_camera: int = 300
    #: Also match observed border pixels to the model's contour (observed -> model).
    symmetric: bool = True
    #: Keep at most this many observed-border matches per camera (uniformly subsampled).
    max_reverse_per_camera: int = 150
    #: Move observed border pixels this far (pixels) along their outward normal: a border pixel's
    #: centre lies half a pixel inside the outline of an exact mask. Chroma-keyed silhouettes have soft,
    #: slightly dilated edges, and the tracker matches them with `TrackConfig.keyed_border_offset_px`
    #: instead (0; the measurements are there).
    border_offset_px: float = 0.5
    #: Point-to-line residuals along the observed normal (default) instead of point-to-point (the
    #: paper). Measured on a fast kick of the synthetic walk (frames 46-62 from the true pose):
    #: MPJPE 5.0 mm point-to-line against 24.5 mm point-to-point.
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
        h, w = view.raster.tri_id.shape
        col = np.rint(rpx[:, 0]).astype(np.int64)
        row = np.rint(rpx[:, 1]).astype(np.int64)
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


def silhouette_correspondences(
    views: Sequence[ModelView],
    borders: Sequence,
    config: SilhouetteMatchConfig = SilhouetteMatchConfig(),
) -> Correspondences:
    """Match model contour vertices to the observed silhouette borders, per camera.

    Args:
        views: one `ModelView` per camera at the current pose.
        borders: per camera a `BorderMap` (points (M, 2), normals (M, 2), nearest(points) -> (index,
            distance)) of the observed silhouette, or None for a camera without one.
    """
    cos_max = np.cos(np.deg2rad(config.max_normal_angle_deg))
    vids, cams, targets, normals = [], [], [], []
    for c, (view, border) in enumerate(zip(views, borders)):
        if border is None or len(border.points) == 0 or len(view.contour.ids) == 0:
            continue
        every = max(1, -(-len(view.contour.ids) // config.max_per_camera))
        ids = view.contour.ids[::every]
        n_model = view.contour.normals_px[::every]
        uv = view.verts_px[ids, :2]
        idx, dist = border.nearest(uv)
        found = idx >= 0
        idx_safe = np.where(found, idx, 0)
        n_obs = border.normals[idx_safe]
        agree = np.sum(n_model * n_obs, axis=1) >= cos_max
        ok = found & agree & (dist <= config.max_distance_px)
        vids.append(ids[ok])
        cams.append(np.full(int(ok.sum()), c, np.int64))
        targets.append(border.points[idx_safe[ok]] + config.border_offset_px * n_obs[ok])
        normals.append(n_obs[ok])
        if config.symmetric:
            pts = border.points
            step = max(1, len(pts) // config.max_reverse_per_camera)
            sub = np.arange(0, len(pts), step)
            tree = cKDTree(uv)
            d2, j = tree.query(pts[sub])
            agree2 = np.sum(border.normals[sub] * n_model[j], axis=1) >= cos_max
            ok2 = (d2 <= config.max_distance_px) & agree2
            vids.append(ids[j[ok2]])
            cams.append(np.full(int(ok2.sum()), c, np.int64))
            targets.append(pts[sub[ok2]] + config.border_offset_px * border.normals[sub[ok2]])
            normals.append(border.normals[sub[ok2]])
    if not cams:
        return Correspondences.empty(config.point_to_line)
    v = np.concatenate(vids)
    return Correspondences.at_vertices(
        v,
        np.concatenate(cams),
        np.concatenate(targets),
        normals_px=np.concatenate(normals) if config.point_to_line else None,
    )
