"""Visual-hull carving: voxels whose projections fall inside the cameras' silhouettes.

Shared by automatic placement (`track/autoinit.py`, the hull of the whole room) and by multi-view
consistent silhouettes (`cues/consistency.py`, the hull around the subject). A camera judges only the
voxels it sees (projecting into its image), so a subject partly out of one view is still carved by the
others; the test is conservative: a voxel's bounding sphere must reach the silhouette.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from skintrack.cues.cleanup import grown_box, mask_box


@dataclass(frozen=True, eq=False)
class DistanceMap:
    """Distance in pixels to one camera's silhouette, over a crop of its image.

    Attributes:
        dist: (h, w) float32 distance of each pixel to the nearest silhouette pixel (0 inside).
        x0, y0: image column and row of the crop's first pixel. An image pixel outside the crop is
            taken as far from the silhouette.
    """

    dist: np.ndarray
    x0: int = 0
    y0: int = 0

    @classmethod
    def of_mask(cls, mask: np.ndarray, margin_px: int | None = None) -> "DistanceMap":
        """The map of an (H, W) bool silhouette: over the whole image (margin_px None), or over the
        silhouette's bounding box grown by margin_px (cheaper; an empty silhouette gives a map that
        is far everywhere)."""
        m = np.asarray(mask, dtype=bool)
        if margin_px is None:
            return cls(cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, 3))
        box = mask_box(m)
        if box[2] == 0:
            return cls(np.full((1, 1), np.inf, np.float32))
        x0, y0, x1, y1 = grown_box(box, margin_px, m.shape)
        return cls(cv2.distanceTransform((~m[y0:y1, x0:x1]).astype(np.uint8), cv2.DIST_L2, 3), x0, y0)


def voxel_grid(lo: np.ndarray, hi: np.ndarray, step: float,
               basis: np.ndarray | None = None) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Voxel centres (N, 3) world of the box [lo, hi] in `basis` coordinates (rows: the box axes in
    the world; None: the world axes), and the grid shape."""
    n = np.maximum(np.ceil((hi - lo) / step).astype(int), 1)
    axes = [lo[i] + (np.arange(n[i]) + 0.5) * step for i in range(3)]
    a, b, c = np.meshgrid(*axes, indexing="ij")
    coords = np.stack([a.ravel(), b.ravel(), c.ravel()], axis=1)
    return (coords if basis is None else coords @ basis), (int(n[0]), int(n[1]), int(n[2]))


def carve(points: np.ndarray, cameras: Sequence, distance_maps: Sequence[DistanceMap], radius_m: float,
          min_seen: int, max_misses: int) -> np.ndarray:
    """(N,) bool: voxels (N, 3) world seen by >= min_seen cameras whose bounding sphere (radius_m)
    misses the silhouette in at most max_misses of them."""
    seen = np.zeros(len(points), dtype=np.int32)
    misses = np.zeros(len(points), dtype=np.int32)
    for cam, dmap in zip(cameras, distance_maps):
        p = cam.to_cam(points)
        z = p[:, 2]
        front = (z > 1e-3) & (misses <= max_misses)  # voxels already rejected need no more tests
        K = cam.K
        zs = np.where(front, z, 1.0)
        # Pinhole pre-check: far outside the field of view distortion polynomials can fold back in.
        u0 = K[0, 0] * p[:, 0] / zs + K[0, 2]
        v0 = K[1, 1] * p[:, 1] / zs + K[1, 2]
        near = front & (u0 > -0.5 * cam.width) & (u0 < 1.5 * cam.width) & (v0 > -0.5 * cam.height) & (v0 < 1.5 * cam.height)
        idx = np.flatnonzero(near)
        uv = cam.project(points[idx])
        col = np.rint(uv[:, 0])
        row = np.rint(uv[:, 1])
        inside = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (col < cam.width) & (row >= 0) & (row < cam.height)
        idx, col, row = idx[inside], col[inside].astype(np.intp) - dmap.x0, row[inside].astype(np.intp) - dmap.y0
        h, w = dmap.dist.shape
        in_crop = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        dist = np.full(len(idx), np.inf, dtype=np.float32)
        dist[in_crop] = dmap.dist[row[in_crop], col[in_crop]]
        r_px = max(cam.focal) * radius_m / z[idx] + 0.75
        seen[idx] += 1
        misses[idx[dist > r_px]] += 1
    return (seen >= min_seen) & (misses <= max_misses)
