from __future__ import annotations

import cv2
import numpy as np
import pytest

from skintrack.cues.flow import FlowTracks, KltConfig, KltTracker, seed_points, track_pair
from skintrack.errors import InputError
from tests.cues.synthetic import texture

#: Issue 5: median endpoint error of accepted tracks, pixels.
MEDIAN_EPE_MAX = 0.5


def noisy(image, rng, sigma=2.0):
    return np.clip(image + rng.normal(0.0, sigma, image.shape), 0, 255).astype(np.uint8)


def warped_pair(rng, matrix, size=(360, 300)):
    """A textured image and its warp by the 3x3 homography `matrix` (pixels -> pixels), both noisy."""
    w, h = size
    tex = texture(rng, w, h)
    warped = cv2.warpPerspective(tex, matrix, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return noisy(tex, rng), noisy(warped, rng)


@pytest.mark.parametrize(
    "matrix",
    [
        np.array([[1.0, 0.0, 3.4], [0.0, 1.0, -2.1], [0.0, 0.0, 1.0]]),
        np.array([[1.02, 0.03, 1.5], [-0.025, 0.99, 2.7], [0.0, 0.0, 1.0]]),
        np.array([[1.0, 0.01, 4.0], [0.0, 1.01, -1.0], [4e-5, -3e-5, 1.0]]),
    ],
)
def test_track_pair_endpoint_error(rng, matrix):
    a, b = warped_pair(rng, matrix)
    mask = np.zeros(a.shape, np.uint8)
    mask[40:-40, 40:-40] = 255
    start = seed_points(a, mask, np.zeros((0, 2), np.float32), 250)
    tracks = track_pair(a, b, start)
    assert 100 <= tracks.n_tracks <= 250
    assert tracks.ok.mean() > 0.8
    s, e = tracks.valid()
    h = np.c_[s, np.ones(len(s))] @ matrix.T
    truth = h[:, :2] / h[:, 2:]
    epe = np.hypot(*(e - truth).T)
    assert np.median(epe) <= MEDIAN_EPE_MAX
    assert tracks.start.dtype == np.float32 and tracks.end.shape == tracks.start.shape


def test_forward_backward_rejects_occluded_points(rng):
    a, b = warped_pair(rng, np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]]))
    b = b.copy()
    b[:, 150:] = noisy(texture(np.random.default_rng(7), b.shape[1] - 150, b.shape[0]), rng)
    pts = np.array([[60.0, 150.0], [250.0, 150.0]], np.float32)
    tracks = track_pair(a, b, pts)
    assert tracks.ok.tolist() == [True, False]


def test_tracker_reseeds_and_stays_in_mask(rng):
    tex = texture(rng, 400, 300)
    mask = np.zeros((300, 400), np.uint8)
    cv2.circle(mask, (200, 150), 90, 255, -1)
    tracker = KltTracker(KltConfig(max_tracks=150))
    assert tracker.step(noisy(tex, rng), mask) is None
    n0 = tracker.points.shape[0]
    assert 50 <= n0 <= 150
    shifted_tex = np.roll(tex, 2, axis=1)
    shifted_mask = np.roll(mask, 2, axis=1)
    tracks = tracker.step(noisy(shifted_tex, rng), shifted_mask)
    assert isinstance(tracks, FlowTracks) and tracks.n_tracks == n0
    s, e = tracks.valid()
    assert np.median(np.abs(e[:, 0] - s[:, 0] - 2.0)) < 0.2
    inside = shifted_mask[np.rint(tracker.points[:, 1]).astype(int), np.rint(tracker.points[:, 0]).astype(int)]
    dilated = cv2.dilate(shifted_mask, np.ones((7, 7), np.uint8))
    assert np.all(dilated[np.rint(tracker.points[:, 1]).astype(int), np.rint(tracker.points[:, 0]).astype(int)] > 0)
    assert inside.mean() > 0.9
    tracker.reset()
    assert tracker.step(noisy(tex, rng), mask) is None


def test_bad_input():
    with pytest.raises(InputError):
        track_pair(np.zeros((10, 10), np.uint8), np.zeros((10, 12), np.uint8), np.zeros((1, 2)))
    with pytest.raises(InputError):
        track_pair(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10, 3), np.uint8), np.zeros((1, 2)))
    with pytest.raises(InputError):
        KltConfig(window_px=4)
    empty = track_pair(np.zeros((10, 10), np.uint8), np.zeros((10, 10), np.uint8), np.zeros((0, 2)))
    assert empty.n_tracks == 0


def test_tracking_on_the_points_box_matches_whole_image_lk(rng):
    """Speed-up regression: LK on the points' box (grown by the coarsest window's reach) gives the tracks
    that LK on the whole frame gives."""
    matrix = np.array([[1.0, 0.0, 2.6], [0.0, 1.0, 1.3], [0.0, 0.0, 1.0]])
    a, b = warped_pair(rng, matrix, size=(640, 480))
    mask = np.zeros(a.shape, np.uint8)
    mask[200:300, 260:340] = 255
    start = seed_points(a, mask, np.zeros((0, 2), np.float32), 100)
    tracks = track_pair(a, b, start)
    cfg = KltConfig()
    win = (cfg.window_px, cfg.window_px)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    whole, status, _ = cv2.calcOpticalFlowPyrLK(
        a, b, start.reshape(-1, 1, 2), None, winSize=win, maxLevel=cfg.pyramid_levels, criteria=criteria
    )
    good = tracks.ok & (status.ravel() == 1)
    assert np.count_nonzero(good) >= 0.9 * len(start)
    assert np.max(np.abs(tracks.end[good] - whole.reshape(-1, 2)[good])) < 0.02
