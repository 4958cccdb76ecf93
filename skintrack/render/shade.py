"""Textured, Lambert-shaded images of a rasterized mesh, for synthetic takes; supersampling filters.

Antialiasing is by supersampling: rasterize at s times the resolution (`raster.scale_pixels`), shade
with `render_image` over a background of that size, then `downsample(image, s)`; the matching soft
mask is `coverage(raster_hi, s)`.

Texture coordinates follow glTF: (0, 0) is the top-left corner of the texture image, u to the right,
v down; texel (x, y) has its centre at ((x + 0.5) / Wt, (y + 0.5) / Ht). Lookups wrap (glTF REPEAT).
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from skintrack.errors import InputError
from skintrack.render.raster import Raster


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray, *, weld: bool = True) -> np.ndarray:
    """Area-weighted vertex normals of a mesh wound counter-clockwise seen from outside.

    Args:
        vertices: (V, 3) float64 positions, any frame (the normals are in the same frame).
        triangles: (T, 3) int vertex indices.
        weld: give vertices with identical positions (split at UV seams) one common normal.

    Returns:
        (V, 3) float64 unit normals; zeros for vertices of no (non-degenerate) triangle.
    """
    verts = np.asarray(vertices, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise InputError(f"vertices must have shape (V, 3), got {verts.shape}")
    tris = np.asarray(triangles)
    if tris.ndim != 2 or tris.shape[1] != 3 or not np.issubdtype(tris.dtype, np.integer):
        raise InputError(f"triangles must be an integer array of shape (T, 3), got {tris.dtype} {tris.shape}")
    if tris.size and (tris.min() < 0 or tris.max() >= verts.shape[0]):
        raise InputError(f"triangle vertex indices must lie in [0, {verts.shape[0]})")
    p = verts[tris]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    if weld:
        _, group = np.unique(verts, axis=0, return_inverse=True)
        group = group.reshape(-1)
    else:
        group = np.arange(verts.shape[0])
    n_groups = int(group.max()) + 1 if group.size else 0
    acc = np.zeros((n_groups, 3))
    for k in range(3):
        for c in range(3):
            acc[:, c] += np.bincount(group[tris[:, k]], weights=face[:, c], minlength=n_groups)
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    unit = np.divide(acc, length, out=np.zeros_like(acc), where=length > 0)
    return unit[group]


@numba.njit(cache=True, nogil=True)
def _texel(texture, x, y, c):
    th, tw = texture.shape[0], texture.shape[1]
    return texture[y % th, x % tw, c]


@numba.njit(cache=True, nogil=True)
def _shade_kernel(tri_id, bary, uvs, tris, texture, normals, light, ambient, out):
    height, width = tri_id.shape
    th, tw = texture.shape[0], texture.shape[1]
    for py in range(height):
        for px in range(width):
            t = tri_id[py, px]
            if t < 0:
                continue
            i0, i1, i2 = tris[t, 0], tris[t, 1], tris[t, 2]
            b0, b1, b2 = bary[py, px, 0], bary[py, px, 1], bary[py, px, 2]
            tu = b0 * uvs[i0, 0] + b1 * uvs[i1, 0] + b2 * uvs[i2, 0]
            tv = b0 * uvs[i0, 1] + b1 * uvs[i1, 1] + b2 * uvs[i2, 1]
            nx = b0 * normals[i0, 0] + b1 * normals[i1, 0] + b2 * normals[i2, 0]
            ny = b0 * normals[i0, 1] + b1 * normals[i1, 1] + b2 * normals[i2, 1]
            nz = b0 * normals[i0, 2] + b1 * normals[i1, 2] + b2 * normals[i2, 2]
            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
            lambert = 0.0
            if nn > 0.0:
                lambert = max((nx * light[0] + ny * light[1] + nz * light[2]) / nn, 0.0)
            intensity = ambient + (1.0 - ambient) * lambert
            x = tu * tw - 0.5
            y = tv * th - 0.5
            x0 = np.floor(x)
            y0 = np.floor(y)
            fx = x - x0
            fy = y - y0
            ix = int(x0)
            iy = int(y0)
            for c in range(3):
                val = (
                    (1.0 - fx) * (1.0 - fy) * _texel(texture, ix, iy, c)
                    + fx * (1.0 - fy) * _texel(texture, ix + 1, iy, c)
                    + (1.0 - fx) * fy * _texel(texture, ix, iy + 1, c)
                    + fx * fy * _texel(texture, ix + 1, iy + 1, c)
                )
                out[py, px, c] = np.uint8(min(max(np.floor(val * intensity + 0.5), 0.0), 255.0))


def render_image(
    raster: Raster,
    vertex_uvs: np.ndarray,
    triangles: np.ndarray,
    texture: np.ndarray,
    vertex_normals_cam: np.ndarray,
    light_dir_cam: np.ndarray,
    ambient: float,
    background: np.ndarray,
) -> np.ndarray:
    """Shade the rasterized mesh: bilinear texture lookup times (ambient + (1 - ambient) Lambert).

    Args:
        raster: the mesh rasterized at the output size H x W.
        vertex_uvs: (V, 2) float64 texture coordinates (glTF convention, see the module docstring).
        triangles: (T, 3) int, the rasterized triangles.
        texture: (Ht, Wt, 3) uint8 BGR.
        vertex_normals_cam: (V, 3) float64 unit normals in the camera frame.
        light_dir_cam: (3,) float64 direction from the surface towards the light, camera frame.
        ambient: in [0, 1], the intensity of surfaces facing away from the light.
        background: (H, W, 3) uint8 BGR, shown where the mesh is not.

    Returns:
        (H, W, 3) uint8 BGR image.
    """
    h, w = raster.height, raster.width
    bg = np.asarray(background)
    if bg.shape != (h, w, 3) or bg.dtype != np.uint8:
        raise InputError(f"background must be ({h}, {w}, 3) uint8, got {bg.dtype} {bg.shape}")
    tex = np.ascontiguousarray(texture)
    if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8 or tex.shape[0] < 1 or tex.shape[1] < 1:
        raise InputError(f"texture must be (Ht, Wt, 3) uint8, got {tex.dtype} {tex.shape}")
    tris = np.ascontiguousarray(triangles, dtype=np.int64)
    uvs = np.ascontiguousarray(vertex_uvs, dtype=np.float64)
    normals = np.ascontiguousarray(vertex_normals_cam, dtype=np.float64)
    n_vertices = uvs.shape[0]
    if uvs.ndim != 2 or uvs.shape[1] != 2:
        raise InputError(f"vertex_uvs must have shape (V, 2), got {uvs.shape}")
    if normals.shape != (n_vertices, 3):
        raise InputError(f"vertex_normals_cam must have shape ({n_vertices}, 3), got {normals.shape}")
    if tris.ndim != 2 or tris.shape[1] != 3 or (tris.size and (tris.min() < 0 or tris.max() >= n_vertices)):
        raise InputError(f"triangles must have shape (T, 3) with indices in [0, {n_vertices})")
    if raster.tri_id.size and int(raster.tri_id.max()) >= tris.shape[0]:
        raise InputError("raster refers to more triangles than given")
    light = np.asarray(light_dir_cam, dtype=np.float64).reshape(-1)
    norm = np.linalg.norm(light) if light.shape == (3,) else 0.0
    if not norm > 0:
        raise InputError(f"light_dir_cam must be a non-zero 3-vector, got {light_dir_cam}")
    if not 0.0 <= ambient <= 1.0:
        raise InputError(f"ambient must lie in [0, 1], got {ambient}")
    out = bg.copy()
    _shade_kernel(raster.tri_id, raster.bary, uvs, tris, tex, normals, light / norm, float(ambient), out)
    return out


def _check_factor(shape: tuple[int, ...], s: int) -> int:
    if int(s) != s or s < 1:
        raise InputError(f"supersampling factor must be a positive integer, got {s}")
    s = int(s)
    if shape[0] % s or shape[1] % s:
        raise InputError(f"image size {shape[1]} x {shape[0]} is not a multiple of the factor {s}")
    return s


def downsample(image: np.ndarray, s: int) -> np.ndarray:
    """Box-filter an image rendered at s times the resolution back to the output size.

    OpenCV's INTER_AREA resize, which for an integer factor is the mean of each s x s block
    (uint8: rounded to nearest, exact halves may round either way for s > 3).

    Args:
        image: (s H, s W, C) with C <= 4, or (s H, s W); uint8, float32 or float64.
        s: integer factor >= 1.

    Returns:
        (H, W, C) or (H, W), same dtype as `image`.
    """
    img = np.asarray(image)
    if img.ndim not in (2, 3) or (img.ndim == 3 and not 1 <= img.shape[2] <= 4):
        raise InputError(f"image must have shape (H, W) or (H, W, C <= 4), got {img.shape}")
    if img.dtype not in (np.uint8, np.float32, np.float64):
        raise InputError(f"image must be uint8, float32 or float64, got {img.dtype}")
    s = _check_factor(img.shape, s)
    h, w = img.shape[0] // s, img.shape[1] // s
    if s == 1:
        return img.copy()
    out = cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA)
    return out.reshape((h, w) + img.shape[2:])


def coverage(raster_hi: Raster, s: int) -> np.ndarray:
    """Antialiased silhouette matching `downsample`: fraction of covered subsamples per output pixel.

    Args:
        raster_hi: the mesh rasterized at s times the output resolution.
        s: integer factor >= 1.

    Returns:
        (H, W) float32 in [0, 1].
    """
    return downsample((raster_hi.tri_id >= 0).view(np.uint8).astype(np.float32), s)
