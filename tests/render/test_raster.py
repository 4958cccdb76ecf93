"""Fast rasterizer against the reference, tie rules, clipping, and the analytic area of a sphere."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.render import raster, raster_reference
from tests.render.meshes import icosphere, intrinsics, look_at, project

#: Depth agreement between the fast and the reference rasterizer (metres).
DEPTH_ATOL = 1e-5
#: Relative error allowed on a sphere's projected area.
AREA_RTOL = 0.01


def _compare(verts, tris, width, height, **kw):
    fast = raster.rasterize(verts, tris, width, height, **kw)
    ref = raster_reference.rasterize(verts, tris, width, height, **kw)
    assert fast.depth.dtype == np.float32 and fast.tri_id.dtype == np.int32 and fast.bary.dtype == np.float32
    assert fast.depth.shape == (height, width) and fast.bary.shape == (height, width, 3)
    np.testing.assert_array_equal(np.isfinite(fast.depth), np.isfinite(ref.depth))
    covered = np.isfinite(ref.depth)
    np.testing.assert_allclose(fast.depth[covered], ref.depth[covered], atol=DEPTH_ATOL, rtol=0)
    differ = fast.tri_id != ref.tri_id
    # Different triangles only where both surfaces are at the same depth (an exact tie).
    assert np.all(np.abs(fast.depth[differ] - ref.depth[differ]) <= DEPTH_ATOL)
    same = ~differ & covered
    np.testing.assert_allclose(fast.bary[same], ref.bary[same], atol=1e-5)
    return fast, ref


@pytest.mark.parametrize("seed", range(6))
def test_random_meshes_match_reference(seed):
    rng = np.random.default_rng(seed)
    width, height = 37, 29
    n_v, n_t = 40, 30
    verts = np.column_stack(
        [rng.uniform(-10, width + 10, n_v), rng.uniform(-10, height + 10, n_v), rng.uniform(0.5, 4.0, n_v)]
    )
    # Some vertices on the pixel grid and on half-pixel positions to exercise exact ties.
    verts[:10, :2] = np.round(verts[:10, :2])
    verts[10:15, :2] = np.round(verts[10:15, :2]) + 0.5
    tris = rng.integers(0, n_v, (n_t, 3))
    fast, _ = _compare(verts, tris, width, height)
    assert np.count_nonzero(fast.tri_id >= 0) > 0.3 * width * height
    _compare(verts, tris, width, height, cull_backfaces=True)


def test_degenerate_offscreen_and_near_plane_triangles():
    verts = np.array(
        [
            [2.0, 2.0, 1.0], [12.0, 2.0, 1.0], [2.0, 12.0, 1.0],  # ordinary
            [3.0, 3.0, 1.0], [6.0, 6.0, 1.0], [9.0, 9.0, 1.0],  # collinear
            [-30.0, -30.0, 1.0], [-20.0, -30.0, 1.0], [-30.0, -20.0, 1.0],  # off-screen
            [5.0, 5.0, -1.0], [25.0, 5.0, 2.0], [5.0, 15.0, 2.0],  # behind the camera
            [5.0, 5.0, 1e-4], [25.0, 5.0, 2.0], [5.0, 15.0, 2.0],  # inside the near plane
            [4.0, 4.0, 1.0], [4.0, 4.0, 1.0], [8.0, 1.0, 1.0],  # two equal corners
            [-5.0, -5.0, 3.0], [60.0, -5.0, 3.0], [-5.0, 60.0, 3.0],  # covers the whole image
        ]
    )
    tris = np.arange(len(verts)).reshape(-1, 3)
    fast, _ = _compare(verts, tris, 20, 16)
    assert set(np.unique(fast.tri_id)) == {0, 6}


def test_shared_edges_cover_each_pixel_once():
    rng = np.random.default_rng(7)
    for _ in range(20):
        # A convex quad split along a diagonal, both windings, corners on and off the pixel grid.
        c = np.array([[3.0, 2.0], [18.0, 4.0], [16.0, 15.0], [2.0, 13.0]]) + rng.normal(0, 1.5, (4, 2))
        if rng.random() < 0.5:
            c = np.round(c * 2) / 2
        verts = np.column_stack([c, rng.uniform(1.0, 2.0, 4)])
        tris = np.array([[0, 1, 2], [0, 2, 3]]) if rng.random() < 0.5 else np.array([[0, 2, 1], [0, 3, 2]])
        counts = np.zeros((20, 22), dtype=int)
        for t in tris:
            counts += raster.rasterize(verts, t[None], 22, 20).tri_id >= 0
        whole = raster.rasterize(verts[[0, 1, 2, 3]], np.array([[0, 1, 2], [0, 2, 3]]), 22, 20)
        assert counts.max() == 1
        np.testing.assert_array_equal(counts == 1, whole.tri_id >= 0)
        # Every pixel centre strictly inside the quad is covered.
        yy, xx = np.mgrid[0:20, 0:22]
        inside = np.ones_like(counts, dtype=bool)
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            inside &= (b[0] - a[0]) * (yy - a[1]) - (b[1] - a[1]) * (xx - a[0]) > 1e-2
        assert np.all(counts[inside] == 1)


def test_axis_aligned_square_follows_top_left_rule():
    verts = np.array([[2.0, 3.0, 1.0], [9.0, 3.0, 1.0], [9.0, 8.0, 1.0], [2.0, 8.0, 1.0]])
    r = raster.rasterize(verts, np.array([[0, 1, 2], [0, 2, 3]]), 12, 10)
    rows, cols = np.nonzero(r.tri_id >= 0)
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (2, 8, 3, 7)
    assert rows.size == 7 * 5


def test_perspective_correct_depth_and_barycentrics():
    # A plane z = 2 + 0.5 x in the camera frame, seen by f = 50 px, centre (20, 15).
    K = intrinsics(50.0, 41, 31)
    pts = np.array([[-0.5, -0.4, 0.0], [0.6, -0.4, 0.0], [0.6, 0.4, 0.0]])
    pts[:, 2] = 2.0 + 0.5 * pts[:, 0]
    verts = project(pts, K, np.eye(4))
    r = raster.rasterize(verts, np.array([[0, 1, 2]]), 41, 31)
    rows, cols = np.nonzero(r.tri_id == 0)
    assert rows.size > 50
    # Ray through each pixel centre meets the plane at z = 2 / (1 - 0.5 x_n).
    xn = (cols - K[0, 2]) / K[0, 0]
    # (Vertices are snapped to 1/256 px, which tilts the plane by up to ~1e-5 relative.)
    np.testing.assert_allclose(r.depth[rows, cols], 2.0 / (1.0 - 0.5 * xn), rtol=5e-5)
    # Barycentrics reproduce the 3D point.
    surf = r.bary[rows, cols] @ pts
    np.testing.assert_allclose(surf[:, 2], r.depth[rows, cols], rtol=1e-5)
    np.testing.assert_allclose(surf[:, 0] / surf[:, 2] * K[0, 0] + K[0, 2], cols, atol=1e-3)
    np.testing.assert_allclose(r.bary[rows, cols].sum(axis=1), 1.0, atol=1e-6)


def test_occlusion_keeps_nearest_and_backface_culling():
    front = [[0.0, 0.0, 1.0], [0.0, 10.0, 1.0], [10.0, 0.0, 1.0]]  # negative area: front-facing
    back = [[0.0, 0.0, 2.0], [10.0, 0.0, 2.0], [0.0, 10.0, 2.0]]  # positive area: back-facing
    verts = np.array(back + front)
    tris = np.array([[0, 1, 2], [3, 4, 5]])
    r = raster.rasterize(verts, tris, 12, 12)
    assert set(np.unique(r.tri_id)) == {-1, 1}
    np.testing.assert_allclose(r.depth[r.tri_id == 1], 1.0)
    culled = raster.rasterize(verts, tris, 12, 12, cull_backfaces=True)
    np.testing.assert_array_equal(culled.tri_id, r.tri_id)
    alone = raster.rasterize(verts, tris[:1], 12, 12, cull_backfaces=True)
    assert np.all(alone.tri_id == -1)
    assert np.count_nonzero(raster.rasterize(verts, tris[:1], 12, 12).tri_id == 0) > 40


@pytest.mark.parametrize(
    "eye, target",
    [((3.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((2.0, 1.0, 0.5), (0.5, 0.2, 0.1)), ((0.5, -2.5, 1.0), (0.1, 0.0, -0.02))],
)
def test_sphere_area_matches_projected_ellipse(eye, target):
    radius, f, width, height = 0.2, 1200.0, 320, 240
    verts, tris = icosphere(4, radius)
    K = intrinsics(f, width, height)
    cam_from_world = look_at(np.array(eye), np.array(target))
    r = raster.rasterize(project(verts, K, cam_from_world), tris, width, height)
    # The tangent cone of half-angle a around the centre's ray (angle th from the axis) cuts the
    # image plane in an ellipse with semi-axes f sin a cos a / (cos^2 th - sin^2 a) and
    # f sin a / sqrt(cos^2 th - sin^2 a); its centre is in the image for these views.
    centre = cam_from_world[:3, 3]
    dist = np.linalg.norm(centre)
    sin_a, cos_th = radius / dist, centre[2] / dist
    den = cos_th**2 - sin_a**2
    expected = np.pi * (f * sin_a * np.sqrt(1 - sin_a**2) / den) * (f * sin_a / np.sqrt(den))
    area = np.count_nonzero(r.tri_id >= 0)
    assert not np.any(r.tri_id[[0, -1], :] >= 0) and not np.any(r.tri_id[:, [0, -1]] >= 0)
    assert abs(area / expected - 1.0) < AREA_RTOL
    ys, xs = np.nonzero(r.tri_id >= 0)
    np.testing.assert_allclose(r.depth[ys, xs].min(), dist - radius, rtol=2e-3)


def test_scale_pixels_keeps_pixel_centres():
    verts = np.array([[0.0, 0.0, 1.0], [9.0, 4.0, 2.0], [-0.5, -0.5, 3.0]])
    scaled = raster.scale_pixels(verts, 2.0)
    np.testing.assert_allclose(scaled, [[0.5, 0.5, 1.0], [18.5, 8.5, 2.0], [-0.5, -0.5, 3.0]])
    np.testing.assert_allclose(raster.scale_pixels(scaled, 0.5), verts)
    with pytest.raises(InputError):
        raster.scale_pixels(verts, 0.0)


@pytest.mark.parametrize(
    "verts, tris, size",
    [
        (np.zeros((3, 2)), np.array([[0, 1, 2]]), (4, 4)),
        (np.zeros((3, 3)), np.array([[0, 1, 3]]), (4, 4)),
        (np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]]), (4, 4)),
        (np.zeros((3, 3)), np.array([[0, 1, 2]]), (0, 4)),
    ],
)
def test_bad_input_raises(verts, tris, size):
    with pytest.raises(InputError):
        raster.rasterize(verts, tris, *size)
    with pytest.raises(InputError):
        raster_reference.rasterize(verts, tris, *size)


def test_empty_mesh():
    r = raster.rasterize(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), 5, 4)
    assert np.all(r.tri_id == -1) and np.all(np.isinf(r.depth))
