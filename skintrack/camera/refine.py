"""Refine the cameras' principal points from body keypoints seen in every view.

A calibration can be consistent in itself and still disagree with the videos by a few pixels: a video
cropped or shifted by its encoder, a camera nudged after the calibration, a principal point the
calibration pinned poorly. The shared real take (Pose2Sim's demo) has it: body keypoints triangulated
from three of its cameras reproject 17-18 px (at 1080 x 1920) from where the fourth camera sees them in
cam01 and cam03, consistently over the whole take, and the tracked model's silhouette sits 6 px (at the
working 720 x 1280) beside the person's in those views. Each camera's image offset is the one unknown
such a shift adds, and keypoints of a few frames pin it:

1. Triangulate every keypoint from the cameras as they are (`triangulate_robust`: the views that agree).
2. Each camera's offset moves by the median, over its keypoints, of observation minus projection.
3. The part of the offsets that a translation of the whole scene would give (the gauge: the points'
   positions absorb it) is removed, so the offsets are the smallest that make the views agree.
4. Repeat from 1 with the shifted cameras.

An offset moves a camera's principal point: c' = c + offset (`Camera.shifted`), pixels of its images.
The refinement is kept where it lowers the keypoints' median reprojection error by at least
`RefineConfig.min_gain` and moves some camera by at least `RefineConfig.min_offset_px`; otherwise the
calibration stays as it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.geometry.triangulate import triangulate_robust


@dataclass(frozen=True)
class RefineConfig:
    """Thresholds of `refine_principal_points`."""

    #: Detections below this confidence are not used.
    min_confidence: float = 0.8
    #: Views reprojecting farther from a triangulated point are dropped from it (pixels).
    max_error_px: float = 20.0
    #: Rounds of triangulation and offset updates.
    rounds: int = 8
    #: The refinement is kept where the median reprojection error drops by at least this fraction...
    min_gain: float = 0.15
    #: ... and some camera moves by at least this many pixels.
    min_offset_px: float = 2.0
    #: Fewest keypoints a camera needs for an offset of its own (else it keeps 0).
    min_points: int = 20
    #: Where silhouettes judge offsets the keypoints proposed (`track.run.refine_calibration`,
    #: `evaluate.report.refine_held_out`), they are kept where the PDE with them is at most this times the
    #: PDE without.
    pde_gain: float = 0.95


@dataclass(frozen=True, eq=False)
class PrincipalPointRefinement:
    """The offsets found and what they do.

    Attributes:
        offsets_px: (C, 2) float64 each camera's image offset (du, dv), pixels: its principal point moves
            by it. Zeros where `applied` is False.
        found_px: (C, 2) float64 the offsets found, applied or not.
        median_before_px, median_after_px: the keypoints' median reprojection error over all views,
            with the cameras as given and with the offsets found (pixels).
        camera_before_px, camera_after_px: (C,) float64 the same per camera.
        points: (C,) int keypoints each camera contributed.
        applied: whether the offsets are kept (`RefineConfig.min_gain`, `min_offset_px`).
    """

    offsets_px: np.ndarray
    found_px: np.ndarray
    median_before_px: float
    median_after_px: float
    camera_before_px: np.ndarray
    camera_after_px: np.ndarray
    points: np.ndarray
    applied: bool


def shifted_cameras(cameras: Sequence, offsets_px: np.ndarray) -> tuple:
    """The cameras with their principal points moved by offsets_px (C, 2) float64 pixels."""
    return tuple(c.shifted(float(o[0]), float(o[1])) for c, o in zip(cameras, np.asarray(offsets_px, dtype=np.float64)))


def _residuals(cameras, uv: np.ndarray, weights: np.ndarray, config: RefineConfig):
    """Triangulate and return the points (N, 3), and per camera the (M_k, 2) residuals observation minus
    projection of the views used."""
    tri = triangulate_robust(cameras, uv, weights, max_error_px=config.max_error_px)
    finite = np.all(np.isfinite(tri.points_world), axis=1)
    out = []
    for k, cam in enumerate(cameras):
        rows = tri.used[:, k] & finite & (weights[:, k] > 0)
        out.append(uv[rows, k] - cam.project(tri.points_world[rows]) if np.any(rows) else np.zeros((0, 2)))
    return tri.points_world[finite], out


def _without_translation(cameras, offsets: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """offsets (C, 2) less the image motion a translation t of the scene gives at `centre` (3,): the
    least-squares t of sum_k |offset_k - J_k t|^2, J_k the (2, 3) projection Jacobian at `centre`."""
    J = np.concatenate([np.asarray(c.project_with_jacobian(centre[None])[1])[0] for c in cameras])  # (2C, 3)
    t, *_ = np.linalg.lstsq(J, offsets.reshape(-1), rcond=None)
    return offsets - (J @ t).reshape(-1, 2)


def refine_principal_points(cameras: Sequence, keypoints_px: np.ndarray, confidence: np.ndarray,
                            config: RefineConfig = RefineConfig()) -> PrincipalPointRefinement:
    """Per-camera image offsets that make the views' keypoints agree (module docstring).

    Args:
        cameras: C cameras.
        keypoints_px: (F, C, K, 2) float64 detections of K keypoints in F frames, image pixels; NaN where
            none.
        confidence: (F, C, K) float64 in [0, 1].
    """
    keypoints_px = np.asarray(keypoints_px, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    n_cam = len(cameras)
    if keypoints_px.ndim != 4 or keypoints_px.shape[1] != n_cam or keypoints_px.shape[3] != 2 \
            or confidence.shape != keypoints_px.shape[:3]:
        raise InputError(f"refining {n_cam} cameras needs keypoints (F, {n_cam}, K, 2) and confidence (F, {n_cam}, K), "
                         f"got {keypoints_px.shape} and {confidence.shape}")
    uv = keypoints_px.transpose(0, 2, 1, 3).reshape(-1, n_cam, 2)
    w = confidence.transpose(0, 2, 1).reshape(-1, n_cam)
    w = np.where((w >= config.min_confidence) & np.all(np.isfinite(uv), axis=-1), w, 0.0)
    uv = np.where(np.isfinite(uv), uv, 0.0)

    def medians(res):
        per = np.array([np.median(np.linalg.norm(r, axis=1)) if len(r) else np.nan for r in res])
        every = np.concatenate([np.linalg.norm(r, axis=1) for r in res]) if any(len(r) for r in res) else np.zeros(0)
        return (float(np.median(every)) if len(every) else float("nan")), per

    points, res = _residuals(cameras, uv, w, config)
    before, camera_before = medians(res)
    counts = np.array([len(r) for r in res])
    offsets = np.zeros((n_cam, 2))
    if len(points) == 0:
        return PrincipalPointRefinement(offsets, offsets.copy(), before, before, camera_before, camera_before,
                                        counts, False)
    centre = np.median(points, axis=0)
    own = counts >= config.min_points
    for _ in range(config.rounds):
        step = np.array([np.median(r, axis=0) if ok else np.zeros(2) for r, ok in zip(res, own)])
        offsets = _without_translation(cameras, offsets + step, centre)
        offsets[~own] = 0.0
        points, res = _residuals(shifted_cameras(cameras, offsets), uv, w, config)
    after, camera_after = medians(res)
    applied = bool(np.isfinite(before) and after <= (1.0 - config.min_gain) * before
                   and np.max(np.linalg.norm(offsets, axis=1)) >= config.min_offset_px)
    return PrincipalPointRefinement(offsets if applied else np.zeros_like(offsets), offsets, before, after,
                                    camera_before, camera_after, np.array([len(r) for r in res]), applied)


def offset_against(fixed: Sequence, fixed_keypoints_px: np.ndarray, fixed_confidence: np.ndarray, camera,
                   keypoints_px: np.ndarray, confidence: np.ndarray,
                   config: RefineConfig = RefineConfig()) -> tuple[np.ndarray, float, float, int]:
    """One camera's image offset against cameras held as they are: the median, over the keypoints, of its
    observation minus the projection of the point triangulated from the fixed cameras alone (no gauge to
    remove: they fix it). For a camera left out of a tracking run (a held-out check).

    Args:
        fixed: C cameras; fixed_keypoints_px: (F, C, K, 2) float64; fixed_confidence: (F, C, K) float64.
        camera: the one refined; keypoints_px: (F, K, 2) float64 its detections; confidence: (F, K) float64.

    Returns:
        offset: (2,) float64 pixels (zeros where fewer than `config.min_points` keypoints were usable);
        median_before_px, median_after_px: its keypoints' median distance from the projections without and
        with the offset; points: the keypoints used.
    """
    kp = np.asarray(fixed_keypoints_px, dtype=np.float64)
    n_cam = len(fixed)
    uv = kp.transpose(0, 2, 1, 3).reshape(-1, n_cam, 2)
    w = np.asarray(fixed_confidence, dtype=np.float64).transpose(0, 2, 1).reshape(-1, n_cam)
    w = np.where((w >= config.min_confidence) & np.all(np.isfinite(uv), axis=-1), w, 0.0)
    tri = triangulate_robust(fixed, np.where(np.isfinite(uv), uv, 0.0), w, max_error_px=config.max_error_px)
    own = np.asarray(keypoints_px, dtype=np.float64).reshape(-1, 2)
    sure = np.asarray(confidence, dtype=np.float64).reshape(-1) >= config.min_confidence
    rows = sure & np.all(np.isfinite(own), axis=1) & np.all(np.isfinite(tri.points_world), axis=1)
    if rows.sum() == 0:
        return np.zeros(2), float("nan"), float("nan"), 0
    projected = camera.project(tri.points_world[rows])
    ok = np.all(np.isfinite(projected), axis=1)
    residual = own[rows][ok] - projected[ok]
    before = float(np.median(np.linalg.norm(residual, axis=1))) if len(residual) else float("nan")
    if len(residual) < config.min_points:
        return np.zeros(2), before, before, int(len(residual))
    offset = np.median(residual, axis=0)
    after = float(np.median(np.linalg.norm(residual - offset, axis=1)))
    return offset, before, after, int(len(residual))


#: The file a tracking run writes its camera offsets to, in its output folder.
OFFSETS_FILE = "camera_offsets.json"


def write_offsets(path, camera_names: Sequence[str], scales: Sequence[float], refinement: PrincipalPointRefinement,
                  frames: Sequence[int], silhouette_check: dict | None = None) -> None:
    """Write OUT/camera_offsets.json (atomically): per camera its offset in pixels of its files.

    Args:
        camera_names: (C,) the refined cameras; scales: (C,) their working size over their files' size (the
            refinement's pixels are the working size's); frames: the take frames the keypoints came from;
        silhouette_check: how the first frame's silhouettes judged it (`track.run.refine_calibration`), or None.
    """
    from skintrack.io_utils import write_json_atomic

    def files_px(a):
        return {n: [round(float(a[k, 0]) / s, 3), round(float(a[k, 1]) / s, 3)]
                for k, (n, s) in enumerate(zip(camera_names, scales))}

    write_json_atomic(path, {
        "applied": refinement.applied,
        "offsets_px": files_px(refinement.offsets_px),
        "found_px": files_px(refinement.found_px),
        "frames": [int(f) for f in frames],
        "median_reprojection_px": {"before": round(refinement.median_before_px / float(np.mean(scales)), 3),
                                   "after": round(refinement.median_after_px / float(np.mean(scales)), 3)},
        "keypoints": {n: int(c) for n, c in zip(camera_names, refinement.points)},
        "silhouette_check": silhouette_check,
        "pixels": "of each camera's video or images (before any working size); the principal point moves by it",
    })


@dataclass(frozen=True)
class RunOffsets:
    """What a run's camera_offsets.json says.

    Attributes:
        offsets_px: the applied offsets, camera name -> (du, dv) pixels of its files ({} where not applied).
        frames: the take frames the keypoints came from, evenly spaced.
    """

    offsets_px: dict[str, tuple[float, float]]
    frames: tuple[int, ...]

    @property
    def step(self) -> int:
        return self.frames[1] - self.frames[0] if len(self.frames) > 1 else 1


def read_offsets(path) -> RunOffsets:
    """A run's camera_offsets.json (`write_offsets`).

    Raises:
        InputError: the file is not such a document.
    """
    import json
    from pathlib import Path

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        offsets = ({str(n): (float(v[0]), float(v[1])) for n, v in data["offsets_px"].items()}
                   if data.get("applied", False) else {})
        frames = tuple(int(f) for f in data.get("frames", ()))
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
        raise InputError(f"not a camera offsets file ({type(e).__name__}: {e})", p) from None
    found = RunOffsets(offsets, frames)
    if frames and (found.step < 1 or frames != tuple(range(frames[0], frames[-1] + 1, found.step))):
        raise InputError(f"camera offsets file lists frames {list(frames)}, not evenly spaced", p)
    return found
