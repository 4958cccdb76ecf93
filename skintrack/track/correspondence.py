"""Correspondences between points on the model's surface and 2D image points, one camera each.

A model point is a barycentric combination of three vertices of the rest mesh, so a correspondence
can sit anywhere on the surface (flow tracks land between vertices) or exactly on a vertex
(barycentrics (1, 0, 0), as the paper's vertex correspondences and the contour vertices).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class Correspondences:
    """N correspondences (model surface point, camera, observed pixel).

    Attributes:
        vertex_ids: (N, 3) int64 vertices of the model point's triangle (repeated for a vertex).
        bary: (N, 3) float64 barycentric weights of the model point, rows summing to 1.
        camera_ids: (N,) int64 index into the take's cameras.
        targets_px: (N, 2) float64 observed pixel (u, v).
        weights: (N,) float64 per-correspondence weight (applied to the residual, not squared).
        normals_px: (N, 2) float64 unit image direction for point-to-line residuals, or None for
            point-to-point residuals (two per correspondence).
    """

    vertex_ids: np.ndarray
    bary: np.ndarray
    camera_ids: np.ndarray
    targets_px: np.ndarray
    weights: np.ndarray
    normals_px: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.camera_ids.shape[0])

    @cached_property
    def unique_vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """(unique vertex ids (U,), index (N, 3) of each vertex_ids entry into them), computed once."""
        unique, inverse = np.unique(self.vertex_ids.ravel(), return_inverse=True)
        return unique, inverse.reshape(self.vertex_ids.shape)

    @cached_property
    def at_vertex(self) -> bool:
        """True when every model point is a vertex (barycentrics (1, 0, 0))."""
        return bool(np.all(self.bary[:, 0] == 1.0))

    @property
    def residuals_per_point(self) -> int:
        return 1 if self.normals_px is not None else 2

    @staticmethod
    def at_vertices(
        vertex_ids: np.ndarray,
        camera_ids: np.ndarray,
        targets_px: np.ndarray,
        weights: np.ndarray | None = None,
        normals_px: np.ndarray | None = None,
    ) -> "Correspondences":
        """Correspondences whose model points are vertices: vertex_ids (N,) int."""
        v = np.asarray(vertex_ids, dtype=np.int64)
        n = v.shape[0]
        bary = np.zeros((n, 3))
        bary[:, 0] = 1.0
        return Correspondences(
            vertex_ids=np.repeat(v[:, None], 3, axis=1),
            bary=bary,
            camera_ids=np.asarray(camera_ids, dtype=np.int64).reshape(n),
            targets_px=np.asarray(targets_px, dtype=np.float64).reshape(n, 2),
            weights=np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n),
            normals_px=None if normals_px is None else np.asarray(normals_px, dtype=np.float64).reshape(n, 2),
        )

    def subset(self, keep: np.ndarray) -> "Correspondences":
        """The correspondences selected by `keep` ((N,) bool or index array)."""
        return Correspondences(
            self.vertex_ids[keep],
            self.bary[keep],
            self.camera_ids[keep],
            self.targets_px[keep],
            self.weights[keep],
            None if self.normals_px is None else self.normals_px[keep],
        )

    def with_weights(self, weights: np.ndarray) -> "Correspondences":
        return Correspondences(self.vertex_ids, self.bary, self.camera_ids, self.targets_px,
                               np.asarray(weights, dtype=np.float64), self.normals_px)

    @staticmethod
    def empty(point_to_line: bool = False) -> "Correspondences":
        return Correspondences(np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros(0, np.int64),
                               np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)) if point_to_line else None)
