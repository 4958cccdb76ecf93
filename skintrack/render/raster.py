"""Fast z-buffer triangle rasterizer (numba): depth, triangle id and perspective-correct barycentrics.

Rules, shared with the reference implementation `skintrack.render.raster_reference`:

* Pixel (u, v) has its centre at integer coordinates (`skintrack.conventions`); a pixel is covered by
  a triangle when its centre lies inside the triangle's projection.
* Vertex positions are snapped to a fixed-point grid of 1/256 px (`SUBPIXEL`, rounding half up) and the
  edge functions are evaluated exactly in int64, so that coverage is decided without rounding error.
* Ties (a pixel centre exactly on an edge) follow a top-left rule: the centre counts as inside when it
  would be inside after moving it by (+eps, +eps**2), so centres on left and top edges are kept.
  Triangles that tile a region therefore cover each pixel centre in it exactly once: shared edges
  have neither cracks nor double coverage.
* Triangles are dropped when a vertex has z <= near, a coordinate is not finite or lies beyond
  `GUARD_PX` pixels from the origin, or their snapped area is zero.
* Depth test: the candidate depth, rounded to float32, must be strictly smaller than the stored one,
  so at equal depth the triangle listed first wins.
* Depth is interpolated perspective-correctly: 1/z is affine in the image, the barycentrics of the
  surface point are (l_i / z_i) / sum_j (l_j / z_j) from the image-space ones l_i.
* Orientation: with positive focal lengths, a triangle wound counter-clockwise as seen from the camera
  (glTF's front faces) has a negative signed area (u_b - u_a)(v_c - v_a) - (v_b - v_a)(u_c - u_a);
  `cull_backfaces=True` drops the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from skintrack.errors import InputError
from skintrack.kernels import readonly

#: Fixed-point subpixel resolution of snapped vertex coordinates (steps per pixel).
SUBPIXEL = 256
#: Triangles with a vertex farther than this from the origin (in pixels) are dropped (int64 headroom).
GUARD_PX = float(1 << 21)


@dataclass(frozen=True, eq=False)
class Raster:
    """Result of rasterizing a triangle mesh into an H x W image.

    Attributes:
        depth: (H, W) float32, camera-frame z (metres) of the closest surface; +inf where nothing.
        tri_id: (H, W) int32, index of the visible triangle; -1 where nothing.
        bary: (H, W, 3) float32, perspective-correct barycentrics of the pixel centre in that triangle,
            weights of triangles[tri_id, 0..2]; zeros where nothing. None when not asked for.
    """

    depth: np.ndarray
    tri_id: np.ndarray
    bary: np.ndarray | None

    @property
    def height(self) -> int:
        return int(self.depth.shape[0])

    @property
    def width(self) -> int:
        return int(self.depth.shape[1])


def scale_pixels(verts_px: np.ndarray, scale: float) -> np.ndarray:
    """Image positions for an image `scale` times larger (or smaller) in each direction.

    Pixel centres sit at integers, so u' = (u + 0.5) * scale - 0.5 (likewise v); z is unchanged.

    Args:
        verts_px: (V, 3) float64 [u, v, z_cam] in the original image.
        scale: size factor, > 0 (e.g. 2 for 2x supersampling, 0.5 for half resolution).

    Returns:
        (V, 3) float64 [u', v', z_cam].
    """
    if not scale > 0:
        raise InputError(f"scale must be > 0, got {scale}")
    out = np.array(verts_px, dtype=np.float64, copy=True)
    out[:, :2] = (out[:, :2] + 0.5) * scale - 0.5
    return out


def check_inputs(verts_px: np.ndarray, triangles: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert the rasterizer inputs; returns (verts (V,3) float64, triangles (T,3) int64)."""
    verts = np.ascontiguousarray(verts_px, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise InputError(f"verts_px must have shape (V, 3), got {verts.shape}")
    tris = np.asarray(triangles)
    if tris.size == 0:
        tris = tris.reshape(0, 3)
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise InputError(f"triangles must have shape (T, 3), got {tris.shape}")
    if not np.issubdtype(tris.dtype, np.integer):
        raise InputError(f"triangles must be integers, got dtype {tris.dtype}")
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    if tris.size and (tris.min() < 0 or tris.max() >= verts.shape[0]):
        raise InputError(f"triangle vertex indices must lie in [0, {verts.shape[0]})")
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise InputError(f"image size must be positive integers, got {width} x {height}")
    return verts, tris


@numba.njit(cache=True, nogil=True)
def _snap(x: float) -> int:
    return np.int64(np.floor(x * SUBPIXEL + 0.5))


@numba.njit(cache=True, nogil=True)
def _owns_edge(dx: int, dy: int) -> bool:
    # Edge a->b of a positively oriented triangle keeps centres lying exactly on it when the
    # perturbed centre (p.x + eps, p.y + eps**2) is inside: dx * eps**2 - dy * eps > 0.
    return dy < 0 or (dy == 0 and dx > 0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _raster_kernel(verts, tris, near, cull, depth, tri_id, bary, want_bary):
    height, width = depth.shape
    n_tri = tris.shape[0]
    for t in range(n_tri):
        i0 = tris[t, 0]
        i1 = tris[t, 1]
        i2 = tris[t, 2]
        ok = True
        for i in (i0, i1, i2):
            u = verts[i, 0]
            v = verts[i, 1]
            z = verts[i, 2]
            if not (z > near) or not np.isfinite(z):
                ok = False
            if not (abs(u) <= GUARD_PX) or not (abs(v) <= GUARD_PX):
                ok = False
        if not ok:
            continue
        x0 = _snap(verts[i0, 0])
        y0 = _snap(verts[i0, 1])
        x1 = _snap(verts[i1, 0])
        y1 = _snap(verts[i1, 1])
        x2 = _snap(verts[i2, 0])
        y2 = _snap(verts[i2, 1])
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if area == 0:
            continue
        if cull and area > 0:
            continue
        # Slots a, b, c: the triangle reordered to positive area; k* map slots to triangle corners.
        ka, kb, kc = 0, 1, 2
        xa, ya, xb, yb, xc, yc = x0, y0, x1, y1, x2, y2
        if area < 0:
            kb, kc = 2, 1
            xb, yb, xc, yc = x2, y2, x1, y1
            area = -area
        za = verts[tris[t, ka], 2]
        zb = verts[tris[t, kb], 2]
        zc = verts[tris[t, kc], 2]
        px_min = max(-((-min(xa, xb, xc)) // SUBPIXEL), 0)
        px_max = min(max(xa, xb, xc) // SUBPIXEL, width - 1)
        py_min = max(-((-min(ya, yb, yc)) // SUBPIXEL), 0)
        py_max = min(max(ya, yb, yc) // SUBPIXEL, height - 1)
        if px_min > px_max or py_min > py_max:
            continue
        # Edge functions: w_a is opposite a (edge b->c), w_b edge c->a, w_c edge a->b;
        # w = dx * (p.y - y_start) - dy * (p.x - x_start), integer-exact.
        dxa, dya = xc - xb, yc - yb
        dxb, dyb = xa - xc, ya - yc
        dxc, dyc = xb - xa, yb - ya
        bias_a = 0 if _owns_edge(dxa, dya) else -1
        bias_b = 0 if _owns_edge(dxb, dyb) else -1
        bias_c = 0 if _owns_edge(dxc, dyc) else -1
        sx = px_min * SUBPIXEL
        sy = py_min * SUBPIXEL
        row_a = dxa * (sy - yb) - dya * (sx - xb)
        row_b = dxb * (sy - yc) - dyb * (sx - xc)
        row_c = dxc * (sy - ya) - dyc * (sx - xa)
        step_xa, step_ya = -dya * SUBPIXEL, dxa * SUBPIXEL
        step_xb, step_yb = -dyb * SUBPIXEL, dxb * SUBPIXEL
        step_xc, step_yc = -dyc * SUBPIXEL, dxc * SUBPIXEL
        inv_area = 1.0 / area
        # Perspective weights per unit edge function: q_k = w_k * (1 / area) / z_k.
        ca = inv_area / za
        cb = inv_area / zb
        cc = inv_area / zc
        for py in range(py_min, py_max + 1):
            wa, wb, wc = row_a, row_b, row_c
            for px in range(px_min, px_max + 1):
                if wa + bias_a >= 0 and wb + bias_b >= 0 and wc + bias_c >= 0:
                    qa = wa * ca
                    qb = wb * cb
                    qc = wc * cc
                    inv_s = 1.0 / (qa + qb + qc)
                    z = np.float32(inv_s)
                    if z < depth[py, px]:
                        depth[py, px] = z
                        tri_id[py, px] = t
                        if want_bary:
                            bary[py, px, ka] = qa * inv_s
                            bary[py, px, kb] = qb * inv_s
                            bary[py, px, kc] = qc * inv_s
                wa += step_xa
                wb += step_xb
                wc += step_xc
            row_a += step_ya
            row_b += step_yb
            row_c += step_yc


@numba.njit(cache=True, nogil=True)
def _extent_kernel(verts, near):
    lo_u, lo_v, hi_u, hi_v = np.inf, np.inf, -np.inf, -np.inf
    for i in range(verts.shape[0]):
        u = verts[i, 0]
        v = verts[i, 1]
        z = verts[i, 2]
        if not (z > near) or not np.isfinite(z) or not (abs(u) <= GUARD_PX) or not (abs(v) <= GUARD_PX):
            continue
        lo_u = min(lo_u, u)
        lo_v = min(lo_v, v)
        hi_u = max(hi_u, u)
        hi_v = max(hi_v, v)
    return lo_u, lo_v, hi_u, hi_v


def vertex_extent(verts_px: np.ndarray, near: float = 1e-3) -> tuple[float, float, float, float] | None:
    """(u_min, v_min, u_max, v_max) pixels of the vertices a triangle may be drawn from (finite, in
    front of `near`, inside `GUARD_PX`): every pixel `rasterize` can cover lies in this box. None when
    no vertex qualifies. verts_px: (V, 3) float64 [u, v, z_cam]."""
    verts = np.ascontiguousarray(verts_px, dtype=np.float64)
    lo_u, lo_v, hi_u, hi_v = _extent_kernel(verts, float(near))
    if not lo_u <= hi_u:
        return None
    return lo_u, lo_v, hi_u, hi_v


def rasterize(
    verts_px: np.ndarray,
    triangles: np.ndarray,
    width: int,
    height: int,
    *,
    near: float = 1e-3,
    cull_backfaces: bool = False,
    with_bary: bool = True,
) -> Raster:
    """Z-buffer rasterization of a triangle mesh (rules in the module docstring).

    Args:
        verts_px: (V, 3) float64 [u, v, z_cam]: pixel coordinates (OpenCV convention) and camera-frame
            depth in metres of each vertex. For another resolution, scale with `scale_pixels` first.
        triangles: (T, 3) int vertex indices.
        width, height: image size W, H in pixels.
        near: triangles with a vertex at z_cam <= near (metres) are dropped.
        cull_backfaces: drop triangles wound clockwise as seen from the camera (for a closed mesh
            the nearest surface is always front-facing, so depth and ids do not change).
        with_bary: also fill the barycentrics (else Raster.bary is None).

    Returns:
        Raster with depth (H, W) float32, tri_id (H, W) int32, bary (H, W, 3) float32 or None.
    """
    verts, tris = check_inputs(verts_px, triangles, width, height)
    depth = np.full((int(height), int(width)), np.inf, dtype=np.float32)
    tri_id = np.full((int(height), int(width)), -1, dtype=np.int32)
    bary = np.zeros((int(height), int(width), 3) if with_bary else (1, 1, 3), dtype=np.float32)
    _raster_kernel(verts, readonly(tris, np.int64), float(near), bool(cull_backfaces), depth, tri_id, bary, bool(with_bary))
    return Raster(depth=depth, tri_id=tri_id, bary=bary if with_bary else None)
