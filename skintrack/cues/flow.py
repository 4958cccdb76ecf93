"""KLT optical flow per camera between consecutive frames.

`track_pair` is the pure step: pyramidal Lucas-Kanade forward, then backward from the tracked points,
keeping the points that come back to within `fb_max_px` of where they started. `KltTracker` keeps one
camera's live points across frames and re-seeds `cv2.goodFeaturesToTrack` corners inside the dilated
silhouette, away from live points, whenever fewer than `max_tracks` are alive.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from skintrack.cues.cleanup import grown_box, mask_box
from skintrack.errors import InputError


@dataclass(frozen=True)
class KltConfig:
    """KLT parameters.

    Attributes:
        max_tracks: live tracks kept per camera (re-seeded up to this number).
        min_distance_px: smallest distance between two tracks (seeding).
        quality_level: `goodFeaturesToTrack` quality level relative to the best corner.
        block_size: `goodFeaturesToTrack` block size.
        window_px: Lucas-Kanade window side (odd).
        pyramid_levels: pyramid levels above the full-resolution image.
        fb_max_px: largest forward-backward error of an accepted track, pixels.
        mask_dilation_px: features are seeded inside the silhouette dilated by this many pixels.
    """

    max_tracks: int = 250
    min_distance_px: float = 7.0
    quality_level: float = 0.01
    block_size: int = 7
    #: Lower: the window follows the surface under it rather than the limb's outline and the background next
    #: to it, and is faster; too small loses blurred motion. Measurements: docs/history/settings.md.
    window_px: int = 11
    pyramid_levels: int = 3
    fb_max_px: float = 0.5
    mask_dilation_px: int = 2

    def __post_init__(self) -> None:
        if self.max_tracks < 1:
            raise InputError(f"klt max_tracks must be >= 1, got {self.max_tracks}")
        if self.window_px < 3 or self.window_px % 2 == 0:
            raise InputError(f"klt window_px must be an odd number >= 3, got {self.window_px}")
        if self.pyramid_levels < 0 or self.mask_dilation_px < 0:
            raise InputError("klt pyramid_levels and mask_dilation_px must be >= 0")
        if not (self.fb_max_px > 0.0 and 0.0 < self.quality_level < 1.0 and self.min_distance_px > 0.0):
            raise InputError("klt fb_max_px and min_distance_px must be > 0, quality_level in (0, 1)")


@dataclass(frozen=True, eq=False)
class FlowTracks:
    """Tracks between two consecutive frames of one camera.

    Attributes:
        start: (N, 2) float32 (u, v) positions in the earlier frame, pixels.
        end: (N, 2) float32 (u, v) positions in the later frame, pixels (meaningless where not ok).
        ok: (N,) bool, the track passed the status, forward-backward and in-image checks.
    """

    start: np.ndarray
    end: np.ndarray
    ok: np.ndarray

    @property
    def n_tracks(self) -> int:
        return int(self.start.shape[0])

    def valid(self) -> tuple[np.ndarray, np.ndarray]:
        """(start (n, 2), end (n, 2)) float32 of the accepted tracks only."""
        return self.start[self.ok], self.end[self.ok]


def _check_gray(image: np.ndarray, what: str) -> None:
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        raise InputError(f"{what} must be an (H, W) uint8 grey image, got {getattr(image, 'shape', None)}")


def track_pair(
    prev_gray: np.ndarray, gray: np.ndarray, prev_points: np.ndarray, config: KltConfig = KltConfig()
) -> FlowTracks:
    """Track points from one frame to the next with forward-backward checked pyramidal LK.

    Args:
        prev_gray: (H, W) uint8 earlier frame.
        gray: (H, W) uint8 later frame.
        prev_points: (N, 2) float (u, v) pixels in the earlier frame.
        config: window, pyramid and forward-backward threshold.
    """
    _check_gray(prev_gray, "previous image")
    _check_gray(gray, "image")
    if prev_gray.shape != gray.shape:
        raise InputError(f"consecutive images differ in shape: {prev_gray.shape} and {gray.shape}")
    p0 = np.ascontiguousarray(np.asarray(prev_points, dtype=np.float32).reshape(-1, 2))
    n = p0.shape[0]
    if n == 0:
        empty = np.zeros((0, 2), np.float32)
        return FlowTracks(start=empty, end=empty.copy(), ok=np.zeros(0, bool))
    win = (config.window_px, config.window_px)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    # LK builds image pyramids and derivatives of the whole image it is given: give it the points' box
    # grown by the reach of the coarsest level's window.
    h, w = gray.shape
    reach = (config.window_px // 2 + 1) * 2**config.pyramid_levels + 8
    finite = p0[np.all(np.isfinite(p0), axis=1)]
    lo = np.floor(finite.min(axis=0)).astype(int) - reach if finite.size else np.zeros(2, int)
    hi = np.ceil(finite.max(axis=0)).astype(int) + reach + 1 if finite.size else np.array([w, h])
    x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    x1, y1 = min(int(hi[0]), w), min(int(hi[1]), h)
    offset = np.array([x0, y0], np.float32)
    crop0 = np.ascontiguousarray(prev_gray[y0:y1, x0:x1])
    crop1 = np.ascontiguousarray(gray[y0:y1, x0:x1])
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(
        crop0, crop1, (p0 - offset).reshape(-1, 1, 2), None, winSize=win, maxLevel=config.pyramid_levels,
        criteria=criteria,
    )
    p1 = p1.reshape(-1, 2)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(
        crop1, crop0, p1.reshape(-1, 1, 2), None, winSize=win, maxLevel=config.pyramid_levels, criteria=criteria
    )
    p1 = p1 + offset
    back = back.reshape(-1, 2) + offset
    fb = np.hypot(*(back - p0).T)
    inside = (p1[:, 0] >= -0.5) & (p1[:, 0] <= w - 0.5) & (p1[:, 1] >= -0.5) & (p1[:, 1] <= h - 0.5)
    ok = (st1.ravel() == 1) & (st2.ravel() == 1) & np.isfinite(fb) & (fb <= config.fb_max_px) & inside
    return FlowTracks(start=p0, end=p1.astype(np.float32), ok=ok)


def seed_points(
    gray: np.ndarray, mask: np.ndarray, existing: np.ndarray, n_wanted: int, config: KltConfig = KltConfig()
) -> np.ndarray:
    """New corners inside the dilated silhouette, at least min_distance_px from existing points.

    Args:
        gray: (H, W) uint8 image.
        mask: (H, W) uint8 silhouette (nonzero inside).
        existing: (K, 2) float32 (u, v) live points to keep away from.
        n_wanted: most new points returned.

    Returns:
        (n, 2) float32 (u, v), n <= n_wanted.
    """
    if n_wanted <= 0:
        return np.zeros((0, 2), np.float32)
    # Seeding runs on the dilated silhouette's bounding box: the subject covers a few per cent of the view.
    box = mask_box(mask)
    if box[2] == 0:
        return np.zeros((0, 2), np.float32)
    r = config.mask_dilation_px
    cx0, cy0, cx1, cy1 = grown_box(box, r, mask.shape)
    region = np.where(mask[cy0:cy1, cx0:cx1] != 0, 255, 0).astype(np.uint8)
    if r > 0:
        region = cv2.dilate(region, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    x, y, bw, bh = cv2.boundingRect(region)
    roi_mask = region[y : y + bh, x : x + bw].copy()
    x, y = x + cx0, y + cy0
    radius = int(np.ceil(config.min_distance_px))
    for u, v in np.rint(existing).astype(np.int32):
        cv2.circle(roi_mask, (int(u) - x, int(v) - y), radius, 0, -1)
    corners = cv2.goodFeaturesToTrack(
        gray[y : y + bh, x : x + bw],
        maxCorners=int(n_wanted),
        qualityLevel=config.quality_level,
        minDistance=config.min_distance_px,
        mask=roi_mask,
        blockSize=config.block_size,
    )
    if corners is None:
        return np.zeros((0, 2), np.float32)
    pts = corners.reshape(-1, 2).astype(np.float32)
    pts += np.array([x, y], dtype=np.float32)
    return pts


class KltTracker:
    """One camera's KLT tracks across consecutive frames (stateful; feed frames in order).

    `step(gray, mask)` returns the tracks from the previous frame to this one (None on the first
    frame or after `reset`), drops the failed ones and those that leave the dilated silhouette, then
    tops the live set up to `max_tracks` with new corners.
    """

    def __init__(self, config: KltConfig = KltConfig()):
        self.config = config
        self._prev_gray: np.ndarray | None = None
        self._points = np.zeros((0, 2), np.float32)

    @property
    def points(self) -> np.ndarray:
        """(K, 2) float32 live points in the last frame fed."""
        return self._points.copy()

    def restore(self, points: np.ndarray) -> None:
        """Replace the live points in the last frame fed by `points` (K, 2) float32, pixels: a resumed
        run's tracks as the interrupted run had them (`points` after that frame's `step`)."""
        if self._prev_gray is None:
            raise InputError("KLT tracks can be restored only after a frame was fed")
        self._points = np.asarray(points, dtype=np.float32).reshape(-1, 2).copy()

    def reset(self) -> None:
        """Forget the previous frame and all tracks (e.g. after a jump in the frame index)."""
        self._prev_gray = None
        self._points = np.zeros((0, 2), np.float32)

    def step(self, gray: np.ndarray, mask: np.ndarray) -> FlowTracks | None:
        """Advance to a new frame.

        Args:
            gray: (H, W) uint8 grey frame.
            mask: (H, W) uint8 silhouette of the frame (nonzero inside).

        Returns:
            Tracks from the previous frame to this one, or None on the first frame.
        """
        _check_gray(gray, "image")
        if mask.shape != gray.shape:
            raise InputError(f"mask {mask.shape} and image {gray.shape} differ in shape")
        tracks = None
        live = np.zeros((0, 2), np.float32)
        if self._prev_gray is not None and self._prev_gray.shape == gray.shape:
            tracks = track_pair(self._prev_gray, gray, self._points, self.config)
            live = tracks.end[tracks.ok]
            if live.shape[0]:
                region = mask
                if self.config.mask_dilation_px > 0:
                    r = self.config.mask_dilation_px
                    region = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
                iu = np.clip(np.rint(live[:, 0]), 0, gray.shape[1] - 1).astype(np.intp)
                iv = np.clip(np.rint(live[:, 1]), 0, gray.shape[0] - 1).astype(np.intp)
                live = live[region[iv, iu] != 0]
        new = seed_points(gray, mask, live, self.config.max_tracks - live.shape[0], self.config)
        self._points = np.concatenate([live, new], axis=0).astype(np.float32)
        self._prev_gray = gray
        return tracks
