"""Triangulation of points seen by several calibrated cameras (distortion included).

Each observation is a ray from its camera's centre through the undistorted pixel; a point is the
weighted least-squares point nearest its rays (closed form, 3 x 3 solve per point). `triangulate_robust`
keeps the largest set of views that agree (from every pair of views), so one camera's wrong detection
(a left/right swap, another person) does not pull the point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError


@dataclass(frozen=True, eq=False)
class Triangulated:
    """Points triangulated from C cameras.

    Attributes:
        points_world: (N, 3) float64, world frame, metres; NaN where fewer than `min_views` views remain.
        used: (N, C) bool, the views each point was triangulated from.
        reprojection_px: (N,) float64 RMS reprojection error over the used views, pixels (NaN as above).
    """

    points_world: np.ndarray
    used: np.ndarray
    reprojection_px: np.ndarray


def nearest_to_rays(origins: np.ndarray, directions: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted least-squares points nearest to rays.

    Args:
        origins: (N, C, 3) float64 ray origins (camera centres), world frame.
        directions: (N, C, 3) float64 ray directions (any length > 0), world frame.
        weights: (N, C) float64 >= 0; a point needs two rays of positive weight that are not parallel.

    Returns:
        (N, 3) float64: argmin_X sum_c w_c |(I - d_c d_c^T)(X - o_c)|^2; NaN where that is singular.
    """
    d = directions / np.linalg.norm(directions, axis=-1, keepdims=True)
    P = np.eye(3) - d[..., :, None] * d[..., None, :]  # (N, C, 3, 3) projectors orthogonal to each ray
    wP = weights[..., None, None] * P
    A = wP.sum(axis=1)
    b = np.einsum("ncij,ncj->ni", wP, origins)
    out = np.full((A.shape[0], 3), np.nan)
    ok = np.abs(np.linalg.det(A)) > 1e-12 * np.maximum(weights.sum(axis=1), 1e-300) ** 3
    if np.any(ok):
        out[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return out


def _reprojection_errors(cameras: Sequence, points: np.ndarray, uv: np.ndarray, used: np.ndarray) -> np.ndarray:
    """(N, C) float64 pixel distance of each point's projection from its observation; inf behind a
    camera, NaN where the view is not used or the point is NaN."""
    n, c = used.shape
    err = np.full((n, c), np.nan)
    finite = np.all(np.isfinite(points), axis=1)
    for k, cam in enumerate(cameras):
        rows = used[:, k] & finite
        if np.any(rows):
            front = cam.to_cam(points[rows])[:, 2] > 0
            e = np.full(int(rows.sum()), np.inf)
            e[front] = np.linalg.norm(cam.project(points[rows][front]) - uv[rows, k][front], axis=1)
            err[rows, k] = e
    return err


def triangulate_robust(cameras: Sequence, uv: np.ndarray, weights: np.ndarray, min_views: int = 2,
                       max_error_px: float = 12.0) -> Triangulated:
    """Triangulate N points seen in C cameras, keeping the largest set of views that agree.

    Every pair of a point's views is triangulated; the pair whose point reprojects within
    `max_error_px` in the most views (then the lowest error) gives the inliers, and the point is
    triangulated again from those alone. A point whose views all disagree keeps all of them (its
    `reprojection_px` says so).

    Args:
        cameras: C `Camera`s.
        uv: (N, C, 2) float64 pixel observations (anything where the weight is 0).
        weights: (N, C) float64 >= 0 confidence of each observation (0: not seen).
        min_views: fewest views a point needs (else it is NaN).
        max_error_px: the reprojection error within which a view agrees with a point.
    """
    uv = np.asarray(uv, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    n, c = weights.shape
    if uv.shape != (n, c, 2) or len(cameras) != c:
        raise InputError(f"triangulation needs uv (N, C, 2) and weights (N, C) for {len(cameras)} cameras, "
                         f"got {uv.shape} and {weights.shape}")
    if min_views < 2:
        raise InputError(f"min_views must be >= 2, got {min_views}")
    seen = (weights > 0) & np.all(np.isfinite(uv), axis=-1)
    origins = np.broadcast_to(np.array([cam.center_world for cam in cameras]), (n, c, 3))
    directions = np.ones((n, c, 3))
    for k, cam in enumerate(cameras):
        if np.any(seen[:, k]):
            directions[seen[:, k], k] = cam.rays_world(uv[seen[:, k], k])
    best_count = np.zeros(n, dtype=np.int64)
    best_error = np.full(n, np.inf)
    used = seen.copy()
    for a in range(c):
        for b in range(a + 1, c):
            pair = np.zeros((n, c))
            pair[:, [a, b]] = weights[:, [a, b]]
            pair[~seen] = 0.0
            both = seen[:, a] & seen[:, b]
            points = nearest_to_rays(origins, directions, pair)
            points[~both] = np.nan
            err = _reprojection_errors(cameras, points, uv, seen)
            agree = seen & (err <= max_error_px)
            count = agree.sum(axis=1)
            mean = np.where(count > 0, np.where(agree, err, 0.0).sum(axis=1) / np.maximum(count, 1), np.inf)
            better = both & ((count > best_count) | ((count == best_count) & (mean < best_error)))
            better &= count >= 2
            used[better] = agree[better]
            best_count[better], best_error[better] = count[better], mean[better]
    points = nearest_to_rays(origins, directions, np.where(used, weights, 0.0))
    points[used.sum(axis=1) < min_views] = np.nan
    err = _reprojection_errors(cameras, points, uv, used)
    ok = used & np.isfinite(err)
    count = ok.sum(axis=1)
    rms = np.where(count > 0, np.sqrt(np.where(ok, err, 0.0) ** 2 @ np.ones(c) / np.maximum(count, 1)), np.nan)
    rms[np.isnan(points[:, 0])] = np.nan
    return Triangulated(points_world=points, used=used, reprojection_px=rms)
