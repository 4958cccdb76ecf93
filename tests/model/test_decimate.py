import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.model import decimate as dec


def _uv_sphere(n_lat: int = 24, n_lon: int = 48, radius: float = 0.1):
    """Closed UV sphere (poles as single vertices), outward-facing counter-clockwise triangles."""
    verts = [[0.0, 0.0, radius]]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            verts.append([radius * np.sin(th) * np.cos(ph), radius * np.sin(th) * np.sin(ph), radius * np.cos(th)])
    verts.append([0.0, 0.0, -radius])
    verts = np.array(verts)
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)  # noqa: E731
    tris = []
    for j in range(n_lon):
        tris.append([0, ring(1, j), ring(1, j + 1)])
        tris.append([len(verts) - 1, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)])
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            tris += [[a, c, b], [b, c, d]]
    return verts, np.array(tris)


def _signed_volume(verts, tris):
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def _edge_counts(tris):
    sides = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    return np.unique(sides, axis=0, return_counts=True)[1]


def test_sphere_decimates_to_target_and_stays_closed():
    verts, tris = _uv_sphere()
    out = dec.decimate(verts, tris, 200)
    used = np.unique(out)
    assert len(used) == 200
    assert np.all(np.isin(used, np.unique(tris)))  # a subset of the original vertices
    assert np.all(_edge_counts(out) == 2)  # closed and manifold
    assert len(out) == 2 * 200 - 4  # Euler: a closed genus-0 mesh
    v0, v1 = _signed_volume(verts, tris), _signed_volume(verts, out)
    assert v0 > 0 and 0.95 * v0 < v1 <= v0 * 1.0001  # same orientation, inscribed polyhedron
    # Every original vertex stays close to the coarse surface (its distance to the sphere of the
    # coarse vertices' radius is zero; the inscribed facets sit at most a few mm inside).
    centroids = verts[out].mean(axis=1)
    assert np.min(np.linalg.norm(centroids, axis=1)) > 0.09


def test_attributes_keep_their_boundary():
    """Collapses avoid crossing an attribute edge: triangles that straddle it stay near it."""
    verts, tris = _uv_sphere()
    attr = (verts[:, 2:3] > 1e-9).astype(np.float64)  # two halves with different "skin weights"

    def straddle_reach(out):
        a = attr[out, 0]
        mixed = a.min(axis=1) != a.max(axis=1)
        return np.abs(verts[out[mixed]][:, :, 2]).max()

    with_attr = straddle_reach(dec.decimate(verts, tris, 150, attributes=attr))
    without = straddle_reach(dec.decimate(verts, tris, 150))
    assert with_attr < 0.8 * without


def test_open_mesh_and_noop():
    verts, tris = _uv_sphere(8, 12)
    with pytest.raises(InputError, match="closed manifold"):
        dec.decimate(verts, tris[1:], 20)
    np.testing.assert_array_equal(dec.decimate(verts, tris, 10_000), tris)


def test_weld_triangles_joins_seam_copies():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0.0]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(dec.weld_triangles(tris, verts), [[0, 1, 2], [0, 2, 1]])


def test_cache_returns_the_same_mesh(tmp_path, monkeypatch):
    monkeypatch.setenv("SKINTRACK_CACHE_DIR", str(tmp_path))
    verts, tris = _uv_sphere(10, 20)
    first = dec.decimate_cached(verts, tris, 60)
    assert len(list(tmp_path.glob("decimated-*.npy"))) == 1
    np.testing.assert_array_equal(dec.decimate_cached(verts, tris, 60), first)
    np.testing.assert_array_equal(first, dec.decimate(verts, tris, 60))
