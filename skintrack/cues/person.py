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

    def __call__(self, image_bgr: np.ndarray) -> PersonView:
        """The person in `image_bgr` ((H, W, 3) uint8 BGR), the frame after the previous call's."""
        cfg = self.config
        if self._tracker is None:
            if self._models is None:
                self._models = blazepose.load()
            self._tracker = blazepose.Tracker(self._models, min_detection_score=cfg.min_detection_score,
                                              min_pose_score=cfg.min_pose_score)
        result = self._tracker(image_bgr)
        h, w = image_bgr.shape[:2]
        if result is None:
            return PersonView(np.zeros((h, w), np.uint8), np.full((33, 2), np.nan), np.zeros(33), 0.0)
        mask = clean_mask(np.where(result.mask >= cfg.threshold, 255, 0).astype(np.uint8), cfg.cleanup)
        landmarks = result.landmarks[:33].astype(np.float64)
        return PersonView(mask, landmarks[:, :2].copy(), landmarks[:, 3].copy(), float(result.pose_score))
