"""Textured Lambert shading, supersampling filters and vertex normals."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.render import raster, shade, visibility
from tests.render.meshes import icosphere, intrinsics, look_at, project


def _quad(width=40, height=30):
    """A camera-facing square covering pixels 5..34 x 5..24, uv (0,0) top-left to (1,1) bottom-right."""
    verts_px = np.array([[4.5, 4.5, 2.0], [34.5, 4.5, 2.0], [34.5, 24.5, 2.0], [4.5, 24.5, 2.0]])
    tris = np.array([[0, 3, 2], [0, 2, 1]])
    uvs = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    normals = np.tile([0.0, 0.0, -1.0], (4, 1))
    return verts_px, tris, uvs, normals, raster.rasterize(verts_px, tris, width, height)


def test_constant_texture_full_light_and_background():
    verts_px, tris, uvs, normals, r = _quad()
    tex = np.full((8, 8, 3), (30, 120, 250), dtype=np.uint8)
    bg = np.full((30, 40, 3), 7, dtype=np.uint8)
    img = shade.render_image(r, uvs, tris, tex, normals, np.array([0.0, 0.0, -1.0]), 0.2, bg)
    assert img.shape == (30, 40, 3) and img.dtype == np.uint8
    mask = r.tri_id >= 0
    assert np.count_nonzero(mask) == 30 * 20
    assert np.all(img[mask] == (30, 120, 250))
    assert np.all(img[~mask] == 7)


def test_lambert_and_ambient():
    verts_px, tris, uvs, normals, r = _quad()
    tex = np.full((4, 4, 3), 200, dtype=np.uint8)
    bg = np.zeros((30, 40, 3), dtype=np.uint8)
    mask = r.tri_id >= 0
    # Light at 60 degrees from the normal: intensity 0.25 + 0.75 * 0.5.
    light = np.array([np.sin(np.pi / 3), 0.0, -np.cos(np.pi / 3)])
    img = shade.render_image(r, uvs, tris, tex, normals, light, 0.25, bg)
    assert np.all(img[mask] == round(200 * (0.25 + 0.75 * 0.5)))
    # Light from behind: ambient only.
    img = shade.render_image(r, uvs, tris, tex, normals, np.array([0.0, 0.0, 1.0]), 0.25, bg)
    assert np.all(img[mask] == 50)


def test_bilinear_texture_lookup_follows_uvs():
    verts_px, tris, uvs, normals, r = _quad()
    # Texture 30 x 20 texels over the 30 x 20 pixel square: one texel per pixel, value = column * 8.
    tex = np.zeros((20, 30, 3), dtype=np.uint8)
    tex[:, :, 0] = (np.arange(30) * 8)[None, :]
    tex[:, :, 1] = (np.arange(20) * 12)[:, None]
    img = shade.render_image(r, uvs, tris, tex, normals, np.array([0.0, 0.0, -1.0]), 0.0, np.zeros((30, 40, 3), np.uint8))
    np.testing.assert_array_equal(img[5:25, 5:35, 0], tex[:, :, 0])
    np.testing.assert_array_equal(img[5:25, 5:35, 1], tex[:, :, 1])
    # Half a texel off: bilinear means of neighbours (wrapping at the border).
    shifted = uvs + [0.5 / 30, 0.0]
    img = shade.render_image(r, shifted, tris, tex, normals, np.array([0.0, 0.0, -1.0]), 0.0, np.zeros((30, 40, 3), np.uint8))
    expected = (tex[:, :, 0].astype(float) + np.roll(tex[:, :, 0], -1, axis=1)) / 2
    assert np.max(np.abs(img[5:25, 5:35, 0] - expected)) <= 0.5 + 1e-9


def test_sphere_shading_range_and_supersampling():
    verts, tris = icosphere(3, 0.2)
    s, width, height = 3, 80, 60
    K = intrinsics(500.0, width, height)
    cam_from_world = look_at(np.array([3.0, 0.0, 0.0]), np.zeros(3))
    verts_px = project(verts, K, cam_from_world)
    normals_cam = shade.vertex_normals(verts, tris) @ cam_from_world[:3, :3].T
    rng = np.random.default_rng(3)
    tex = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    uvs = rng.random((len(verts), 2))
    hi = raster.rasterize(raster.scale_pixels(verts_px, s), tris, width * s, height * s)
    bg = np.full((height * s, width * s, 3), 255, dtype=np.uint8)
    img_hi = shade.render_image(hi, uvs, tris, tex, normals_cam, np.array([0.0, 0.0, -1.0]), 0.3, bg)
    img = shade.downsample(img_hi, s)
    cov = shade.coverage(hi, s)
    assert img.shape == (height, width, 3) and img.dtype == np.uint8
    assert cov.shape == (height, width) and cov.dtype == np.float32
    assert 0.0 <= cov.min() and cov.max() <= 1.0
    # The soft mask: 1 inside, 0 outside, fractional only along the outline; its sum is the area.
    lo = raster.rasterize(verts_px, tris, width, height)
    frac = (cov > 0) & (cov < 1)
    assert np.count_nonzero(frac) > 20
    assert np.all(visibility.silhouette_mask(lo)[cov == 1])
    assert abs(cov.sum() - np.count_nonzero(lo.tri_id >= 0)) < 0.02 * cov.sum()
    assert np.all(img[cov == 0] == 255)
    assert img[cov == 1].max() <= tex.max()


def test_downsample_box_filter():
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    out = shade.downsample(img, 2)
    expected = img.reshape(2, 2, 3, 2, 3).astype(float).mean(axis=(1, 3))
    np.testing.assert_array_equal(out, np.floor(expected + 0.5).astype(np.uint8))
    np.testing.assert_array_equal(shade.downsample(img, 1), img)
    rng = np.random.default_rng(5)
    big = rng.integers(0, 256, (8, 12, 3), dtype=np.uint8)
    mean4 = big.reshape(2, 4, 3, 4, 3).astype(float).mean(axis=(1, 3))
    assert np.max(np.abs(shade.downsample(big, 4) - mean4)) <= 0.5 + 1e-9
    f = np.array([[0.0, 1.0], [1.0, 1.0]], dtype=np.float32)
    assert shade.downsample(f, 2)[0, 0] == pytest.approx(0.75)
    with pytest.raises(InputError):
        shade.downsample(img, 4)
    with pytest.raises(InputError):
        shade.downsample(img, 0)
    with pytest.raises(InputError):
        shade.downsample(img.astype(np.int32), 2)


def test_vertex_normals_of_a_sphere_are_radial_and_welded():
    verts, tris = icosphere(3, 0.5)
    n = shade.vertex_normals(verts, tris)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, verts / 0.5), 1.0, atol=1e-3)
    # Duplicate the vertices of a few triangles (a UV seam): welded normals are unchanged.
    dup = np.unique(tris[:40])
    remap = np.arange(len(verts))
    remap[dup] = len(verts) + np.arange(len(dup))
    split = tris.copy()
    split[:40] = remap[tris[:40]]
    verts2 = np.vstack([verts, verts[dup]])
    n2 = shade.vertex_normals(verts2, split)
    np.testing.assert_allclose(n2[: len(verts)], n, atol=1e-12)
    np.testing.assert_allclose(n2[len(verts):], n[dup], atol=1e-12)
    assert np.max(np.abs(shade.vertex_normals(verts2, split, weld=False)[dup] - n[dup])) > 1e-3
    lonely = shade.vertex_normals(np.vstack([verts, [[9.0, 9.0, 9.0]]]), tris)
    np.testing.assert_array_equal(lonely[-1], 0.0)


def test_bad_input_raises():
    verts_px, tris, uvs, normals, r = _quad()
    tex = np.zeros((4, 4, 3), dtype=np.uint8)
    bg = np.zeros((30, 40, 3), dtype=np.uint8)
    light = np.array([0.0, 0.0, -1.0])
    with pytest.raises(InputError):
        shade.render_image(r, uvs, tris, tex, normals, light, 0.2, bg[:-1])
    with pytest.raises(InputError):
        shade.render_image(r, uvs, tris, tex.astype(float), normals, light, 0.2, bg)
    with pytest.raises(InputError):
        shade.render_image(r, uvs, tris, tex, normals[:2], light, 0.2, bg)
    with pytest.raises(InputError):
        shade.render_image(r, uvs, tris, tex, normals, np.zeros(3), 0.2, bg)
    with pytest.raises(InputError):
        shade.render_image(r, uvs, tris, tex, normals, light, 1.5, bg)
    with pytest.raises(InputError):
        shade.vertex_normals(np.zeros((3, 2)), tris)
