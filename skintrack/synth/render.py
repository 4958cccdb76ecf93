"""Photometric frames of the textured subject in the room, per camera: antialiased, Lambert-shaded.

Per camera and frame: project the posed mesh, rasterize it at `supersample` times the resolution only
inside the subject's bounding box (where antialiasing pays off), shade it (texture x Lambert, one
directional light plus ambient; `skintrack.render.shade`), box-filter it back and composite it over
the camera's room image with the antialiased coverage. Sensor noise and quantisation come last
(`finish`), after any sub-frame averaging for motion blur.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.render.raster import rasterize, scale_pixels
from skintrack.render.shade import coverage, downsample, render_image, vertex_normals

#: Direction towards the key light in the world frame (from above, in front of camera 01's view).
LIGHT_DIR_WORLD = np.array([0.35, -0.45, 0.85]) / np.linalg.norm([0.35, -0.45, 0.85])
#: Intensity of surfaces facing away from the light.
AMBIENT = 0.45
#: Pixels of margin around the subject's projected bounding box.
BBOX_MARGIN = 2


@dataclass(frozen=True, eq=False)
class Appearance:
    """What the subject looks like.

    Attributes:
        triangles: (T, 3) int64 mesh triangles.
        uvs: (V, 2) float64 texture coordinates (glTF convention).
        texture: (S, S, 3) uint8 BGR.
    """

    triangles: np.ndarray
    uvs: np.ndarray
    texture: np.ndarray


@dataclass(frozen=True, eq=False)
class View:
    """One camera's rendered frame before noise.

    Attributes:
        image: (H, W, 3) float32 BGR, 0-255.
        coverage: (H, W) float32 in [0, 1], antialiased subject coverage.
    """

    image: np.ndarray
    coverage: np.ndarray


def render_view(
    camera: Camera,
    background: np.ndarray,
    vertices_world: np.ndarray,
    normals_world: np.ndarray,
    appearance: Appearance,
    supersample: int = 2,
) -> View:
    """Render the subject over `background` as seen by `camera`.

    Args:
        camera: the camera.
        background: (H, W, 3) float32 BGR room image of this camera.
        vertices_world: (V, 3) float64 posed vertices, world frame.
        normals_world: (V, 3) float64 unit vertex normals, world frame.
        appearance: triangles, UVs, texture.
        supersample: integer antialiasing factor inside the subject's box (1 disables it).

    Returns:
        View(image (H, W, 3) float32, coverage (H, W) float32).
    """
    H, W = camera.height, camera.width
    image = background.copy()
    cover = np.zeros((H, W), np.float32)
    z = camera.to_cam(vertices_world)[:, 2]
    uv = camera.project(vertices_world)
    front = z > 1e-3
    if not front.any():
        return View(image, cover)
    u, v = uv[front, 0], uv[front, 1]
    x0 = int(max(0, np.floor(u.min()) - BBOX_MARGIN))
    x1 = int(min(W, np.ceil(u.max()) + BBOX_MARGIN + 1))
    y0 = int(max(0, np.floor(v.min()) - BBOX_MARGIN))
    y1 = int(min(H, np.ceil(v.max()) + BBOX_MARGIN + 1))
    if x1 <= x0 or y1 <= y0:
        return View(image, cover)
    s = int(supersample)
    px = np.empty((vertices_world.shape[0], 3))
    px[:, :2] = np.where(front[:, None], uv, -1e6)
    px[:, 2] = np.where(front, z, -1.0)
    hi = scale_pixels(px, s)
    hi[:, 0] -= x0 * s
    hi[:, 1] -= y0 * s
    w, h = (x1 - x0) * s, (y1 - y0) * s
    raster = rasterize(hi, appearance.triangles, w, h, cull_backfaces=True)
    normals_cam = normals_world @ camera.R.T
    light_cam = camera.R @ LIGHT_DIR_WORLD
    black = np.zeros((h, w, 3), np.uint8)
    fg = render_image(raster, appearance.uvs, appearance.triangles, appearance.texture, normals_cam, light_cam, AMBIENT, black)
    cov = coverage(raster, s)
    col = downsample(fg.astype(np.float32), s)  # premultiplied: the background was black
    region = image[y0:y1, x0:x1]
    image[y0:y1, x0:x1] = col + (1.0 - cov)[..., None] * region
    cover[y0:y1, x0:x1] = cov
    return View(image, cover)


def posed_surface(vertices_model: np.ndarray, world_from_model: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-frame vertices (V, 3) and unit normals (V, 3) of a posed mesh given in the model frame."""
    R, t = world_from_model[:3, :3], world_from_model[:3, 3]
    verts = vertices_model @ R.T + t
    return verts, vertex_normals(verts, triangles)


def finish(image: np.ndarray, noise_sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Add Gaussian sensor noise (sigma on 0-255) and quantise: (H, W, 3) float32 -> uint8 BGR."""
    out = image
    if noise_sigma > 0:
        out = image + rng.standard_normal(image.shape, dtype=np.float32) * np.float32(noise_sigma)
    return np.clip(out + 0.5, 0.0, 255.0).astype(np.uint8)
