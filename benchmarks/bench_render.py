"""Render timings: a ~15k-vertex / 27k-triangle body seen by a 1034 x 778 camera (~10% of the image).

Run: python benchmarks/bench_render.py [--repeats N]. Uses /work/shared/data/models/anny_neutral.glb
(positions and indices read with pygltflib) when present, else a procedural ellipsoid of similar size.
Prints the median of each stage after JIT warm-up.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pygltflib

# Runnable from a checkout without installing the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.render import raster, shade, visibility  # noqa: E402

GLB = Path(__file__).resolve().parents[2] / "shared" / "data" / "models" / "anny_neutral.glb"
WIDTH, HEIGHT = 1034, 778


def _accessor(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    data = gltf.binary_blob()
    dtype = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}[acc.componentType]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    stride = view.byteStride or np.dtype(dtype).itemsize * width
    raw = np.frombuffer(data, dtype=np.uint8, count=stride * (acc.count - 1) + np.dtype(dtype).itemsize * width, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(acc.count, np.dtype(dtype).itemsize * width), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width)


def body_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str]:
    """(V, 3) model-frame vertices (+Y up), (T, 3) triangles, (V, 2) uvs or None, and a label."""
    if GLB.exists():
        gltf = pygltflib.GLTF2().load(str(GLB))
        prim = gltf.meshes[0].primitives[0]
        verts = _accessor(gltf, prim.attributes.POSITION).astype(np.float64)
        tris = _accessor(gltf, prim.indices).reshape(-1, 3).astype(np.int64)
        uvs = _accessor(gltf, prim.attributes.TEXCOORD_0).astype(np.float64)
        return verts, tris, uvs, GLB.name
    n_lat, n_lon = 100, 150
    lat = np.linspace(0, np.pi, n_lat)
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    verts = np.column_stack([0.25 * np.sin(la).ravel() * np.cos(lo).ravel(), -0.8 * np.cos(la).ravel(),
                             0.15 * np.sin(la).ravel() * np.sin(lo).ravel()])
    idx = np.arange(n_lat * n_lon).reshape(n_lat, n_lon)
    a, b = idx[:-1], np.roll(idx, -1, axis=1)[:-1]
    c, d = idx[1:], np.roll(idx, -1, axis=1)[1:]
    tris = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    return verts, tris, None, "procedural ellipsoid"


def project_front(verts_model: np.ndarray, f: float, dist: float) -> np.ndarray:
    """(V, 3) [u, v, z_cam]: a camera `dist` m in front of the subject (facing +Z), image up = +Y.

    cam_from_model = [diag(1, -1, -1) | (0, 0, dist)]: the camera looks along -Z with +Y up.
    """
    pc = np.column_stack([verts_model[:, 0], -verts_model[:, 1], dist - verts_model[:, 2]])
    return np.column_stack([f * pc[:, 0] / pc[:, 2] + (WIDTH - 1) / 2, f * pc[:, 1] / pc[:, 2] + (HEIGHT - 1) / 2, pc[:, 2]])


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=30, help="timed runs per stage")
    args = parser.parse_args()
    verts, tris, uvs, label = body_mesh()
    verts_px = project_front(verts, f=1150.0, dist=3.0)
    r = raster.rasterize(verts_px, tris, WIDTH, HEIGHT)
    cover = np.count_nonzero(r.tri_id >= 0) / (WIDTH * HEIGHT)
    print(f"mesh: {label}, {len(verts)} vertices, {len(tris)} triangles; {WIDTH}x{HEIGHT}, coverage {100 * cover:.1f}%")
    vis = visibility.visible_vertices(verts_px, r)
    adjacency = visibility.edge_adjacency(tris, verts)
    contour = visibility.contour_vertices(verts_px, tris, r, vis, adjacency=adjacency)
    print(f"visible vertices {np.count_nonzero(vis)}, contour vertices {len(contour.ids)}")
    half = raster.scale_pixels(verts_px, 0.5)
    print(f"rasterize full res        {median_ms(lambda: raster.rasterize(verts_px, tris, WIDTH, HEIGHT), args.repeats):7.2f} ms")
    print(f"rasterize half res        {median_ms(lambda: raster.rasterize(half, tris, WIDTH // 2, HEIGHT // 2), args.repeats):7.2f} ms")
    print(f"visible_vertices          {median_ms(lambda: visibility.visible_vertices(verts_px, r), args.repeats):7.2f} ms")
    print(f"contour_vertices          {median_ms(lambda: visibility.contour_vertices(verts_px, tris, r, vis, adjacency=adjacency), args.repeats):7.2f} ms")
    print(f"edge_adjacency (once)     {median_ms(lambda: visibility.edge_adjacency(tris, verts), 3):7.2f} ms")
    s = 2
    if uvs is None:
        uvs = np.zeros((len(verts), 2))
    normals_cam = shade.vertex_normals(verts, tris) * [1.0, -1.0, -1.0]
    rng = np.random.default_rng(0)
    tex = rng.integers(0, 256, (512, 512, 3), dtype=np.uint8)
    bg = np.zeros((HEIGHT * s, WIDTH * s, 3), dtype=np.uint8)
    hi_px = raster.scale_pixels(verts_px, s)

    def synth() -> None:
        hi = raster.rasterize(hi_px, tris, WIDTH * s, HEIGHT * s)
        img = shade.render_image(hi, uvs, tris, tex, normals_cam, np.array([0.3, -0.5, -0.8]), 0.3, bg)
        shade.downsample(img, s)
        shade.coverage(hi, s)

    print(f"synthetic image 2x SSAA   {median_ms(synth, max(3, args.repeats // 5)):7.2f} ms")


if __name__ == "__main__":
    main()
