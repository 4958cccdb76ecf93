"""A start pose from 2D body keypoints: triangulated with the calibration, then the model fitted to
them by inverse kinematics within its limits. For takes whose first frame is not a rest pose.

The keypoints are named as `KEYPOINT_BONES` lists them (the subject's left and right); each names
the tracked bone whose head (the joint at its start) sits at that keypoint. The model is placed
upright (its up axis on the world's up), facing where the subject's hips and shoulders say it faces,
with its root over the hips' midpoint; the IK then fits every DoF (root included) to the joints.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.geometry.triangulate import Triangulated, triangulate_robust
from skintrack.synth.retarget import Targets, solve_ik

log = logging.getLogger(__name__)

#: Body keypoint name -> the default rig's bone whose head is that joint (subject's left and right).
KEYPOINT_BONES: dict[str, str] = {
    "left_shoulder": "upperarm01.L", "right_shoulder": "upperarm01.R",
    "left_elbow": "lowerarm01.L", "right_elbow": "lowerarm01.R",
    "left_wrist": "wrist.L", "right_wrist": "wrist.R",
    "left_hip": "upperleg01.L", "right_hip": "upperleg01.R",
    "left_knee": "lowerleg01.L", "right_knee": "lowerleg01.R",
    "left_ankle": "foot.L", "right_ankle": "foot.R",
}
#: Fewest fitted joints for a start pose.
MIN_JOINTS = 8


@dataclass(frozen=True, eq=False)
class KeypointStart:
    """A start pose fitted to triangulated keypoints.

    Attributes:
        world_from_model: (4, 4) float64 model frame -> world frame (upright, facing the subject's way).
        theta: (D,) float64 pose within the model's limits.
        names: (N,) the keypoints fitted.
        joints_world: (N, 3) float64 triangulated keypoints, world frame, metres.
        joint_error_m: (N,) float64 distance of each fitted joint from its keypoint, metres.
        reprojection_px: (N,) float64 the triangulation's RMS reprojection error, pixels.
    """

    world_from_model: np.ndarray
    theta: np.ndarray
    names: tuple[str, ...]
    joints_world: np.ndarray
    joint_error_m: np.ndarray
    reprojection_px: np.ndarray

    @property
    def mean_error_m(self) -> float:
        return float(np.mean(self.joint_error_m))


def triangulate_keypoints(cameras: Sequence, keypoints_px: np.ndarray, confidence: np.ndarray,
                          min_confidence: float = 0.5, max_error_px: float = 20.0) -> Triangulated:
    """Triangulate K named keypoints detected in C cameras.

    Args:
        cameras: C cameras.
        keypoints_px: (C, K, 2) float64 detections, image pixels (pixel centres at integers).
        confidence: (C, K) float64 in [0, 1]; detections below `min_confidence` are not used.
        max_error_px: views reprojecting farther are dropped (`triangulate_robust`).
    """
    keypoints_px = np.asarray(keypoints_px, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    weights = np.where(confidence >= min_confidence, confidence, 0.0)
    return triangulate_robust(cameras, keypoints_px.transpose(1, 0, 2), weights.T, max_error_px=max_error_px)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-9:
        raise InputError("the keypoints give no direction for the subject (hips or shoulders coincide)")
    return v / n


def facing_placement(model, joints_model_rest: dict[str, np.ndarray], joints_world: dict[str, np.ndarray],
                     up_world: np.ndarray) -> np.ndarray:
    """world_from_model (4, 4): model up on `up_world`, the model's left (hips and shoulders, rest pose)
    on the subject's, and the model's root head over the subject's hip midpoint.

    Args:
        joints_model_rest: keypoint name -> (3,) the model's joint at rest, model frame.
        joints_world: keypoint name -> (3,) the subject's triangulated joint, world frame.
        up_world: (3,) unit world up.
    """
    def left(joints: dict[str, np.ndarray]) -> np.ndarray:
        pairs = [("left_hip", "right_hip"), ("left_shoulder", "right_shoulder")]
        found = [joints[a] - joints[b] for a, b in pairs if a in joints and b in joints]
        if not found:
            raise InputError("the start pose needs both hips or both shoulders among the keypoints")
        return np.sum(found, axis=0)

    up_m = _unit(np.asarray(model.up_axis, dtype=np.float64))
    left_m = left(joints_model_rest)
    left_m = _unit(left_m - (left_m @ up_m) * up_m)
    left_w = left(joints_world)
    left_w = _unit(left_w - (left_w @ up_world) * up_world)
    frame_m = np.column_stack([left_m, up_m, np.cross(left_m, up_m)])
    frame_w = np.column_stack([left_w, up_world, np.cross(left_w, up_world)])
    R = frame_w @ frame_m.T
    hips_w = [joints_world[k] for k in ("left_hip", "right_hip") if k in joints_world]
    hips_m = [joints_model_rest[k] for k in ("left_hip", "right_hip") if k in joints_model_rest]
    centre_w = np.mean(hips_w, axis=0) if len(hips_w) == 2 else np.mean(list(joints_world.values()), axis=0)
    centre_m = np.mean(hips_m, axis=0) if len(hips_w) == 2 else np.mean(
        [joints_model_rest[k] for k in joints_world], axis=0)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = centre_w - R @ centre_m
    return M


def fit_start_pose(model, triangulated: Triangulated, names: Sequence[str], up_world: np.ndarray,
                   bones: dict[str, str] = KEYPOINT_BONES) -> KeypointStart:
    """The model's pose that puts its joints on the triangulated keypoints.

    Args:
        model: the subject (`BodyModel`).
        triangulated: K triangulated keypoints (`triangulate_keypoints`), in `names` order.
        names: (K,) keypoint names; those in `bones` with a finite point are fitted.
        up_world: (3,) unit world up.
        bones: keypoint name -> model bone name.

    Raises:
        InputError: fewer than `MIN_JOINTS` keypoints triangulated, or a bone missing from the model.
    """
    index = {n: b for b, n in enumerate(model.bone_names)}
    missing = sorted({bones[n] for n in names if n in bones and bones[n] not in index})
    if missing:
        raise InputError(f"the model has no bones {', '.join(missing)} for the keypoint start pose")
    chosen = [k for k, n in enumerate(names) if n in bones and np.all(np.isfinite(triangulated.points_world[k]))]
    if len(chosen) < MIN_JOINTS:
        raise InputError(f"only {len(chosen)} body keypoints could be triangulated (need {MIN_JOINTS}): "
                         "the subject is not seen well enough by two cameras at the start frame")
    fitted = tuple(names[k] for k in chosen)
    points_w = triangulated.points_world[chosen]
    bone_ids = np.array([index[bones[n]] for n in fitted], dtype=np.int64)
    rest_joints, _ = model.joints_and_jacobian(np.zeros(model.n_dofs))
    world_from_model = facing_placement(model, {n: rest_joints[b] for n, b in zip(fitted, bone_ids)},
                                        dict(zip(fitted, points_w)), np.asarray(up_world, dtype=np.float64))
    model_from_world = np.linalg.inv(world_from_model)
    points_m = points_w @ model_from_world[:3, :3].T + model_from_world[:3, 3]
    targets = Targets(bones=bone_ids, positions=points_m[None], vertices=np.zeros(0, np.int64),
                      vertex_positions=np.zeros((1, 0, 3)), vertex_weights=np.zeros(0), scale=1.0,
                      model_from_bvh_rotation=np.eye(3))
    ik = solve_ik(model, targets)
    theta = ik.theta[0]
    log.info("keypoint start pose: %d joints, %.0f mm from the keypoints on average (worst %s, %.0f mm)",
             len(fitted), 1e3 * float(np.mean(ik.joint_error[0])), fitted[int(np.argmax(ik.joint_error[0]))],
             1e3 * float(np.max(ik.joint_error[0])))
    return KeypointStart(world_from_model, theta, fitted, points_w, ik.joint_error[0],
                         triangulated.reprojection_px[chosen])


def keypoint_start_of_take(take, model, frame: int = 0, cue_config=None,
                           up_world: np.ndarray = np.array([0.0, 0.0, 1.0]), detections=None) -> KeypointStart:
    """`fit_start_pose` on the body keypoints the person segmentation finds in `frame` of an opened take.

    Args:
        take: an opened take; model: the subject; cue_config: its `CueConfig` (the person
            segmentation's thresholds), made to use the "person" method.
        up_world: (3,) unit world up.
        detections: per camera the keypoints already found in `frame`, ((33, 2) pixels, (33,) visibility),
            or None for a camera without; None: detect them here.
    """
    import dataclasses

    from skintrack.cues.extract import CueConfig
    from skintrack.cues.from_take import cues_at_frame
    from skintrack.cues.person import KEYPOINT_NAMES

    if detections is None:
        config = cue_config if cue_config is not None else CueConfig()
        config = dataclasses.replace(config, flow=False,
                                     silhouette=dataclasses.replace(config.silhouette, method="person"))
        _, cues = cues_at_frame(take, frame, config)
        detections = [(c.person.keypoints_px, c.person.visibility) for c in cues.cameras]
    none = (np.full((33, 2), np.nan), np.zeros(33))
    detections = [d if d is not None else none for d in detections]
    found = [bool(np.any(np.isfinite(d[0]) & (d[1][:, None] > 0))) for d in detections]
    log.info("keypoint start pose at frame %d: a person found in %d of %d cameras", frame, sum(found), len(found))
    keypoints = np.stack([d[0] for d in detections])
    confidence = np.stack([d[1] for d in detections])
    triangulated = triangulate_keypoints(take.cameras, keypoints, confidence)
    return fit_start_pose(model, triangulated, KEYPOINT_NAMES, up_world)
