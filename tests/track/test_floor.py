import numpy as np

from skintrack.track.floor import FloorOccluder, floor_depth
from skintrack.track.views import RenderMesh, render_views


def test_floor_depth_matches_the_ray_plane_intersection(cameras):
    cam = cameras[0]
    depth = floor_depth(cam, 0.0, np.array([0.0, 0.0, 1.0]), scale=1.0)
    rows, cols = np.nonzero(np.isfinite(depth))
    pick = np.linspace(0, len(rows) - 1, 50).astype(int)
    uv = np.column_stack([cols[pick], rows[pick]]).astype(float)
    points = cam.unproject(uv, depth[rows[pick], cols[pick]].astype(float))
    assert np.allclose(points[:, 2], 0.0, atol=1e-3)  # float32 depth at a few metres


def test_parts_below_the_floor_are_hidden(builtin_model, cameras, world_from_model):
    m = builtin_model
    mesh = RenderMesh.of_model(m)
    sunk = world_from_model.copy()
    sunk[2, 3] -= 0.3  # the subject stands 30 cm into the floor
    theta = np.zeros(m.n_dofs)
    free = render_views(m, theta, sunk, cameras, mesh=mesh)
    hidden = render_views(m, theta, sunk, cameras, mesh=mesh, floor=FloorOccluder(cameras, 0.0))
    verts = m.pose(theta).vertices @ sunk[:3, :3].T + sunk[:3, 3]
    below = verts[:, 2] < -0.02
    for f, h in zip(free, hidden):
        assert h.mask().sum() < f.mask().sum()
        assert not np.any(h.visible & below)
        assert np.any(f.visible & below)
