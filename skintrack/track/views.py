"""The model seen from each camera at a pose: projected vertices, depth buffer, visibility, contour.

`render_views` is what the tracker needs at theta(t-1) (flow correspondences, PDE) and at every outer
iteration (silhouette correspondences). It poses the mesh once and rasterises it per camera,
optionally at a reduced resolution (`scale` < 1) for speed; pixel coordinates in a `ModelView` are
always those of the full-resolution image. The mesh is a `RenderMesh`: the model's own triangles, or
a decimated triangle list over a subset of its vertices (the solver's rounds use one, for speed).
"""

from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.render.raster import Raster, rasterize, scale_pixels, vertex_extent
from skintrack.render.visibility import (
    ContourVertices,
    EdgeAdjacency,
    contour_vertices,
    edge_adjacency,
    silhouette_mask,
    visible_vertices,
)

log = logging.getLogger(__name__)

#: The `RenderMesh`es built for each rig, by target vertex count (None: the whole mesh).
_MESHES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False)
class RenderMesh:
    """The triangles a model is rendered with, and what rendering them needs (built once per run).

    Attributes:
        triangles: (T, 3) int64 model vertex ids; a `ModelView`'s raster.tri_id indexes these rows.
        vertex_ids: (Vs,) int64 sorted model vertices the triangles use.
        local_triangles: (T, 3) int64 the same triangles as indices into vertex_ids.
        adjacency: `EdgeAdjacency` of local_triangles (welded at the rest pose).
        n_model_vertices: V, the model's vertex count.
        closed: every edge borders exactly two triangles; back faces are then never the nearest
            surface and are culled when rendering.
    """

    triangles: np.ndarray
    vertex_ids: np.ndarray
    local_triangles: np.ndarray
    adjacency: EdgeAdjacency
    n_model_vertices: int
    closed: bool

    @classmethod
    def of_model(cls, model, target_vertices: int | None = None) -> "RenderMesh":
        """The model's own mesh (target_vertices None or at least its size), or a decimated one.

        Decimation (`skintrack.model.decimate`, cached on disk) keeps original vertices and their
        skin weights, so the coarse mesh is posed by the same model. A mesh decimation cannot take
        (not closed and manifold after welding) is rendered as it is. A reshaped model (same topology,
        `BodyModel.reshaped`) gets the mesh of the model as loaded, so a new shape is not decimated again.
        Meshes are kept per rig while it lives: asking again is free.
        """
        rig = model.shape_base.rig
        key = None if target_vertices is None or target_vertices >= model.n_vertices else int(target_vertices)
        built = _MESHES.setdefault(rig, {})
        if key in built:
            return built[key]
        tris = np.asarray(rig.triangles, dtype=np.int64)
        if key is not None:
            from skintrack.model.decimate import decimate_cached, weld_triangles

            dense = np.zeros((model.n_vertices, rig.n_bones))
            np.add.at(dense, (np.repeat(np.arange(model.n_vertices), rig.skin_bones.shape[1]),
                              rig.skin_bones.ravel()), rig.skin_weights.ravel())
            try:
                tris = decimate_cached(rig.vertices_rest, weld_triangles(tris, rig.vertices_rest),
                                       int(target_vertices), dense)
            except InputError as e:
                log.info("model mesh not decimated (%s); rendering all %d triangles", e, len(tris))
        ids, local = np.unique(tris, return_inverse=True)
        local = local.reshape(-1, 3).astype(np.int64)
        adjacency = edge_adjacency(local, rig.vertices_rest[ids])
        sides = np.bincount(adjacency.halfedge_edge, minlength=len(adjacency.edges))
        mesh = cls(triangles=tris, vertex_ids=ids.astype(np.int64), local_triangles=local, adjacency=adjacency,
                   n_model_vertices=model.n_vertices, closed=bool(len(sides) and np.all(sides == 2)))
        built[key] = mesh
        return mesh

    @property
    def is_whole(self) -> bool:
        """True when the mesh uses every model vertex (no scattering needed)."""
        return len(self.vertex_ids) == self.n_model_vertices


#: Background pixels kept around the model's box in a view's raster: more than the visibility and
#: outline tests look around a vertex (`visible_vertices` 1 px, `contour_vertices` 1.5 px and a 3 px
#: disc), so a windowed raster gives them the same answers as a whole-image one.
WINDOW_MARGIN_PX = 4


@dataclass(frozen=True, eq=False)
class ModelView:
    """The posed model in one camera.

    Attributes:
        verts_px: (V, 3) float64 [u, v, z_cam] of every model vertex, full-resolution pixels and
            metres (NaN for vertices the rendered mesh does not use).
        raster: depth and triangle-id buffers (no barycentrics) of a window of the raster image at
            `scale` x the image size: the model's box and `WINDOW_MARGIN_PX` around it, inside the image.
            Raster pixel (x, y) of the whole image is raster pixel (x - origin[0], y - origin[1]).
        scale: raster resolution relative to the image (1.0 = full).
        visible: (V,) bool, vertex of the rendered mesh, not occluded and inside the image.
        contour: visible vertices (model ids) on the outline of the model's silhouette, with 2D
            outward normals.
        triangles: (T, 3) int64 model vertex ids of the rendered triangles (raster.tri_id's rows).
        origin: (x0, y0) int, the window's corner in the whole raster image.
        image_size: (w, h) int, the whole raster image (the camera's size times `scale`).
    """

    verts_px: np.ndarray
    raster: Raster
    scale: float
    visible: np.ndarray
    contour: ContourVertices
    triangles: np.ndarray
    origin: tuple[int, int]
    image_size: tuple[int, int]

    @property
    def window(self) -> tuple[slice, slice]:
        """(rows, columns) of the whole raster image the raster covers."""
        x0, y0 = self.origin
        return slice(y0, y0 + self.raster.height), slice(x0, x0 + self.raster.width)

    def mask(self) -> np.ndarray:
        """(h, w) bool model silhouette of the whole image at the raster's resolution."""
        w, h = self.image_size
        out = np.zeros((h, w), dtype=bool)
        out[self.window] = silhouette_mask(self.raster)
        return out

    def disagreement(self, observed: np.ndarray) -> tuple[int, int]:
        """(pixels where the model and `observed` disagree, pixels of `observed`): the PDE's counts.

        observed: (h, w) bool silhouette at the raster's resolution (outside the window the model
        covers nothing, so only the window is compared).
        """
        w, h = self.image_size
        if observed.shape != (h, w):
            raise ValueError(f"observed silhouette is {observed.shape}, the view's raster image ({h}, {w})")
        area = int(np.count_nonzero(observed))
        inside = observed[self.window]
        return area - int(np.count_nonzero(inside)) + int(np.count_nonzero(inside ^ silhouette_mask(self.raster))), area


def _window(scaled: np.ndarray, w: int, h: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), x1 and y1 excluded: the raster pixels the mesh at `scaled` (V, 3) [u, v, z]
    raster pixels can cover, widened by `WINDOW_MARGIN_PX` and kept inside the (w, h) image."""
    extent = vertex_extent(scaled)
    if extent is None:
        return 0, 0, 1, 1
    lo_u, lo_v, hi_u, hi_v = extent
    x0 = int(min(max(np.floor(lo_u) - WINDOW_MARGIN_PX, 0), w - 1))
    y0 = int(min(max(np.floor(lo_v) - WINDOW_MARGIN_PX, 0), h - 1))
    x1 = int(min(max(np.ceil(hi_u) + WINDOW_MARGIN_PX + 1, x0 + 1), w))
    y1 = int(min(max(np.ceil(hi_v) + WINDOW_MARGIN_PX + 1, y0 + 1), h))
    return x0, y0, x1, y1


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
    vertices_world: np.ndarray, mesh: RenderMesh, camera, scale: float = 1.0,
    floor_depth: np.ndarray | None = None, with_contour: bool = True,
) -> ModelView:
    """Rasterise the posed mesh in one camera at `scale` x its resolution.

    Args:
        vertices_world: (Vs, 3) float64 posed positions of mesh.vertex_ids, world frame.
        mesh: the `RenderMesh`; camera: a `Camera`.
        floor_depth: (h, w) float32 (see `floor.py`): model pixels and vertices behind the floor are hidden.
        with_contour: find the contour vertices (else `contour` is empty: for views that are only
            scored or attach flow; it is a fifth of a full-resolution view's time).
    """
    local_px = project_vertices(vertices_world, camera)
    w = max(1, int(round(camera.width * scale)))
    h = max(1, int(round(camera.height * scale)))
    # Raster only the window the mesh can cover: the same coverage, depths and ids as the whole image
    # (positions move by whole pixels, exact on the rasteriser's fixed-point grid).
    shifted = scale_pixels(local_px, scale)
    x0, y0, x1, y1 = _window(shifted, w, h)
    shifted[:, 0] -= x0
    shifted[:, 1] -= y0
    raster = rasterize(shifted, mesh.local_triangles, x1 - x0, y1 - y0, cull_backfaces=mesh.closed, with_bary=False)
    if floor_depth is not None:
        hidden = raster.depth > floor_depth[y0:y1, x0:x1]
        if np.any(hidden):
            raster = Raster(depth=np.where(hidden, np.float32(np.inf), raster.depth),
                            tri_id=np.where(hidden, np.int32(-1), raster.tri_id), bary=None)
    visible = visible_vertices(shifted, raster)
    if floor_depth is not None:
        col = np.clip(np.rint(shifted[:, 0] + x0).astype(np.int64), 0, w - 1)
        row = np.clip(np.rint(shifted[:, 1] + y0).astype(np.int64), 0, h - 1)
        visible &= shifted[:, 2] <= floor_depth[row, col] + 0.01
    if with_contour:
        contour = contour_vertices(shifted, mesh.local_triangles, raster, visible, adjacency=mesh.adjacency)
    else:
        contour = ContourVertices(ids=np.zeros(0, np.int64), normals_px=np.zeros((0, 2)))
    if mesh.is_whole:
        verts_px, visible_all = local_px, visible
    else:
        verts_px = np.full((mesh.n_model_vertices, 3), np.nan)
        verts_px[mesh.vertex_ids] = local_px
        visible_all = np.zeros(mesh.n_model_vertices, dtype=bool)
        visible_all[mesh.vertex_ids] = visible
        contour = ContourVertices(ids=mesh.vertex_ids[contour.ids], normals_px=contour.normals_px)
    return ModelView(verts_px=verts_px, raster=raster, scale=scale, visible=visible_all, contour=contour,
                     triangles=mesh.triangles, origin=(x0, y0), image_size=(w, h))


def render_views(
    model, theta: np.ndarray, world_from_model: np.ndarray, cameras: Sequence, scale: float = 1.0,
    mesh: RenderMesh | None = None, floor=None, with_contour: bool = True,
) -> tuple[ModelView, ...]:
    """Pose `model` at theta (D,) and render `mesh` (default: the model's own, built here) in every
    camera (`floor`: a `FloorOccluder` or None; `with_contour`: as in `render_view`)."""
    if mesh is None:
        mesh = RenderMesh.of_model(model)
    if mesh.is_whole:
        verts_model = model.pose(theta).vertices
    else:
        verts_model = model.vertices(theta, mesh.vertex_ids)
    verts_world = verts_model @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    return tuple(
        render_view(verts_world, mesh, cam, scale, None if floor is None else floor.depth(c, scale), with_contour)
        for c, cam in enumerate(cameras)
    )


# ----- the PDE of rendered views: the one definition the tracker, recovery and placement score with -----

def views_counts(views: Sequence[ModelView], masks: Sequence[np.ndarray]) -> np.ndarray:
    """(C, 2) int64 per view: pixels where its model silhouette and the observed mask (h, w) at the
    view's raster resolution disagree, and the mask's pixels (`ModelView.disagreement`)."""
    return np.array([v.disagreement(np.asarray(m) != 0) for v, m in zip(views, masks)], dtype=np.int64).reshape(-1, 2)


def views_pde(views: Sequence[ModelView], masks: Sequence[np.ndarray]) -> np.ndarray:
    """(C,) float64 PDE (percent, `evaluate.silhouette.pde`) of each view's model silhouette against
    its observed mask (h, w) at the view's raster resolution; NaN where the mask is empty."""
    from skintrack.evaluate.silhouette import pde_from_counts

    counts = views_counts(views, masks)
    return np.asarray(pde_from_counts(counts[:, 0], counts[:, 1]), dtype=np.float64)


def pooled_pde(views: Sequence[ModelView], masks: Sequence[np.ndarray]) -> float:
    """The PDE pooled over the views: 100 x the disagreeing pixels of all / the observed pixels of all."""
    counts = views_counts(views, masks)
    return 100.0 * float(counts[:, 0].sum()) / max(int(counts[:, 1].sum()), 1)


def missed_parts(views: Sequence[ModelView], masks: Sequence[np.ndarray], opening_px: int) -> np.ndarray:
    """(C,) float64 per view: the largest connected region of its observed mask that the model's silhouette
    leaves uncovered, after a morphological opening by a disc `opening_px` wide (raster pixels; it removes
    the thin misfit along the outline), as a percentage of the observed pixels; NaN where the mask is empty.

    masks: C (h, w) bool or uint8 observed silhouettes at the views' raster resolution. A limb the model
    has lost inside the body leaves such a region where the real limb is, which the PDE of a frame only
    shows as a small rise.
    """
    import cv2

    from skintrack.cues.cleanup import mask_box

    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (opening_px, opening_px))
    out = np.full(len(views), np.nan)
    for c, (v, m) in enumerate(zip(views, masks)):
        m = np.asarray(m)
        w, h = v.image_size
        if m.shape != (h, w):
            raise ValueError(f"observed silhouette is {m.shape}, the view's raster image ({h}, {w})")
        x, y, bw, bh = mask_box(m)  # nothing is observed, so nothing is uncovered, outside this box
        if bw == 0 or bh == 0:
            continue
        uncovered = (m[y:y + bh, x:x + bw] != 0).view(np.uint8)
        area = int(np.count_nonzero(uncovered))
        rows, cols = v.window
        r0, r1 = max(rows.start, y), min(rows.stop, y + bh)
        c0, c1 = max(cols.start, x), min(cols.stop, x + bw)
        if r1 > r0 and c1 > c0:
            model = silhouette_mask(v.raster)[r0 - rows.start:r1 - rows.start, c0 - cols.start:c1 - cols.start]
            uncovered[r0 - y:r1 - y, c0 - x:c1 - x][model] = 0
        opened = cv2.morphologyEx(uncovered, cv2.MORPH_OPEN, disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        n, _, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
        largest = int(stats[1:, cv2.CC_STAT_AREA].max()) if n > 1 else 0
        out[c] = 100.0 * largest / area
    return out
