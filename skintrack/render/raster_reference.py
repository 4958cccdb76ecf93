"""Slow, obviously correct rasterizer that `skintrack.render.raster.rasterize` is tested against.

Same rules as the fast one (see `skintrack.render.raster`), written the plain way: for every
triangle in order, test every pixel centre of the image against the three edge functions (exact
integers on the 1/256 px grid), then depth-test. No bounding boxes, no incremental evaluation.
"""

from __future__ import annotations

import math

import numpy as np

from skintrack.render.raster import GUARD_PX, SUBPIXEL, Raster, check_inputs


def _snap(x: float) -> int:
    return int(math.floor(x * SUBPIXEL + 0.5))


def _edge(ax: int, ay: int, bx: int, by: int, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Edge function of a->b at points p (int64): > 0 left of the edge in a positive triangle."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def _inside(w: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """Strictly inside, or exactly on an edge that keeps its centres (top-left rule)."""
    owns = dy < 0 or (dy == 0 and dx > 0)
    return (w > 0) | ((w == 0) & owns)


def rasterize(
    verts_px: np.ndarray,
    triangles: np.ndarray,
    width: int,
    height: int,
    *,
    near: float = 1e-3,
    cull_backfaces: bool = False,
) -> Raster:
    """Reference z-buffer rasterization; arguments and result as `skintrack.render.raster.rasterize`."""
    verts, tris = check_inputs(verts_px, triangles, width, height)
    height, width = int(height), int(width)
    depth = np.full((height, width), np.inf, dtype=np.float32)
    tri_id = np.full((height, width), -1, dtype=np.int32)
    bary = np.zeros((height, width, 3), dtype=np.float32)
    py, px = np.mgrid[0:height, 0:width].astype(np.int64) * SUBPIXEL
    for t, corners in enumerate(tris):
        p = verts[corners]
        if not np.all(np.isfinite(p)) or np.any(p[:, 2] <= near) or np.any(np.abs(p[:, :2]) > GUARD_PX):
            continue
        x = [_snap(p[k, 0]) for k in range(3)]
        y = [_snap(p[k, 1]) for k in range(3)]
        area = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0])
        if area == 0 or (cull_backfaces and area > 0):
            continue
        order = [0, 1, 2] if area > 0 else [0, 2, 1]
        a, b, c = order
        area = abs(area)
        # Weight of corner k: edge function of the opposite edge, in the positive orientation.
        w = {
            a: _edge(x[b], y[b], x[c], y[c], px, py),
            b: _edge(x[c], y[c], x[a], y[a], px, py),
            c: _edge(x[a], y[a], x[b], y[b], px, py),
        }
        inside = (
            _inside(w[a], x[c] - x[b], y[c] - y[b])
            & _inside(w[b], x[a] - x[c], y[a] - y[c])
            & _inside(w[c], x[b] - x[a], y[b] - y[a])
        )
        for row, col in zip(*np.nonzero(inside)):
            # 1/z is affine in the image: 1/z = sum_k l_k / z_k with l_k = w_k / area.
            q = {k: float(w[k][row, col]) * ((1.0 / area) / p[k, 2]) for k in (a, b, c)}
            inv_s = 1.0 / (q[a] + q[b] + q[c])
            z = np.float32(inv_s)
            if z < depth[row, col]:
                depth[row, col] = z
                tri_id[row, col] = t
                bary[row, col] = [q[0] * inv_s, q[1] * inv_s, q[2] * inv_s]
    return Raster(depth=depth, tri_id=tri_id, bary=bary)
