"""Person silhouettes and 2D body keypoints of one camera, from the BlazePose models (`blazepose`).

`PersonSegmenter` follows one person through a camera's frames as MediaPipe Pose does: the detector
finds the person on the first frame (and after a loss); after that the landmark model runs on a ROI
placed by the previous frame's landmarks. Each frame gives the person's mask (the model's segmentation
thresholded at `PersonConfig.threshold`, then cleaned) and the 33 body keypoints with their
visibility. The ROI follows the subject, so people elsewhere in the view are left out of the mask.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from skintrack.cues import blazepose
from skintrack.cues.cleanup import CleanupConfig, clean_mask
from skintrack.errors import InputError

log = logging.getLogger(__name__)

#: The keypoints' names, in `PersonView.keypoints_px` order.
KEYPOINT_NAMES: tuple[str, ...] = blazepose.LANDMARK_NAMES


@dataclass(frozen=True)
class PersonConfig:
    """Person segmentation settings.

    Attributes:
        threshold: segmentation probability from which a pixel is the person.
        min_pose_score: the landmark model's pose presence below which the person is lost (then
            detected again in the next frame).
        min_detection_score: the detector's score from which a detection is a person.
        cleanup: clean-up of the thresholded mask (blobs, holes).
    """

    threshold: float = 0.5
    min_pose_score: float = blazepose.POSE_PRESENCE_MIN
    min_detection_score: float = blazepose.DET_MIN_SCORE
    cleanup: CleanupConfig = field(default_factory=lambda: CleanupConfig(max_components=1))

    def __post_init__(self) -> None:
        for name in ("threshold", "min_pose_score", "min_detection_score"):
            if not 0.0 < float(getattr(self, name)) < 1.0:
                raise InputError(f"person {name} must be in (0, 1), got {getattr(self, name)}")


@dataclass(frozen=True, eq=False)
class PersonView:
    """The person in one image.

    Attributes:
        mask: (H, W) uint8 {0, 255} silhouette (all 0 when no person was found).
        keypoints_px: (33, 2) float64 body keypoints, image pixels (NaN when no person was found).
        visibility: (33,) float64 in [0, 1], how likely each keypoint is seen (0 when not found).
        score: the pose presence (0 when no person was found).
    """

    mask: np.ndarray
    keypoints_px: np.ndarray
    visibility: np.ndarray
    score: float

    @property
    def found(self) -> bool:
        return self.score > 0.0


#: A ROI has wandered from its guide when their centres are farther apart than this share of the
#: guide's side, or their sides differ by more than this factor.
WANDER_SHIFT = 0.25
WANDER_SCALE = 1.6


def wandered(roi: blazepose.Roi, guide: blazepose.Roi) -> bool:
    """Whether `roi` no longer frames what `guide` does (`WANDER_SHIFT`, `WANDER_SCALE`)."""
    shift = float(np.hypot(roi.cu - guide.cu, roi.cv - guide.cv))
    ratio = max(roi.size, 1e-9) / max(guide.size, 1e-9)
    return shift > WANDER_SHIFT * guide.size or not 1.0 / WANDER_SCALE <= ratio <= WANDER_SCALE


#: The person found is the subject where its limb keypoints (seen ones) lie within this share of the
#: guide's square, on median, of the tracked model's projected joints. `benchmarks/bench_distractor.py`
#: (the shared walk, a real man composited walking across cameras 01 and 02, in front of the subject
#: where they cross), MPJPE clean / with the distractor: no check 10.6 / 109.7 mm (59 lost frames);
#: 0.2: 10.6 / 67.3 (32 lost); 0.15: 13.4 / 26.5; 0.12: 13.8 / 12.1, none lost, with 7 of the clean
#: take's 520 views given up (the model's joints are not the detector's in some poses).
AGREE_SHARE = 0.12


@dataclass(frozen=True, eq=False)
class PersonGuide:
    """Where a camera should find the subject: the tracked model's projection at the last pose.

    Attributes:
        roi: the landmark model's square around it (`roi_from_joints`).
        keypoints_px: (33, 2) float64 the model's projected joints at the keypoints they stand for
            (`keypoint_start.KEYPOINT_BONES`), NaN elsewhere.
    """

    roi: blazepose.Roi
    keypoints_px: np.ndarray

    def agrees(self, landmarks: np.ndarray) -> bool:
        """Whether landmarks ((33, >=4): u, v, z, visibility) found in the image are the guide's person."""
        known = np.all(np.isfinite(self.keypoints_px), axis=1) & (landmarks[:, 3] >= 0.5)
        if np.count_nonzero(known) < 4:
            return True  # too little to tell
        distance = np.linalg.norm(landmarks[known, :2] - self.keypoints_px[known], axis=1)
        return bool(np.median(distance) <= AGREE_SHARE * self.roi.size)


def roi_from_joints(joints_px: np.ndarray, hips: tuple[int, int], head: int) -> blazepose.Roi | None:
    """The landmark model's square for a body whose joints project to `joints_px`, placed as MediaPipe
    places it from its alignment points: centred on the hips' midpoint, turned so that the head is up,
    its side 2.5 times the farthest joint's distance from the hips (plus a tenth for the head's top and
    the hands beyond their joints).

    Args:
        joints_px: (B, 2) float64 projected joints (bone heads), pixels; NaN where not in front.
        hips: indices of the two hip joints; head: index of the head joint.
    """
    if not np.all(np.isfinite(joints_px[list(hips) + [head]])):
        return None
    centre = joints_px[list(hips)].mean(axis=0)
    seen = joints_px[np.all(np.isfinite(joints_px), axis=1)]
    radius = 1.1 * float(np.max(np.linalg.norm(seen - centre, axis=1)))
    up = joints_px[head] - centre
    if radius < 2.0 or not np.linalg.norm(up) > 1e-6:
        return None
    top = centre + radius * up / np.linalg.norm(up)
    return blazepose.roi_from_keypoints(np.vstack([np.zeros((33, 2)), centre, top, np.zeros((4, 2))]))


class PersonSegmenter:
    """One camera's person tracker. Not thread-safe: one per camera, called with its frames in order.

    Args:
        config: thresholds.
        models: loaded BlazePose models (`blazepose.load`), or None to load the shipped ones on first use.
    """

    def __init__(self, config: PersonConfig = PersonConfig(), models: blazepose.Models | None = None):
        self.config = config
        self._models = models
        self._tracker: blazepose.Tracker | None = None

    def reset(self) -> None:
        """Forget the person: the next frame is searched with the detector."""
        if self._tracker is not None:
            self._tracker.reset()

    def state(self) -> np.ndarray:
        """(blazepose.TRACKER_STATE_SIZE,) float64 where the person is followed from (`blazepose.Tracker.state`;
        zeros before the first frame)."""
        return np.zeros(blazepose.TRACKER_STATE_SIZE) if self._tracker is None else self._tracker.state()

    def restore(self, state: np.ndarray) -> None:
        """Follow the person from an earlier segmenter's `state()` (a resumed run)."""
        self._ensure_tracker()
        self._tracker.restore(state)

    def _ensure_tracker(self) -> None:
        if self._tracker is None:
            if self._models is None:
                self._models = blazepose.load()
            cfg = self.config
            self._tracker = blazepose.Tracker(self._models, min_detection_score=cfg.min_detection_score,
                                              min_pose_score=cfg.min_pose_score)

    def __call__(self, image_bgr: np.ndarray, guide: PersonGuide | None = None) -> PersonView:
        """The person in `image_bgr` ((H, W, 3) uint8 BGR), the frame after the previous call's.

        Args:
            guide: where the subject is expected (the tracked model's projection), or None. Where the
                square the landmarks placed has wandered from the guide's (another person), or there is
                none yet, the guide's is used instead; and where the person found does not stand where
                the guide's joints are (another person in front of the subject), the view is given up
                for this frame: an empty mask, which leaves this camera out of the frame's silhouettes.
        """
        cfg = self.config
        self._ensure_tracker()
        if guide is not None and (self._tracker.roi is None or wandered(self._tracker.roi, guide.roi)):
            self._tracker.reset()
            self._tracker.roi = guide.roi
        result = self._tracker(image_bgr)
        h, w = image_bgr.shape[:2]
        if result is not None and guide is not None and not guide.agrees(result.landmarks[:33]):
            self._tracker.reset()  # the next frame starts again from the guide
            result = None
        if result is None:
            return PersonView(np.zeros((h, w), np.uint8), np.full((33, 2), np.nan), np.zeros(33), 0.0)
        # {0, 255} uint8 without np.where's int64 image (2 ms at 720 x 1280): the comparison's bools times 255.
        mask = clean_mask(np.greater_equal(result.mask, cfg.threshold).view(np.uint8) * np.uint8(255), cfg.cleanup)
        landmarks = result.landmarks[:33].astype(np.float64)
        return PersonView(mask, landmarks[:, :2].copy(), landmarks[:, 3].copy(), float(result.pose_score))


def detect_keypoints(take, camera_ids, start: int, stop: int, config: PersonConfig = PersonConfig(),
                     first_views: bool = False, step: int = 1):
    """Body keypoints of frames start, start + step, ... < stop of `take` in the cameras `camera_ids`, each
    camera's person tracked from frame to frame (one `PersonSegmenter` per camera, two cameras at a time in
    threads).

    Returns:
        keypoints_px: (F, C, 33, 2) float64, pixels of the take's images (NaN where none was found);
        visibility: (F, C, 33) float64 in [0, 1];
        with `first_views`, also the C `PersonView`s of frame `start` (masks included).
    """
    from concurrent.futures import ThreadPoolExecutor

    from skintrack.threads import opencv_threads

    ids = [int(i) for i in camera_ids]
    people = [PersonSegmenter(config) for _ in ids]
    keypoints, visibility, first = [], [], None
    with ThreadPoolExecutor(max_workers=2) as pool, opencv_threads(1):
        for frame in take.frames(start, stop, masks=False, only=range(start, stop, step)):
            views = list(pool.map(lambda k: people[k](frame.images[ids[k]]), range(len(ids))))
            first = views if first is None else first
            keypoints.append(np.stack([v.keypoints_px for v in views]))
            visibility.append(np.stack([v.visibility for v in views]))
    out = np.array(keypoints, dtype=np.float64), np.array(visibility, dtype=np.float64)
    return (*out, first) if first_views else out
