"""The model seen from each camera at a pose: projected vertices, depth buffer, visibility, contour.

`render_views` is what the tracker needs at theta(t-1) (flow correspondences, PDE) and at every outer
iteration (silhouette correspondences). It poses the whole mesh once and rasterises it per camera,
optionally at a reduced resolution (`scale` < 1) for speed; pixel coordinates in a `ModelView` are
always those of the full-resolution image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.render.raster import Raster, rasterize, scale_pixels
from skintrack.render.visibility import (
    ContourVertices,
    EdgeAdjacency,
    contour_vertices,
    silhouette_mask,
    visible_vertices,
)


@dataclass(frozen=True, eq=False)
class ModelView:
    """The posed model in one camera.

    Attributes:
        verts_px: (V, 3) float64 [u, v, z_cam] of every vertex, full-resolution pixels and metres.
        raster: depth / triangle-id / barycentric buffers at `scale` x the image size.
        scale: raster resolution relative to the image (1.0 = full).
        visible: (V,) bool, vertex not occluded and inside the image.
        contour: visible vertices on the outline of the model's silhouette, with 2D outward normals.
    """

    verts_px: np.ndarray
    raster: Raster
    scale: float
    visible: np.ndarray
    contour: ContourVertices

    def mask(self) -> np.ndarray:
        """(h, w) bool model silhouette at the raster's resolution."""
        return silhouette_mask(self.raster)


def to_raster_px(uv: np.ndarray, scale: float) -> np.ndarray:
    """Full-resolution pixel coordinates -> raster pixel coordinates (pixel centres at integers)."""
    return (uv + 0.5) * scale - 0.5


def from_raster_px(uv: np.ndarray, scale: float) -> np.ndarray:
    """Raster pixel coordinates -> full-resolution pixel coordinates."""
    return (uv + 0.5) / scale - 0.5


def project_vertices(vertices_world: np.ndarray, camera) -> np.ndarray:
    """(V, 3) world points -> (V, 3) [u, v, z_cam] in `camera`'s full-resolution pixels."""
    cam_from_world = camera.cam_from_world
    z = vertices_world @ cam_from_world[2, :3] + cam_from_world[2, 3]
    uv = camera.project(vertices_world)
    return np.column_stack([uv, z])


def render_view(
    vertices_world: np.ndarray, triangles: np.ndarray, camera, scale: float = 1.0,
    adjacency: EdgeAdjacency | None = None, floor_depth: np.ndarray | None = None,
) -> ModelView:
    """Rasterise the posed mesh (V, 3) world in one camera at `scale` x its resolution.

    `adjacency` is the mesh's `edge_adjacency(triangles, vertices_rest)`, built once per model.
    `floor_depth` (h, w) float32 (see `floor.py`): model pixels and vertices behind the floor are hidden.
    """
    verts_px = project_vertices(vertices_world, camera)
    w = max(1, int(round(camera.width * scale)))
    h = max(1, int(round(camera.height * scale)))
    scaled = scale_pixels(verts_px, scale)
    raster = rasterize(scaled, triangles, w, h)
    if floor_depth is not None:
        hidden = raster.depth > floor_depth
        if np.any(hidden):
            raster = Raster(depth=np.where(hidden, np.float32(np.inf), raster.depth),
                            tri_id=np.where(hidden, np.int32(-1), raster.tri_id),
                            bary=np.where(hidden[..., None], np.float32(0.0), raster.bary))
    visible = visible_vertices(scaled, raster)
    if floor_depth is not None:
        col = np.clip(np.rint(scaled[:, 0]).astype(np.int64), 0, w - 1)
        row = np.clip(np.rint(scaled[:, 1]).astype(np.int64), 0, h - 1)
        visible &= scaled[:, 2] <= floor_depth[row, col] + 0.01
    contour = contour_vertices(scaled, triangles, raster, visible, adjacency=adjacency)
    return ModelView(verts_px=verts_px, raster=raster, scale=scale, visible=visible, contour=contour)


def render_views(
    model, theta: np.ndarray, world_from_model: np.ndarray, cameras: Sequence, scale: float = 1.0,
    adjacency: EdgeAdjacency | None = None, floor=None,
) -> tuple[ModelView, ...]:
    """Pose `model` at theta (D,) and render it in every camera (`floor`: a `FloorOccluder` or None)."""
    verts_model = model.pose(theta).vertices
    verts_world = verts_model @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    tris = model.rig.triangles
    return tuple(
        render_view(verts_world, tris, cam, scale, adjacency, None if floor is None else floor.depth(c, scale))
        for c, cam in enumerate(cameras)
    )
