import dataclasses

import numpy as np
import pytest

from skintrack.evaluate.silhouette import iou
from skintrack.track.views import RenderMesh, project_vertices, render_views


def test_decimated_mesh_renders_the_same_silhouette(builtin_model, cameras, world_from_model, tmp_path,
                                                     monkeypatch):
    monkeypatch.setenv("SKINTRACK_CACHE_DIR", str(tmp_path))
    m = builtin_model
    full = RenderMesh.of_model(m)
    coarse = RenderMesh.of_model(m, 3000)
    assert full.is_whole and full.closed and not coarse.is_whole and coarse.closed
    assert len(coarse.vertex_ids) == 3000
    theta = np.zeros(m.n_dofs)
    for vf, vc in zip(render_views(m, theta, world_from_model, cameras, 0.5, full),
                      render_views(m, theta, world_from_model, cameras, 0.5, coarse)):
        assert iou(vf.mask(), vc.mask()) > 0.97
        # Contour ids are model vertex ids of the coarse mesh, visible, with finite projections.
        assert np.all(np.isin(vc.contour.ids, coarse.vertex_ids))
        assert np.all(vc.visible[vc.contour.ids]) and np.all(np.isfinite(vc.verts_px[vc.contour.ids]))
        unused = np.setdiff1d(np.arange(m.n_vertices), coarse.vertex_ids)
        assert not vc.visible[unused].any() and np.all(np.isnan(vc.verts_px[unused]))
        # The raster's triangle ids index the view's own (model-id) triangles.
        tid = vc.raster.tri_id[vc.raster.tri_id >= 0]
        assert tid.max() < len(vc.triangles) and np.all(np.isin(vc.triangles[tid], coarse.vertex_ids))


def test_meshes_are_built_once_per_rig(builtin_model, tmp_path, monkeypatch):
    monkeypatch.setenv("SKINTRACK_CACHE_DIR", str(tmp_path))
    m = builtin_model
    full, coarse = RenderMesh.of_model(m), RenderMesh.of_model(m, 3000)
    assert RenderMesh.of_model(m) is full and RenderMesh.of_model(m, m.n_vertices) is full
    assert RenderMesh.of_model(m, 3000) is coarse and RenderMesh.of_model(m, 2500) is not coarse
    reshaped = m.reshaped(np.full((m.n_bones, 3), 1.1))
    assert RenderMesh.of_model(reshaped, 3000) is coarse


def test_an_open_mesh_is_rendered_undecimated(builtin_model, tmp_path, monkeypatch):
    monkeypatch.setenv("SKINTRACK_CACHE_DIR", str(tmp_path))
    rig = builtin_model.rig
    holed = dataclasses.replace(builtin_model, rig=dataclasses.replace(rig, triangles=rig.triangles[5:]))
    mesh = RenderMesh.of_model(holed, 3000)
    assert not mesh.closed and len(mesh.triangles) == len(rig.triangles) - 5


def test_track_config_rejects_a_tiny_render_mesh():
    import pytest

    from skintrack.errors import InputError
    from skintrack.track.tracker import TrackConfig

    with pytest.raises(InputError, match="render_vertices"):
        TrackConfig(render_vertices=5)
    assert TrackConfig(render_vertices=None).render_vertices is None


def test_views_without_contour_have_the_same_raster_and_visibility(builtin_model, cameras, world_from_model):
    theta = np.zeros(builtin_model.n_dofs)
    full = render_views(builtin_model, theta, world_from_model, cameras, scale=0.5)
    bare = render_views(builtin_model, theta, world_from_model, cameras, scale=0.5, with_contour=False)
    for a, b in zip(full, bare):
        assert len(a.contour.ids) > 0 and len(b.contour.ids) == 0 and b.contour.normals_px.shape == (0, 2)
        assert np.array_equal(a.raster.tri_id, b.raster.tri_id) and np.array_equal(a.visible, b.visible)
        assert np.array_equal(a.verts_px, b.verts_px, equal_nan=True)


@pytest.mark.parametrize("shift", [0.0, 1.6])
def test_windowed_views_equal_whole_image_rasters(builtin_model, cameras, world_from_model, shift):
    """A view rasters only the model's box (plus a margin): its silhouette, visible vertices, contour
    and PDE counts are those of the whole image, also with the model partly out of the image."""
    from skintrack.evaluate.silhouette import pde
    from skintrack.render.raster import rasterize, scale_pixels
    from skintrack.render.visibility import contour_vertices, visible_vertices

    m = builtin_model
    W = world_from_model.copy()
    W[0, 3] += shift  # 1.6 m sideways: the body leaves some of the images
    theta = np.zeros(m.n_dofs)
    theta[m.dof_names.index("upperarm01.L.abd")] = 0.8
    mesh = RenderMesh.of_model(m)
    verts = m.pose(theta).vertices @ W[:3, :3].T + W[:3, 3]
    clipped = 0
    for cam, view in zip(cameras, render_views(m, theta, W, cameras, scale=0.5, mesh=mesh)):
        scaled = scale_pixels(project_vertices(verts, cam), 0.5)
        w, h = view.image_size
        whole = rasterize(scaled, mesh.local_triangles, w, h, cull_backfaces=True, with_bary=False)
        assert view.raster.width < w or view.raster.height < h
        assert np.array_equal(view.mask(), whole.tri_id >= 0)
        visible = visible_vertices(scaled, whole)
        assert np.array_equal(view.visible, visible)
        contour = contour_vertices(scaled, mesh.local_triangles, whole, visible, adjacency=mesh.adjacency)
        assert np.array_equal(view.contour.ids, contour.ids)
        assert np.allclose(view.contour.normals_px, contour.normals_px, rtol=0, atol=1e-12)
        observed = np.roll(whole.tri_id >= 0, 3, axis=1)
        xor, area = view.disagreement(observed)
        assert np.isclose(100.0 * xor / area, pde(observed, whole.tri_id >= 0))
        clipped += int(view.origin[0] == 0 or view.origin[0] + view.raster.width == w)
    if shift:
        assert clipped > 0
