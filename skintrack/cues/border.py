"""Silhouette borders: border pixels with outward normals and an O(1) nearest-border-pixel lookup.

A border pixel is a silhouette pixel with a 4-neighbour outside the silhouette. Pixels on the image
edge are not border pixels because of the edge alone (the silhouette may continue beyond the image).
Its outward normal is minus the normalised gradient (Sobel) of the Gaussian-smoothed mask. The lookup is
a label map from `cv2.distanceTransformWithLabels` (DIST_LABEL_PIXEL) on the image whose zeros are the
border pixels: each pixel stores the index of its nearest border pixel (5x5 chamfer approximation,
refined at query time by the exact closest of the labels in the query's 3x3 neighbourhood). The map
covers the silhouette's bounding box grown by `lookup_margin_px`; a query outside it is looked up at the
closest pixel of the map, and the distance returned is always the exact one to the pixel chosen.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from skintrack.cues.cleanup import grown_box, mask_box, nonzero_pixels
from skintrack.errors import InputError

_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


@numba.njit(cache=True, nogil=True)
def nearest_kernel(q, index_map, points, origin_u, origin_v, index, distance):
    """`BorderMap.nearest` per point: the nearest of the border pixels the lookup map gives for the
    3 x 3 pixels around the query's pixel (row by row, left to right; the first of equals kept).
    Other kernels call it with a border map's arrays (`track.matching`)."""
    mh, mw = index_map.shape
    for i in range(q.shape[0]):
        x, y = q[i, 0], q[i, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        u = int(min(max(np.rint(x) - origin_u, 0.0), mw - 1.0))
        v = int(min(max(np.rint(y) - origin_v, 0.0), mh - 1.0))
        best, best_d2 = -1, np.inf
        for dv in range(-1, 2):
            for du in range(-1, 2):
                c = index_map[min(max(v + dv, 0), mh - 1), min(max(u + du, 0), mw - 1)]
                d2 = (x - points[c, 0]) ** 2 + (y - points[c, 1]) ** 2
                if d2 < best_d2:
                    best, best_d2 = c, d2
        index[i] = best
        distance[i] = np.sqrt(best_d2)


def _sobel_at(image: np.ndarray, vs: np.ndarray, us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3x3 Sobel derivatives (d/du, d/dv) of (h, w) float32 `image` at pixels (vs, us) (N,) only, as
    (N,) float64 each; the border is replicated (as `cv2.Sobel` with BORDER_REPLICATE)."""
    h, w = image.shape
    um, up = np.maximum(us - 1, 0), np.minimum(us + 1, w - 1)
    vm, vp = np.maximum(vs - 1, 0), np.minimum(vs + 1, h - 1)
    f = image
    gu = (f[vm, up] + 2.0 * f[vs, up] + f[vp, up]) - (f[vm, um] + 2.0 * f[vs, um] + f[vp, um])
    gv = (f[vp, um] + 2.0 * f[vp, us] + f[vp, up]) - (f[vm, um] + 2.0 * f[vm, us] + f[vm, up])
    return gu.astype(np.float64), gv.astype(np.float64)


@dataclass(frozen=True, eq=False)
class BorderMap:
    """The border of one observed silhouette.

    Attributes:
        points: (M, 2) float64 border pixel centres (u, v), pixels (`skintrack.conventions`).
        normals: (M, 2) float64 unit outward normals, image axes (u right, v down).
        index_map: (h, w) int32 index into `points` of the nearest border pixel of each pixel of the
            lookup box, -1 everywhere when M = 0.
        origin: (u0, v0) image pixel of index_map[0, 0].
        image_size: (W, H) of the image.
    """

    points: np.ndarray
    normals: np.ndarray
    index_map: np.ndarray
    origin: tuple[int, int]
    image_size: tuple[int, int]

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def from_mask(cls, mask: np.ndarray, normal_sigma_px: float = 1.5, lookup_margin_px: int = 128,
                  removed: np.ndarray | None = None) -> "BorderMap":
        """Border of a silhouette mask.

        Args:
            mask: (H, W) bool or uint8 (nonzero = silhouette).
            normal_sigma_px: standard deviation of the Gaussian smoothing before the gradient, pixels.
            lookup_margin_px: the nearest-border map covers the silhouette's box grown by this margin.
            removed: (H, W) bool, or None: pixels cut away from a larger silhouette. Border pixels
                4-adjacent to them are left out: the outline there is the cut's, not the subject's.

        Border pixels where the smoothed gradient vanishes (a one-pixel-wide line, symmetric about its
        centre) have no outward direction and are left out.
        """
        if not isinstance(mask, np.ndarray) or mask.ndim != 2 or mask.size == 0:
            raise InputError(f"mask must be a non-empty (H, W) array, got shape {getattr(mask, 'shape', None)}")
        if normal_sigma_px <= 0.0:
            raise InputError(f"normal_sigma_px must be > 0, got {normal_sigma_px}")
        if lookup_margin_px < 0:
            raise InputError(f"lookup_margin_px must be >= 0, got {lookup_margin_px}")
        h, w = mask.shape
        box = mask_box(mask)
        if box[2] == 0:
            return cls.empty(w, h)
        # Work on the silhouette's box grown by a margin that holds the smoothing and the erosion.
        pad = int(np.ceil(3.0 * normal_sigma_px)) + 2
        x0, y0, x1, y1 = grown_box(box, pad, mask.shape)
        crop = np.where(mask[y0:y1, x0:x1] != 0, 255, 0).astype(np.uint8)
        inner = cv2.erode(crop, _CROSS, borderType=cv2.BORDER_REPLICATE)
        edge = cv2.subtract(crop, inner)
        vs, us = nonzero_pixels(edge)
        smooth = cv2.GaussianBlur(crop.astype(np.float32) * (1.0 / 255.0), (0, 0), normal_sigma_px, borderType=cv2.BORDER_REPLICATE)
        gu, gv = _sobel_at(smooth, vs, us)
        norm = np.hypot(gu, gv)
        good = norm > 1e-6
        if removed is not None:
            if np.shape(removed) != mask.shape:
                raise InputError(f"removed must have the mask's shape {mask.shape}, got {np.shape(removed)}")
            # A border pixel's 4-neighbours inside the box: the crop's margin holds them.
            cut = cv2.dilate(np.asarray(removed[y0:y1, x0:x1], dtype=np.uint8), _CROSS,
                             borderType=cv2.BORDER_CONSTANT, borderValue=0)
            good &= cut[vs, us] == 0
        vs, us, gu, gv, norm = vs[good], us[good], gu[good], gv[good], norm[good]
        points = np.stack([us + x0, vs + y0], axis=1).astype(np.float64)
        normals = np.stack([-gu / norm, -gv / norm], axis=1)
        if points.shape[0] == 0:
            return cls.empty(w, h)
        m = int(lookup_margin_px)
        lx0, ly0, lx1, ly1 = grown_box(box, m, mask.shape)
        src = np.full((ly1 - ly0, lx1 - lx0), 255, dtype=np.uint8)
        pu, pv = us + (x0 - lx0), vs + (y0 - ly0)
        src[pv, pu] = 0
        _, labels = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
        lut = np.zeros(points.shape[0] + 1, dtype=np.int32)
        lut[labels[pv, pu]] = np.arange(points.shape[0], dtype=np.int32)
        return cls(points=points, normals=normals, index_map=lut[labels], origin=(lx0, ly0), image_size=(w, h))

    @classmethod
    def empty(cls, width: int, height: int) -> "BorderMap":
        """The border of an empty silhouette: no points; every lookup answers -1."""
        return cls(
            points=np.zeros((0, 2)),
            normals=np.zeros((0, 2)),
            index_map=np.full((1, 1), -1, dtype=np.int32),
            origin=(0, 0),
            image_size=(int(width), int(height)),
        )

    def nearest(self, points_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest border pixel of each query point, O(1) per point.

        Args:
            points_px: (N, 2) float (u, v) image points, pixels; points outside the image are looked up
                at the closest image pixel; non-finite points get no match.

        Returns:
            index: (N,) int64 into `points`, -1 where there is no border or the point is not finite.
            distance: (N,) float64 Euclidean distance from the query to that border pixel, inf for -1.
        """
        q = np.asarray(points_px, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 2:
            raise InputError(f"query points must be (N, 2), got shape {q.shape}")
        index = np.full(q.shape[0], -1, dtype=np.int64)
        distance = np.full(q.shape[0], np.inf)
        if self.n_points == 0 or q.shape[0] == 0:
            return index, distance
        nearest_kernel(q, self.index_map, self.points, float(self.origin[0]), float(self.origin[1]), index, distance)
        return index, distance

    def match(
        self, points_px: np.ndarray, normals: np.ndarray, max_distance_px: float, min_cos: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest border pixel with a compatible normal (the paper's "similar local characteristics").

        The readable reference of the forward rule that `track.matching.contour_matches` applies in its
        kernel (tests/track/test_matching.py checks the two against each other).

        Args:
            points_px: (N, 2) float64 (u, v) query points, e.g. projected model contour points.
            normals: (N, 2) float64 unit outward normals of the query points, image axes.
            max_distance_px: matches farther than this are rejected.
            min_cos: smallest cosine between the query's and the border pixel's normal.

        Returns:
            index: (N,) int64 as in `nearest`; distance: (N,) float64; ok: (N,) bool accepted matches.
        """
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != np.shape(points_px):
            raise InputError(f"normals {n.shape} must match points {np.shape(points_px)}")
        index, distance = self.nearest(points_px)
        ok = (index >= 0) & (distance <= max_distance_px)
        cos = np.zeros(index.shape[0])
        cos[ok] = np.einsum("ij,ij->i", n[ok], self.normals[index[ok]])
        return index, distance, ok & (cos >= min_cos)
