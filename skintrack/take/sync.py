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
    E = _essential(cam_a, cam_b)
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


def silhouette_outline(mask: np.ndarray) -> np.ndarray | None:
    """(M, 2) float64 pixels of the largest outer outline of a silhouette, or None where it has none or
    touches the image's edge (there its extremes may lie outside the image).

    Args:
        mask: (H, W) uint8 or bool silhouette.
    """
    import cv2

    mask = np.asarray(mask)
    if mask[[0, -1], :].any() or mask[:, [0, -1]].any():
        return None
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    outline = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    return outline if len(outline) >= 3 else None


def epipolar_tangents(camera, other_center_world: np.ndarray, outline_px: np.ndarray | None) -> np.ndarray:
    """(2, 3) float64 the two points of a silhouette's outline whose epipolar lines towards another
    camera bound it (undistorted normalised coordinates (x, y, 1) in `camera`'s frame), NaN where they
    do not exist: no outline (`silhouette_outline`), or the other camera's epipole inside (or beside)
    the silhouette.

    These are the silhouette's frontier points: when the two images are of one instant, both cameras
    see them on their outlines, so the epipolar line of one camera's tangent point touches the other
    camera's silhouette there too (Sinha and Pollefeys, "Synchronization and calibration of a camera
    network for 3D event reconstruction from live video", CVPR 2005).

    Args:
        camera: the outline's camera; other_center_world: (3,) float64 the other camera's centre, world.
        outline_px: (M, 2) float64 outline pixels, or None.
    """
    out = np.full((2, 3), np.nan)
    if outline_px is None:
        return out
    x = _normalised(camera, outline_px)[:, :2]
    e = camera.to_cam(np.asarray(other_center_world, dtype=np.float64)[None])[0]
    if abs(e[2]) < 1e-9 * np.linalg.norm(e):
        return out  # the epipole at infinity: a pencil of parallel lines, rare enough to skip
    d = x - e[:2] / e[2]
    centre = d.mean(axis=0)
    angle = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(centre[1], centre[0])
    angle = (angle + np.pi) % (2 * np.pi) - np.pi
    lo, hi = int(np.argmin(angle)), int(np.argmax(angle))
    if angle[hi] - angle[lo] > 0.9 * np.pi:
        return out  # the epipole lies in (or next to) the silhouette: no tangent lines
    out[:, :2] = x[[lo, hi]]
    out[:, 2] = 1.0
    return out


def silhouette_tangents(cameras: Sequence, masks: Sequence[np.ndarray]) -> np.ndarray:
    """(C, C, 2, 3) float64 one frame's `epipolar_tangents`: [a, b] camera a's tangent points towards
    camera b (NaN on the diagonal and where there are none).

    Args:
        cameras: C cameras; masks: their C (H, W) uint8 silhouettes at one instant.
    """
    C = len(cameras)
    out = np.full((C, C, 2, 3), np.nan)
    centres = [c.center_world for c in cameras]
    for a in range(C):
        outline = silhouette_outline(masks[a])
        for b in range(C):
            if b != a:
                out[a, b] = epipolar_tangents(cameras[a], centres[b], outline)
    return out


def _essential(cam_a, cam_b) -> np.ndarray:
    """(3, 3) E with x_b^T E x_a = 0 for normalised points of one world point in cameras a and b."""
    R = cam_b.R @ cam_a.R.T
    t = cam_b.T - R @ cam_a.T
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ R


def tangent_pair_errors(cam_a, cam_b, tangents_a: np.ndarray, tangents_b: np.ndarray,
                        shifts: np.ndarray) -> np.ndarray:
    """(S,) median distance, pixels, between each camera's silhouette tangent points and the epipolar
    lines of the other's (`epipolar_tangents`), camera a's frame f against camera b's f + d, for each
    shift d of `shifts` (NaN where too few frames have tangents in both).

    Args:
        tangents_a: (F, 2, 3) float64 a's tangent points towards b per frame; tangents_b: (F, 2, 3)
            b's towards a.
    """
    E = _essential(cam_a, cam_b)
    focal = 0.25 * (sum(cam_a.focal) + sum(cam_b.focal))
    F = tangents_a.shape[0]
    errors = np.full(len(shifts), np.nan)

    def distances(points, lines):  # (F', 2, 3) points, (F', 2, 3) lines -> (F', 2, 2) |p_j . l_k| / |l_k|
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.abs(np.einsum("fji,fki->fjk", points, lines)) / np.hypot(lines[..., 0], lines[..., 1])[:, None, :]

    for s, d in enumerate(shifts):
        lo, hi = max(0, -d), min(F, F - d)
        if hi - lo < MIN_OVERLAP:
            continue
        ta, tb = tangents_a[lo:hi], tangents_b[lo + d:hi + d]
        in_b = distances(tb, ta @ E.T)  # b's tangent points against a's tangents' lines in b
        in_a = distances(ta, tb @ E)
        both = in_b + in_a.transpose(0, 2, 1)  # [j, k]: b's point j with a's point k
        # The two tangents pair up one way or the other (which side is which depends on the cameras).
        per_frame = 0.25 * np.minimum(both[:, 0, 0] + both[:, 1, 1], both[:, 0, 1] + both[:, 1, 0])
        per_frame = per_frame[np.isfinite(per_frame)]
        if per_frame.size >= MIN_OVERLAP:
            errors[s] = focal * float(np.median(per_frame))
    return errors


def estimate_offsets_from_tangents(cameras: Sequence, names: Sequence[str], current: Sequence[int],
                                   tangents: np.ndarray, max_offset: int) -> tuple[CameraSync, ...]:
    """Each camera's frame offset from its silhouettes over a window of frames: every pair scored by
    its epipolar tangents (`tangent_pair_errors`), then solved as for keypoints (`offsets_from_curves`).

    Args:
        tangents: (F, C, C, 2, 3) float64 each window frame's `silhouette_tangents`.
    """
    F, C = tangents.shape[:2]
    _check_window(C, F, max_offset)
    shifts = _shifts(max_offset)
    curves = {(a, b): tangent_pair_errors(cameras[a], cameras[b], tangents[:, a, b], tangents[:, b, a], shifts)
              for a in range(C) for b in range(a + 1, C)}
    return offsets_from_curves(names, current, curves, max_offset)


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
    _check_window(C, F, max_offset)
    shifts = _shifts(max_offset)
    curves = {(a, b): pair_errors(cameras[a], cameras[b], keypoints[a], keypoints[b], confidence[a],
                                  confidence[b], shifts)
              for a in range(C) for b in range(a + 1, C)}
    return offsets_from_curves(names, current, curves, max_offset)


def _check_window(n_cameras: int, n_frames: int, max_offset: int) -> None:
    if n_cameras < 2:
        raise InputError(f"synchronising needs at least 2 cameras, got {n_cameras}")
    if n_frames < MIN_OVERLAP + 4 * max_offset:
        raise InputError(f"a window of {n_frames} frames is too short for offsets up to {max_offset} "
                         f"(need {MIN_OVERLAP + 4 * max_offset})")


def _shifts(max_offset: int) -> np.ndarray:
    """(S,) int the pair shifts scored: differences of two changes in [-max_offset, max_offset]."""
    return np.arange(-2 * max_offset, 2 * max_offset + 1)


def offsets_from_curves(names: Sequence[str], current: Sequence[int], curves: dict,
                        max_offset: int) -> tuple[CameraSync, ...]:
    """Each camera's frame offset from its pairs' error curves (see the module docstring).

    Args:
        names: (C,) the cameras' names; current: (C,) the offsets the frames were read with.
        curves: {(a, b): (S,) float64} for camera pairs a < b, the pair's error (pixels, NaN where not
            scored) at each shift of `_shifts(max_offset)`: b's frame f + d against a's frame f.
    """
    C = len(names)
    shifts = _shifts(max_offset)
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
        raise InputError("no two cameras saw the subject together (keypoints or silhouette outlines clear of "
                         "the image's edge): cannot synchronise")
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


def take_tangents(take, start: int, stop: int, cue_config) -> np.ndarray:
    """(F, C, C, 2, 3) `silhouette_tangents` of take frames [start, stop), from the take's silhouettes as
    `cue_config` (a chroma key, plate or the take's masks; no flow) makes them."""
    import dataclasses

    from skintrack.cues.from_take import extractor_for_take, masks_are_silhouettes

    config = dataclasses.replace(cue_config, flow=False)
    out = []
    with extractor_for_take(take, config) as extractor:
        for frame in take.frames(start, stop, masks=masks_are_silhouettes(take, config)):
            cues = extractor.process(frame.index, frame.images, frame.masks)
            out.append(silhouette_tangents(take.cameras, [c.mask for c in cues.cameras]))
    return np.asarray(out)


#: `synchronise`'s cues: body keypoints (the person model), the silhouettes' epipolar tangents, or auto
#: (tangents where the take's silhouettes come from a chroma key, plate or masks, else keypoints).
SYNC_CUES = ("auto", "keypoints", "silhouettes")


def sync_cues_for_take(take, cues: str = "auto", cue_config=None) -> tuple[str, object]:
    """The cues `synchronise` uses and the resolved cue configuration: "silhouettes" where the take's
    silhouettes are keyed (exact outlines: on renders the pairs' tangents agree within 0.5 px at the
    right shift), "keypoints" with person silhouettes (a learned mask's outline is too loose for it:
    2-16 px on the shared real take)."""
    from skintrack.cues.extract import CueConfig
    from skintrack.cues.from_take import resolve_silhouettes

    if cues not in SYNC_CUES:
        raise InputError(f"sync cues must be one of {', '.join(SYNC_CUES)}, got {cues!r}")
    config = resolve_silhouettes(take, cue_config or CueConfig())
    if cues == "auto":
        cues = "keypoints" if config.silhouette.method == "person" else "silhouettes"
    return cues, config


def synchronise(take, max_offset: int = 8, window: int | None = None, start: int = 0,
                cues: str = "auto") -> tuple[CameraSync, ...]:
    """Every camera's frame offset (`CameraSync`), from a window of the take.

    Args:
        take: an opened take (its current offsets are the starting point).
        max_offset: largest offset change tried either way, frames.
        window: frames looked at (default: the whole take, at most 240).
        start: first take frame of the window.
        cues: "keypoints", "silhouettes" or "auto" (`sync_cues_for_take`).
    """
    if max_offset < 1:
        raise InputError(f"max_offset must be >= 1, got {max_offset}")
    n = min(take.n_frames - start, 240 if window is None else window)
    if n < MIN_OVERLAP + 4 * max_offset:
        raise InputError(f"{n} frames from frame {start} are too few to find offsets up to {max_offset} "
                         f"(need {MIN_OVERLAP + 4 * max_offset}; lower --max-offset)", take.path)
    cues, cue_config = sync_cues_for_take(take, cues)
    current = [f.frame_offset for f in take.layout.cameras]
    log.info("synchronising %d cameras from %s over frames %d-%d", len(take.cameras),
             "body keypoints" if cues == "keypoints" else "silhouette tangents", start, start + n - 1)
    if cues == "keypoints":
        from skintrack.cues.person import KEYPOINT_NAMES
        from skintrack.track.keypoint_start import KEYPOINT_BONES

        keypoints, visibility = take_keypoints(take, start, start + n)
        limbs = [KEYPOINT_NAMES.index(name) for name in KEYPOINT_BONES]
        results = estimate_offsets(take.cameras, take.camera_names, current, keypoints[:, :, limbs],
                                   visibility[:, :, limbs], max_offset)
    else:
        results = estimate_offsets_from_tangents(take.cameras, take.camera_names, current,
                                                 take_tangents(take, start, start + n, cue_config), max_offset)
    for r in results:
        log.info("camera %s: offset %d (shift %+d, %.2f frames), runner-up %+d at %.2f x the error%s", r.camera,
                 r.offset, r.shift, r.fractional, r.runner_up, r.ratio, "" if r.confident else " (not confident)")
    return results


def write_offsets(take, offsets: dict[str, int]):
    """Write `offsets` (camera name -> frame offset >= 0) into the take's take.json, atomically.

    An existing take.json keeps everything else it says; an EasyMocap or Pose2Sim folder gets a new
    one naming its calibration and every camera's files as they were found. Returns its path.
    """
    import os

    from skintrack.io_utils import write_json_atomic
    from skintrack.take.layout import FORMAT, MANIFEST, VERSION

    layout = take.layout
    if set(offsets) != set(take.camera_names) or any(int(v) < 0 for v in offsets.values()):
        raise InputError("offsets must give every camera of the take an integer >= 0", take.path)
    root = layout.root
    if layout.manifest is not None:
        from skintrack.documents import load_json

        data = load_json(layout.manifest, "take manifest")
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


#: The tracking run's watch warns about a camera whose fractional offset differs from the cameras'
#: median by at least this many frames: the shared real take's cam03 is 3 frames late (its README; 3.0
#: from the keypoints of its first 40 frames), its cam02 within about a frame, and the shared walk's
#: cameras (rendered in sync) gave up to 1.1 against the earliest.
SYNC_WARN_FRAMES = 1.5


class SyncWatch:
    """Watches the first frames a run tracks for cameras out of sync, and warns once; it never changes
    the offsets. Fed the frames' cues: with person silhouettes their body keypoints
    (`CameraCues.person`, computed anyway), else the silhouettes' epipolar tangents (a contour a camera
    a frame), so it costs a fraction of a second.

    Args:
        take_path: named in the warning's command; names: the tracked cameras; cameras: those cameras.
        window: frames collected before the check; max_offset: largest offset looked for.
        cues: "keypoints" or "silhouettes".
    """

    def __init__(self, take_path, names: Sequence[str], cameras: Sequence, window: int = 40, max_offset: int = 4,
                 cues: str = "keypoints"):
        from skintrack.cues.person import KEYPOINT_NAMES
        from skintrack.track.keypoint_start import KEYPOINT_BONES

        if window < MIN_OVERLAP + 4 * max_offset:
            raise InputError(f"a sync window of {window} frames is too short for offsets up to {max_offset}")
        if cues not in ("keypoints", "silhouettes"):
            raise InputError(f"sync watch cues must be keypoints or silhouettes, got {cues!r}")
        self.take_path, self.names, self.cameras = take_path, tuple(names), tuple(cameras)
        self.window, self.max_offset, self.cues = window, max_offset, cues
        self._limbs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_BONES]
        self._keypoints: list[np.ndarray] = []
        self._visibility: list[np.ndarray] = []
        self._tangents: list[np.ndarray] = []
        self.result: tuple[CameraSync, ...] | None = None

    def add(self, frame_cues) -> None:
        """One frame's `FrameCues` (consecutive frames); checks once the window is full."""
        if self.result is not None:
            return
        if self.cues == "silhouettes":
            self._tangents.append(silhouette_tangents(self.cameras, [c.mask for c in frame_cues.cameras]))
            collected = len(self._tangents)
        else:
            if any(c.person is None for c in frame_cues.cameras):
                return
            self._keypoints.append(np.stack([c.person.keypoints_px[self._limbs] for c in frame_cues.cameras]))
            self._visibility.append(np.stack([c.person.visibility[self._limbs] for c in frame_cues.cameras]))
            collected = len(self._keypoints)
        if collected == self.window:
            self.check()

    def check(self) -> None:
        current = [0] * len(self.names)
        try:
            if self.cues == "silhouettes":
                self.result = estimate_offsets_from_tangents(self.cameras, self.names, current,
                                                             np.stack(self._tangents), self.max_offset)
            else:
                self.result = estimate_offsets(self.cameras, self.names, current, np.stack(self._keypoints, axis=1),
                                               np.stack(self._visibility, axis=1), self.max_offset)
        except InputError as e:
            log.info("synchronisation not checked: %s", e.problem)
            self.result = ()
            return
        # Cameras in no pair that saw the subject move have no estimate (their curve is empty).
        scored = [r for r in self.result if np.isfinite(r.contrast)]
        if len(scored) < 2:
            log.info("synchronisation not checked: fewer than 2 cameras scored over the first %d frames", self.window)
            return
        # Against the cameras' median: the camera that is off is named, not the ones in step with each other.
        middle = float(np.median([x.fractional for x in scored]))
        off = [(r.camera, r.fractional - middle) for r in scored]
        if any(abs(f) >= SYNC_WARN_FRAMES for _, f in off):
            listing = ", ".join(f"{name} {f:+.1f}" for name, f in off if abs(f) >= SYNC_WARN_FRAMES)
            log.warning("cameras look out of sync over the first %d frames: %s frames against the others' median; "
                        "find the offsets with `skintrack take sync %s --write` (tracking goes on with the "
                        "take's own offsets)", self.window, listing, self.take_path)
        else:
            log.info("cameras look in sync over the first %d frames", self.window)
