from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from skintrack.cues.border import BorderMap
from skintrack.errors import InputError

#: Largest error (pixels) of the nearest-border distance against brute force within 20 px of the border
#: (the label map is a 5x5 chamfer approximation refined over the 3x3 neighbourhood; the worst cases,
#: ~0.3 px, are beside convex corners).
NEAR_DISTANCE_ATOL = 0.5
#: Largest error, relative to the true distance, farther away.
FAR_DISTANCE_RTOL = 0.1


def disc(width=200, height=150, centre=(100, 75), radius=40):
    m = np.zeros((height, width), np.uint8)
    cv2.circle(m, centre, radius, 255, -1)
    return m


def test_disc_border_points_and_outward_normals():
    b = BorderMap.from_mask(disc())
    r = np.hypot(b.points[:, 0] - 100, b.points[:, 1] - 75)
    assert b.n_points > 200
    assert np.all(np.abs(r - 40) <= 1.0)
    radial = (b.points - [100, 75]) / r[:, None]
    assert np.allclose(np.linalg.norm(b.normals, axis=1), 1.0)
    assert np.min(np.einsum("ij,ij->i", radial, b.normals)) > 0.95
    assert b.points.dtype == np.float64 and b.normals.shape == b.points.shape


def test_nearest_matches_brute_force(rng):
    mask = disc()
    cv2.rectangle(mask, (150, 20), (190, 60), 255, -1)
    b = BorderMap.from_mask(mask, lookup_margin_px=1000)
    q = rng.uniform([-30, -30], [230, 180], size=(5000, 2))
    index, distance = b.nearest(q)
    truth, _ = cKDTree(b.points).query(q)
    assert np.allclose(distance, np.hypot(*(q - b.points[index]).T))
    in_image = (q[:, 0] >= -0.5) & (q[:, 0] <= 199.5) & (q[:, 1] >= -0.5) & (q[:, 1] <= 149.5)
    near = (truth < 20) & in_image
    assert np.max(distance[near] - truth[near]) <= NEAR_DISTANCE_ATOL
    rel = (distance - truth) / np.maximum(truth, 1.0)
    assert np.max(rel[in_image]) <= FAR_DISTANCE_RTOL
    # Outside the image the lookup starts from the closest image pixel c: |q - chosen| <= truth + 2 |q - c|.
    c = np.clip(q, [0, 0], [199, 149])
    off = np.hypot(*(q - c).T)
    assert np.all(distance[~in_image] <= truth[~in_image] + 2 * off[~in_image] + 1.0)
    assert np.all(distance >= truth - 1e-9)


def test_outside_image_and_non_finite_queries():
    b = BorderMap.from_mask(disc())
    index, distance = b.nearest(np.array([[-500.0, 75.0], [np.nan, 3.0], [100.0, 75.0 - 40.0]]))
    assert index[0] >= 0 and b.points[index[0], 0] < 100 and distance[0] > 400
    assert index[1] == -1 and np.isinf(distance[1])
    assert distance[2] <= 1.0


def test_image_edge_is_not_a_border():
    m = np.zeros((60, 80), np.uint8)
    m[:, :40] = 255
    b = BorderMap.from_mask(m)
    assert np.all(b.points[:, 0] == 39)
    assert np.allclose(b.normals, [1.0, 0.0], atol=1e-6)


def test_empty_mask_and_bad_input():
    b = BorderMap.from_mask(np.zeros((30, 40), bool))
    index, distance = b.nearest(np.array([[3.0, 4.0]]))
    assert b.n_points == 0 and index[0] == -1 and np.isinf(distance[0])
    with pytest.raises(InputError):
        BorderMap.from_mask(np.zeros((3, 3, 3)))
    with pytest.raises(InputError):
        b.nearest(np.zeros((3, 3)))


def test_match_rejects_opposite_normals():
    b = BorderMap.from_mask(disc())
    q = np.array([[100.0, 75.0 - 42.0], [100.0, 75.0 - 42.0], [100.0, 75.0 - 60.0]])
    n = np.array([[0.0, -1.0], [0.0, 1.0], [0.0, -1.0]])
    _, _, ok = b.match(q, n, max_distance_px=10.0, min_cos=0.7)
    assert ok.tolist() == [True, False, False]


def test_sobel_at_points_equals_cv2_sobel(rng):
    """Speed-up regression: normals take the Sobel derivatives at the border pixels only."""
    from skintrack.cues.border import _sobel_at

    image = rng.random((23, 31)).astype(np.float32)
    vs, us = np.nonzero(np.ones_like(image, bool))
    gu, gv = _sobel_at(image, vs, us)
    ref_u = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)[vs, us]
    ref_v = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)[vs, us]
    assert np.allclose(gu, ref_u, atol=1e-5) and np.allclose(gv, ref_v, atol=1e-5)


def test_the_outline_of_a_cut_is_neither_points_nor_found():
    whole = disc()
    removed = np.zeros(whole.shape, bool)
    removed[:, 100:] = whole[:, 100:] != 0  # the right half was cut away: the line u = 99 is the cut's
    mask = np.where(removed, 0, whole).astype(whole.dtype)
    plain = BorderMap.from_mask(mask)
    half = BorderMap.from_mask(mask, removed=removed)
    on_cut = plain.points[:, 0] == 99
    assert on_cut.sum() > 20 and half.n_points == plain.n_points - on_cut.sum()
    # The rest of the outline, the arc, is kept as it was.
    assert {tuple(p) for p in half.points} == {tuple(p) for p in plain.points[~on_cut]}
    # A query beside the cut finds a pixel of the arc, not one of the cut.
    index, distance = half.nearest(np.array([[141.0, 75.0]]))
    assert half.points[index[0], 0] < 99 and distance[0] > 30.0
    # Nothing removed, nothing left out.
    same = BorderMap.from_mask(mask, removed=np.zeros(mask.shape, bool))
    assert np.array_equal(same.points, plain.points) and np.array_equal(same.index_map, plain.index_map)
    with pytest.raises(InputError, match="removed"):
        BorderMap.from_mask(mask, removed=np.zeros((3, 3), bool))
