"""Visible vertices, silhouette mask and contour vertices of a sphere seen from known cameras."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.render import raster, visibility
from tests.render.meshes import icosphere, intrinsics, look_at, project

RADIUS, F, WIDTH, HEIGHT = 0.2, 1200.0, 320, 240
#: Vertices projecting within this distance of the limb may go either way (pixels).
LIMB_BAND_PX = 2.0
#: Contour vertices lie within this distance of the analytic limb (pixels).
CONTOUR_DIST_PX = 1.0
#: Smallest cosine between a contour normal and the analytic outward normal of the limb.
CONTOUR_NORMAL_COS = 0.95

VIEWS = [((3.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((2.0, 1.0, 0.5), (0.5, 0.2, 0.1)), ((0.5, -2.5, 1.0), (0.1, 0.0, -0.02))]


def _scene(eye, target, level=4):
    verts, tris = icosphere(level, RADIUS)
    K = intrinsics(F, WIDTH, HEIGHT)
    cam_from_world = look_at(np.array(eye), np.array(target))
    verts_px = project(verts, K, cam_from_world)
    return verts, tris, K, cam_from_world, verts_px, raster.rasterize(verts_px, tris, WIDTH, HEIGHT)


def _limb(K, cam_from_world, n=4096):
    """(n, 2) points of the analytic limb (the sphere's outline) in the image."""
    c = cam_from_world[:3, 3]
    d = np.linalg.norm(c)
    axis = c / d
    e1 = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    # Tangent points: a circle of radius r sqrt(d^2 - r^2) / d around c - r^2 / d * axis.
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rho = RADIUS * np.sqrt(d**2 - RADIUS**2) / d
    pts = c - RADIUS**2 / d * axis + rho * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    uv = pts @ K.T
    return uv[:, :2] / uv[:, 2:]


def _dist_to_limb(uv, limb):
    return np.min(np.linalg.norm(uv[:, None, :] - limb[None, :, :], axis=2), axis=1)


@pytest.mark.parametrize("eye, target", VIEWS)
def test_visible_vertices_are_the_front_cap(eye, target):
    verts, tris, K, cam_from_world, verts_px, r = _scene(eye, target)
    vis = visibility.visible_vertices(verts_px, r)
    assert vis.shape == (len(verts),) and vis.dtype == bool
    eye = np.array(eye)
    facing = np.einsum("ij,ij->i", verts, eye - verts) > 0
    clear = _dist_to_limb(verts_px[:, :2], _limb(K, cam_from_world)) > LIMB_BAND_PX
    assert np.all(vis[facing & clear])
    assert not np.any(vis[~facing & clear])
    assert np.count_nonzero(facing & clear) > 0.3 * len(verts)
    assert np.count_nonzero(~facing & clear) > 0.3 * len(verts)


def test_visible_vertices_tolerance_and_image_bounds():
    verts, tris, K, cam_from_world, verts_px, r = _scene(*VIEWS[0])
    front = np.argmin(verts_px[:, 2])
    moved = verts_px.copy()
    moved[front, 2] += 0.05
    assert visibility.visible_vertices(verts_px, r)[front]
    assert not visibility.visible_vertices(moved, r)[front]
    assert visibility.visible_vertices(moved, r, abs_tol=0.06)[front]
    outside = verts_px.copy()
    outside[:, 0] += WIDTH
    assert not np.any(visibility.visible_vertices(outside, r))


def test_silhouette_mask():
    _, _, _, _, _, r = _scene(*VIEWS[0])
    mask = visibility.silhouette_mask(r)
    assert mask.shape == (HEIGHT, WIDTH) and mask.dtype == bool
    np.testing.assert_array_equal(mask, np.isfinite(r.depth))


@pytest.mark.parametrize("eye, target", VIEWS)
def test_contour_vertices_lie_on_the_limb_with_outward_normals(eye, target):
    verts, tris, K, cam_from_world, verts_px, r = _scene(eye, target)
    vis = visibility.visible_vertices(verts_px, r)
    adjacency = visibility.edge_adjacency(tris, verts)
    contour = visibility.contour_vertices(verts_px, tris, r, vis, adjacency=adjacency)
    limb = _limb(K, cam_from_world)
    uv = verts_px[contour.ids, :2]
    assert np.all(_dist_to_limb(uv, limb) < CONTOUR_DIST_PX)
    # Around the whole outline: at least one contour vertex per 8 px of limb.
    perimeter = np.sum(np.linalg.norm(np.diff(np.vstack([limb, limb[:1]]), axis=0), axis=1))
    assert len(contour.ids) > perimeter / 8
    # Outward: the limb's normal at the nearest limb point, from the ellipse's centre of mass direction.
    nearest = np.argmin(np.linalg.norm(uv[:, None] - limb[None], axis=2), axis=1)
    tangent = limb[(nearest + 1) % len(limb)] - limb[nearest - 1]
    normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal *= np.sign(np.einsum("ij,ij->i", normal, uv - limb.mean(axis=0)))[:, None]
    np.testing.assert_allclose(np.linalg.norm(contour.normals_px, axis=1), 1.0)
    assert np.min(np.einsum("ij,ij->i", normal, contour.normals_px)) > CONTOUR_NORMAL_COS
    # Building the adjacency on the fly (welding coincident projections) gives the same answer.
    again = visibility.contour_vertices(verts_px, tris, r, vis)
    np.testing.assert_array_equal(again.ids, contour.ids)


def test_contour_vertices_ignore_occluding_contours_inside_the_silhouette():
    # A small sphere in front of a big one: its limb is inside the big one's silhouette.
    small, st = icosphere(3, 0.05)
    big, bt = icosphere(4, 0.25)
    verts = np.vstack([small + [1.5, 0.0, 0.0], big])
    tris = np.vstack([st, bt + len(small)])
    K = intrinsics(F, WIDTH, HEIGHT)
    verts_px = project(verts, K, look_at(np.array([3.0, 0.0, 0.0]), np.zeros(3)))
    r = raster.rasterize(verts_px, tris, WIDTH, HEIGHT)
    vis = visibility.visible_vertices(verts_px, r)
    contour = visibility.contour_vertices(verts_px, tris, r, vis)
    assert len(contour.ids) > 50
    assert np.all(contour.ids >= len(small))


def test_contour_vertices_where_the_outline_leaves_the_image():
    verts, tris, K, _, _, _ = _scene(*VIEWS[0])
    cam_from_world = look_at(np.array([3.0, 0.0, 0.0]), np.array([0.0, 0.3, 0.0]))
    verts_px = project(verts, K, cam_from_world)
    r = raster.rasterize(verts_px, tris, WIDTH, HEIGHT)
    contour = visibility.contour_vertices(verts_px, tris, r, visibility.visible_vertices(verts_px, r))
    assert np.count_nonzero(r.tri_id[:, 0] >= 0) > 50
    assert len(contour.ids) > 20
    uv = verts_px[contour.ids, :2]
    assert np.all(uv[:, 0] >= -0.5)
    assert np.all(_dist_to_limb(uv, _limb(K, cam_from_world)) < CONTOUR_DIST_PX)


def test_contour_vertices_weld_uv_seams():
    # Split the sphere along a seam (duplicate vertices with x > 0 for faces with y > 0):
    # without welding the seam would look like a mesh boundary; with it, the answer is unchanged.
    verts, tris, K, cam_from_world, verts_px, r = _scene(*VIEWS[0])
    split = tris.copy()
    dup = np.unique(tris[verts[tris].mean(axis=1)[:, 1] > 0])
    remap = np.arange(len(verts))
    remap[dup] = len(verts) + np.arange(len(dup))
    upper = verts[tris].mean(axis=1)[:, 1] > 0
    split[upper] = remap[tris[upper]]
    verts2 = np.vstack([verts, verts[dup]])
    px2 = np.vstack([verts_px, verts_px[dup]])
    r2 = raster.rasterize(px2, split, WIDTH, HEIGHT)
    np.testing.assert_array_equal(r2.depth, r.depth)
    vis = visibility.visible_vertices(px2, r2)
    welded = visibility.contour_vertices(px2, split, r2, vis, adjacency=visibility.edge_adjacency(split, verts2))
    plain = visibility.contour_vertices(verts_px, tris, r, vis[: len(verts)])
    np.testing.assert_array_equal(np.sort(welded.ids), np.sort(plain.ids))
    unwelded = visibility.contour_vertices(px2, split, r2, vis, adjacency=visibility.edge_adjacency(split))
    assert len(unwelded.ids) > len(plain.ids)


def test_bad_input_raises():
    verts, tris, _, _, verts_px, r = _scene(*VIEWS[0])
    with pytest.raises(InputError):
        visibility.visible_vertices(verts_px[:, :2], r)
    with pytest.raises(InputError):
        visibility.contour_vertices(verts_px, tris, r, np.ones(3, dtype=bool))
    with pytest.raises(InputError):
        visibility.contour_vertices(
            verts_px, tris, r, np.ones(len(verts), bool), adjacency=visibility.edge_adjacency(tris[:-1])
        )
