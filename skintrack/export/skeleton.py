"""Per-frame bone transforms of a tracked motion in the Y-up output frame, shared by the exporters.

From the model's forward kinematics (`BodyModel.bone_transforms`, no skinning), placed in the world
by world_from_model and turned Y-up by `axes.yup_from_world`: ``out_from_bone = out_from_world @ world_from_model @
model_from_bone(theta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError
from skintrack.export.axes import yup_from_world
from skintrack.export.motion import Motion


@dataclass(frozen=True, eq=False)
class PosedSkeleton:
    """A motion's bones in the output frame.

    Attributes:
        bone_names: (B,) names, in the model's (topological) order.
        parents: (B,) int64 parent index, -1 for a root.
        out_from_model: (4, 4) float64 rigid placement of the model frame in the output frame.
        out_from_bone_rest: (B, 4, 4) float64 bind pose of each bone, output frame.
        out_from_bone: (F, B, 4, 4) float64 posed bones, output frame.
        has_translation: (B,) bool, bones with translational DoFs (besides any root).
        fps: frame rate.
    """

    bone_names: tuple[str, ...]
    parents: np.ndarray
    out_from_model: np.ndarray
    out_from_bone_rest: np.ndarray
    out_from_bone: np.ndarray
    has_translation: np.ndarray
    fps: float

    @property
    def n_frames(self) -> int:
        return int(self.out_from_bone.shape[0])


def pose_skeleton(model, motion: Motion, up: str = "z") -> PosedSkeleton:
    """Pose `model` (a `BodyModel`) with the motion's theta and express the bones in the output frame.

    Raises:
        InputError: the motion's DoF or bone names do not match the model's.
    """
    if tuple(model.dof_names) != tuple(motion.dof_names):
        raise InputError("the motion's dof_names differ from the model's (wrong model or spec?)", motion.path)
    if tuple(model.bone_names) != tuple(motion.bone_names):
        raise InputError("the motion's bone_names differ from the model's (wrong model or spec?)", motion.path)
    out_from_model = yup_from_world(up) @ motion.world_from_model
    model_from_bone = np.asarray(model.bone_transforms(motion.theta)[0], dtype=np.float64)
    rest = np.asarray(model.rig.model_from_bone_rest, dtype=np.float64)
    has_t = np.zeros(len(model.bone_names), dtype=bool)
    for d in model.dofs:
        if d.kind == "trans":
            has_t[int(d.bone)] = True
    return PosedSkeleton(
        bone_names=tuple(model.bone_names),
        parents=np.asarray(model.parents, dtype=np.int64),
        out_from_model=out_from_model,
        out_from_bone_rest=out_from_model @ rest,
        out_from_bone=out_from_model @ model_from_bone,
        has_translation=has_t,
        fps=motion.fps,
    )


def local_transforms(out_from_bone: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """parent_from_bone (..., B, 4, 4) from out_from_bone (..., B, 4, 4); a root's parent is the output frame."""
    local = np.array(out_from_bone, dtype=np.float64, copy=True)
    for b, p in enumerate(parents):
        if p >= 0:
            local[..., b, :, :] = np.linalg.inv(out_from_bone[..., p, :, :]) @ out_from_bone[..., b, :, :]
    return local
