"""Camera synchronisation from the images: each camera's integer frame offset, found from body
keypoints (`skintrack.cues.person`) and the calibration.

Every pair of cameras is scored on its own: for each candidate shift d, the keypoints of one camera
at frame f and of the other at frame f + d should lie on each other's epipolar lines (the calibration
gives them); the median Sampson distance (pixels) over the window's frames and the 12 limb keypoints
is the pair's error curve. A moving subject makes it grow quickly away from the true shift (at 60 fps
a walking man's wrist moves 5-10 px a frame), a still one leaves it flat. The offsets are the integer
vector that minimises the sum of every pair's error at the shift it implies, searched from the
weighted least-squares solution of the pairs' best shifts. A pair does not depend on the other
cameras being in sync: scoring a camera against points triangulated from the others got stuck a frame
off when two cameras of four were off (`tests/take/test_sync.py`).

Cross-correlating the keypoints' or silhouettes' motion between cameras needs no calibration, but
each view sees the motion foreshortened differently, and the calibration is what the tracker trusts.

Offsets follow take.json's `frame_offset`: take frame i of camera c is its file frame i + offset[c].
They are relative to the camera that started last, so every offset is >= 0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError

log = logging.getLogger(__name__)

#: Fewest frames (and keypoints) of the window that must overlap at a shift.
MIN_OVERLAP = 10
#: An error curve says something when its median over the shifts is this many times its minimum: a still
#: subject's curves (1 px noise) give 1.05-1.13, the shared real take's camera pairs 1.54-2.82. Flatter
#: pairs are left out of the solution, and a camera whose own curve is flatter is reported not confident.
CONTRAST_MIN = 1.25
#: The integer search moves a camera only where that lowers the summed error by this fraction (noise on a
#: still subject's flat curves is not followed).
MIN_GAIN = 0.02


@dataclass(frozen=True, eq=False)
class CameraSync:
    """One camera's estimate.

    Attributes:
        camera: its name.
        offset: the frame offset to give it (take.json's `frame_offset`, >= 0 for all cameras).
        shift: the change from the offset the take had, relative to the first camera.
        fractional: the least-squares shift from the camera pairs' refined best shifts (frames).
        runner_up: the best shift more than one frame from `shift`, and `ratio` its error over the best's.
        contrast: the median of `error_px` over its minimum (`CONTRAST_MIN`).
        shifts: (S,) int the shifts scored for this camera, the others held.
        error_px: (S,) float64 its pairs' median epipolar distance at each of `shifts`, summed over all
            pairs and divided by the camera's C - 1 pairs, pixels.
    """

    camera: str
    offset: int
    shift: int
    fractional: float
    runner_up: int
    ratio: float
    contrast: float
    shifts: np.ndarray
    error_px: np.ndarray

    @property
    def confident(self) -> bool:
        return bool(self.contrast >= CONTRAST_MIN)


def _normalised(camera, uv: np.ndarray) -> np.ndarray:
    """(..., 2) pixels -> (..., 3) undistorted ray directions (x, y, 1) in the camera frame (NaN kept)."""
    flat = uv.reshape(-1, 2)
    out = np.full((flat.shape[0], 3), np.nan)
    ok = np.all(np.isfinite(flat), axis=1)
    if np.any(ok):
        out[ok] = camera.to_cam(camera.unproject(flat[ok], np.ones(int(ok.sum()))))
    return out.reshape(uv.shape[:-1] + (3,))


def pair_errors(cam_a, cam_b, kp_a: np.ndarray, kp_b: np.ndarray, vis_a: np.ndarray, vis_b: np.ndarray,
                shifts: np.ndarray) -> np.ndarray:
    """(S,) median epipolar (Sampson) distance, pixels, of camera a's keypoints at frame f against
    camera b's at frame f + d, for each shift d of `shifts` (NaN where too little overlaps).

    Args:
        kp_a, kp_b: (F, K, 2) float64 keypoints, pixels; vis_a, vis_b: (F, K) float64 visibility.
    """
    R = cam_b.R @ cam_a.R.T
    t = cam_b.T - R @ cam_a.T
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ R
    pa, pb = _normalised(cam_a, kp_a), _normalised(cam_b, kp_b)
    focal = 0.25 * (sum(cam_a.focal) + sum(cam_b.focal))
    F = kp_a.shape[0]
    errors = np.full(len(shifts), np.nan)
    for s, d in enumerate(shifts):
        lo, hi = max(0, -d), min(F, F - d)
        if hi - lo < MIN_OVERLAP:
            continue
        xa, xb = pa[lo:hi], pb[lo + d:hi + d]
        seen = (vis_a[lo:hi] >= 0.5) & (vis_b[lo + d:hi + d] >= 0.5)
        line_b = xa @ E.T  # (F', K, 3): each keypoint's epipolar line in b
        line_a = xb @ E  # and in a
        num = np.einsum("fki,fki->fk", xb, line_b) ** 2
        den = line_b[..., 0] ** 2 + line_b[..., 1] ** 2 + line_a[..., 0] ** 2 + line_a[..., 1] ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            dist = focal * np.sqrt(num / den)
        dist = dist[seen & np.isfinite(dist)]
        if dist.size >= MIN_OVERLAP:
            errors[s] = float(np.median(dist))
    return errors


def _refine(shifts: np.ndarray, errors: np.ndarray, best: int) -> float:
    """The minimum of the parabola through the errors at best - 1, best, best + 1 (frames)."""
    if 0 < best < len(shifts) - 1 and np.all(np.isfinite(errors[best - 1:best + 2])):
        a, b, c = errors[best - 1:best + 2]
        curvature = a - 2 * b + c
        if curvature > 0:
            return float(shifts[best] + 0.5 * (a - c) / curvature)
    return float(shifts[best])


def _total_error(curves: dict, shifts: np.ndarray, offsets: np.ndarray) -> float:
    """Sum over pairs (a, b) of the pair's error at the shift its offsets imply (inf if not scored)."""
    total = 0.0
    for (a, b), errors in curves.items():
        k = int(offsets[b] - offsets[a] - shifts[0])
        if not 0 <= k < len(shifts) or not np.isfinite(errors[k]):
            return float("inf")
        total += errors[k]
    return total


def estimate_offsets(cameras: Sequence, names: Sequence[str], current: Sequence[int], keypoints: np.ndarray,
                     confidence: np.ndarray, max_offset: int) -> tuple[CameraSync, ...]:
    """Each camera's frame offset from its keypoints over a window of frames (see the module docstring).

    Args:
        cameras: C cameras; names: (C,) their names; current: (C,) the offsets the frames were read with.
        keypoints: (C, F, K, 2) float64 body keypoints per camera and window frame, pixels.
        confidence: (C, F, K) float64 their visibility in [0, 1].
        max_offset: largest change tried for each camera, either way (frames).
    """
    C, F = keypoints.shape[:2]
    if C < 2:
        raise InputError(f"synchronising needs at least 2 cameras, got {C}")
    if F < MIN_OVERLAP + 4 * max_offset:
        raise InputError(f"a window of {F} frames is too short for offsets up to {max_offset} "
                         f"(need {MIN_OVERLAP + 4 * max_offset})")
    shifts = np.arange(-2 * max_offset, 2 * max_offset + 1)  # differences of two changes in [-max, max]
    curves = {(a, b): pair_errors(cameras[a], cameras[b], keypoints[a], keypoints[b], confidence[a],
                                  confidence[b], shifts)
              for a in range(C) for b in range(a + 1, C)}
    # Least squares on the pairs' best shifts, weighted by how clearly each wins; camera 0 held at 0.
    rows, rhs, weights = [], [], []
    for (a, b), errors in curves.items():
        if not np.any(np.isfinite(errors)):
            continue
        best = int(np.nanargmin(errors))
        contrast = float(np.nanmedian(errors)) / max(float(errors[best]), 1e-9)
        if contrast < CONTRAST_MIN:
            continue  # a flat curve (a still subject): this pair says nothing about its shift
        row = np.zeros(C)
        row[b], row[a] = 1.0, -1.0
        rows.append(row)
        rhs.append(_refine(shifts, errors, best))
        weights.append(contrast - 1.0)
    if not any(np.isfinite(e).any() for e in curves.values()):
        raise InputError("no two cameras saw the subject's keypoints together: cannot synchronise")
    w = np.sqrt(np.append(weights, 100.0))
    A = np.vstack([np.array(rows).reshape(-1, C), np.eye(C)[:1]]) * w[:, None]
    fractional = np.linalg.lstsq(A, np.append(rhs, 0.0) * w, rcond=None)[0]
    # Cameras in no informative pair stay where they were (the solution's minimum norm there is noise).
    informed = np.zeros(C, bool)
    for row in rows:
        informed |= row != 0
    fractional[~informed] = 0.0
    # Integer descent from the rounded solution: each camera but the first moved by one while it helps.
    shift = np.clip(np.round(fractional), -max_offset, max_offset).astype(np.int64)
    best_total = _total_error(curves, shifts, shift)
    improved = True
    while improved:
        improved = False
        for c in range(1, C):
            if not informed[c]:
                continue
            for step in (-1, 1):
                trial = shift.copy()
                trial[c] += step
                if abs(trial[c]) > max_offset:
                    continue
                total = _total_error(curves, shifts, trial)
                if total < best_total * (1.0 - MIN_GAIN):
                    shift, best_total, improved = trial, total, True
    offsets = np.asarray(current, dtype=np.int64) + shift
    offsets -= offsets.min()
    span = np.arange(-max_offset, max_offset + 1)
    results = []
    for c in range(C):
        own = np.array([_total_error(curves, shifts, np.where(np.arange(C) == c, shift[c] + d, shift))
                        for d in span]) / max(C - 1, 1)
        centre = max_offset
        far = np.abs(span) > 1
        rest = np.where(far & np.isfinite(own), own, np.inf)
        second = int(np.argmin(rest))
        ratio = float(rest[second] / max(own[centre], 1e-9)) if np.isfinite(rest[second]) else float("inf")
        finite = own[np.isfinite(own)]
        contrast = float(np.median(finite) / max(finite.min(), 1e-9)) if finite.size else float("nan")
        results.append(CameraSync(names[c], int(offsets[c]), int(shift[c]), float(fractional[c]),
                                  int(shift[c] + span[second]), ratio, contrast, shift[c] + span, own))
    return tuple(results)


def take_keypoints(take, start: int, stop: int, person_config=None) -> tuple[np.ndarray, np.ndarray]:
    """Body keypoints (C, F, 33, 2) and visibility (C, F, 33) of take frames [start, stop), each camera
    followed by its own person tracker."""
    from skintrack.cues.person import PersonConfig, PersonSegmenter

    people = [PersonSegmenter(person_config or PersonConfig()) for _ in take.cameras]
    kp, vis = [], []
    for frame in take.frames(start, stop, masks=False):
        views = [p(image) for p, image in zip(people, frame.images)]
        kp.append([v.keypoints_px for v in views])
        vis.append([v.visibility for v in views])
    return np.asarray(kp).transpose(1, 0, 2, 3), np.asarray(vis).transpose(1, 0, 2)


def synchronise(take, max_offset: int = 8, window: int | None = None, start: int = 0) -> tuple[CameraSync, ...]:
    """Every camera's frame offset (`CameraSync`), from the keypoints of a window of the take.

    Args:
        take: an opened take (its current offsets are the starting point).
        max_offset: largest offset change tried either way, frames.
        window: frames looked at (default: the whole take, at most 240).
        start: first take frame of the window.
    """
    from skintrack.track.keypoint_start import KEYPOINT_BONES
    from skintrack.cues.person import KEYPOINT_NAMES

    if max_offset < 1:
        raise InputError(f"max_offset must be >= 1, got {max_offset}")
    n = min(take.n_frames - start, 240 if window is None else window)
    if n < MIN_OVERLAP + 4 * max_offset:
        raise InputError(f"{n} frames from frame {start} are too few to find offsets up to {max_offset} "
                         f"(need {MIN_OVERLAP + 4 * max_offset}; lower --max-offset)", take.path)
    keypoints, visibility = take_keypoints(take, start, start + n)
    limbs = [KEYPOINT_NAMES.index(name) for name in KEYPOINT_BONES]
    current = [f.frame_offset for f in take.layout.cameras]
    results = estimate_offsets(take.cameras, take.camera_names, current, keypoints[:, :, limbs],
                               visibility[:, :, limbs], max_offset)
    for r in results:
        log.info("camera %s: offset %d (shift %+d, %.2f frames), runner-up %+d at %.2f x the error%s", r.camera,
                 r.offset, r.shift, r.fractional, r.runner_up, r.ratio, "" if r.confident else " (not confident)")
    return results


def write_offsets(take, offsets: dict[str, int]):
    """Write `offsets` (camera name -> frame offset >= 0) into the take's take.json, atomically.

    An existing take.json keeps everything else it says; an EasyMocap or Pose2Sim folder gets a new
    one naming its calibration and every camera's files as they were found. Returns its path.
    """
    import json
    import os

    from skintrack.io_utils import write_json_atomic
    from skintrack.take.layout import FORMAT, MANIFEST, VERSION

    layout = take.layout
    if set(offsets) != set(take.camera_names) or any(int(v) < 0 for v in offsets.values()):
        raise InputError("offsets must give every camera of the take an integer >= 0", take.path)
    root = layout.root
    if layout.manifest is not None:
        data = json.loads(layout.manifest.read_text(encoding="utf-8"))
    else:
        data = {"format": FORMAT, "version": VERSION}
        if layout.calibration != root:
            data["calibration"] = os.path.relpath(layout.calibration, root)
    cameras = data.get("cameras")
    if not isinstance(cameras, dict):
        cameras = {}
        for f in layout.cameras:
            entry = {"video": os.path.relpath(f.video, root)} if f.video is not None else {
                "images": os.path.relpath(f.images, root)}
            if f.masks is not None:
                entry["masks"] = os.path.relpath(f.masks, root)
            cameras[f.name] = entry
    for name, value in offsets.items():
        cameras[name]["frame_offset"] = int(value)
    data["cameras"] = cameras
    path = root / MANIFEST
    write_json_atomic(path, data)
    return path


#: The tracking run's watch warns about a camera whose fractional offset from the earliest is at least
#: this: the shared real take's cam03 gives 3.0 over its first 40 frames, its cam02 1.2 (its README:
#: within about a frame), the shared walk's cameras (rendered in sync) up to 1.1.
SYNC_WARN_FRAMES = 1.5


class SyncWatch:
    """Watches the first frames a run tracks for cameras out of sync, and warns once; it never changes
    the offsets. Fed the frames' person keypoints (`CameraCues.person`), which the tracker's person
    silhouettes compute anyway, so it costs one `estimate_offsets` (a fraction of a second).

    Args:
        take_path: named in the warning's command; names: the tracked cameras; cameras: those cameras.
        window: frames collected before the check; max_offset: largest offset looked for.
    """

    def __init__(self, take_path, names: Sequence[str], cameras: Sequence, window: int = 40, max_offset: int = 4):
        from skintrack.cues.person import KEYPOINT_NAMES
        from skintrack.track.keypoint_start import KEYPOINT_BONES

        if window < MIN_OVERLAP + 4 * max_offset:
            raise InputError(f"a sync window of {window} frames is too short for offsets up to {max_offset}")
        self.take_path, self.names, self.cameras = take_path, tuple(names), tuple(cameras)
        self.window, self.max_offset = window, max_offset
        self._limbs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_BONES]
        self._keypoints: list[np.ndarray] = []
        self._visibility: list[np.ndarray] = []
        self.result: tuple[CameraSync, ...] | None = None

    def add(self, frame_cues) -> None:
        """One frame's `FrameCues` (consecutive frames); checks once the window is full."""
        if self.result is not None or any(c.person is None for c in frame_cues.cameras):
            return
        self._keypoints.append(np.stack([c.person.keypoints_px[self._limbs] for c in frame_cues.cameras]))
        self._visibility.append(np.stack([c.person.visibility[self._limbs] for c in frame_cues.cameras]))
        if len(self._keypoints) == self.window:
            self.check()

    def check(self) -> None:
        kp = np.stack(self._keypoints, axis=1)
        vis = np.stack(self._visibility, axis=1)
        try:
            self.result = estimate_offsets(self.cameras, self.names, [0] * len(self.names), kp, vis,
                                           self.max_offset)
        except InputError as e:
            log.info("synchronisation not checked: %s", e.problem)
            self.result = ()
            return
        earliest = min(x.fractional for x in self.result)
        off = [(r.camera, r.offset, r.fractional - earliest) for r in self.result]
        if any(abs(f) >= SYNC_WARN_FRAMES for _, _, f in off):
            listing = ", ".join(f"{name} {o:+d} ({f:+.1f})" for name, o, f in off if abs(f) >= SYNC_WARN_FRAMES)
            log.warning("cameras look out of sync over the first %d frames: %s frames against the others; "
                        "find the offsets with `skintrack take sync %s --write` (tracking goes on with the "
                        "take's own offsets)", self.window, listing, self.take_path)
        else:
            log.info("cameras look in sync over the first %d frames", self.window)
