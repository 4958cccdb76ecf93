"""A cross-check of a tracked motion without ground truth: its joints against body keypoints detected
in every camera by the person model (`skintrack.cues.person`) and triangulated with the calibration.

The tracker uses those keypoints only to place its first frame; after that it follows silhouettes and
flow, so the distance is an independent measure of where the limbs are (within the detector's own
error and the difference between its joint positions and the model's: a detector's hip keypoint is
not the model's hip joint, so a few centimetres are the floor).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class KeypointCheck:
    """Tracked joints against triangulated keypoints.

    Attributes:
        names: (N,) keypoint names (`keypoint_start.KEYPOINT_BONES`).
        bones: (N,) the model bones compared with them.
        distance_m: (F, N) float64 distance per frame and joint, metres; NaN where the keypoint was not
            triangulated (seen by fewer than two cameras) or the frame not checked.
    """

    names: tuple[str, ...]
    bones: tuple[str, ...]
    distance_m: np.ndarray

    @property
    def per_joint_m(self) -> np.ndarray:
        """(N,) mean over the frames where each joint was triangulated (NaN if never)."""
        with np.errstate(all="ignore"):
            counts = np.isfinite(self.distance_m).sum(axis=0)
            sums = np.nansum(self.distance_m, axis=0)
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)

    @property
    def mean_m(self) -> float:
        """Mean over every triangulated joint of every checked frame."""
        d = self.distance_m[np.isfinite(self.distance_m)]
        return float(d.mean()) if d.size else float("nan")

    @property
    def frames(self) -> int:
        """Frames with at least one triangulated joint."""
        return int(np.count_nonzero(np.isfinite(self.distance_m).any(axis=1)))


class KeypointCollector:
    """Builds a `KeypointCheck` from the person views of the frames it is given (`add`), so that a pass
    over the take that runs the person model anyway (`capture.measure_silhouettes`) can feed it.

    Args:
        motion: a tracked `Motion` (bone heads in the world frame); cameras: the take's C cameras.
    """

    def __init__(self, motion, cameras):
        from skintrack.cues.person import KEYPOINT_NAMES
        from skintrack.track.keypoint_start import KEYPOINT_BONES

        pairs = [(n, b) for n, b in KEYPOINT_BONES.items() if b in motion.bone_names]
        if not pairs:
            raise InputError("the motion has none of the bones the keypoints are compared with", motion.path)
        self.motion, self.cameras = motion, tuple(cameras)
        self.names = tuple(n for n, _ in pairs)
        self.bones = tuple(b for _, b in pairs)
        self._kp_index = [KEYPOINT_NAMES.index(n) for n in self.names]
        self._bone_index = [motion.bone_names.index(b) for b in self.bones]
        self._distance = np.full((motion.n_frames, len(self.names)), np.nan)

    def add(self, index: int, views) -> None:
        """Take frame `index`'s C `PersonView`s, in camera order."""
        from skintrack.track.keypoint_start import triangulate_keypoints

        keypoints = np.stack([v.keypoints_px[self._kp_index] for v in views])
        confidence = np.stack([v.visibility[self._kp_index] for v in views])
        points = triangulate_keypoints(self.cameras, keypoints, confidence).points_world
        self._distance[index] = np.linalg.norm(points - self.motion.bone_heads_world[index, self._bone_index], axis=1)

    def result(self) -> KeypointCheck:
        check = KeypointCheck(self.names, self.bones, self._distance.copy())
        log.info("keypoint cross-check: %d frames, tracked joints %.0f mm from the triangulated keypoints on "
                 "average", check.frames, 1e3 * check.mean_m)
        return check


def keypoint_crosscheck(motion, take, stride: int = 1, person_config=None) -> KeypointCheck:
    """Distances of `motion`'s joints from the keypoints triangulated in every `stride`-th frame of `take`.

    Args:
        motion: a tracked `Motion` (bone heads in the world frame).
        take: the opened take (its cameras' frames, motion frame f = take frame f).
        stride: check every stride-th frame (the person model still sees every frame in between, so it
            keeps following the subject).
        person_config: the `PersonConfig` of the segmentation (default its defaults).
    """
    from skintrack.cues.person import PersonConfig, PersonSegmenter

    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    collector = KeypointCollector(motion, take.cameras)
    people = [PersonSegmenter(person_config or PersonConfig()) for _ in take.cameras]
    for frame in take.frames(0, min(motion.n_frames, take.n_frames), masks=False):
        views = [p(image) for p, image in zip(people, frame.images)]
        if frame.index % stride == 0:
            collector.add(frame.index, views)
    return collector.result()
