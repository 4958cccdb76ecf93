"""A start pose from triangulated 2D keypoints: the model's joints land on a posed subject's."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.geometry import so3
from skintrack.track.keypoint_start import KEYPOINT_BONES, fit_start_pose, triangulate_keypoints

UP = np.array([0.0, 0.0, 1.0])


def _ring_cameras(n: int = 4) -> list[Camera]:
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        centre = np.array([3.5 * np.cos(a), 3.5 * np.sin(a), 1.6])
        z = np.array([0.0, 0.0, 0.9]) - centre
        z /= np.linalg.norm(z)
        x = np.cross(z, UP)
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, -R @ centre
        K = np.array([[900.0, 0, 479.5], [0, 900.0, 539.5], [0, 0, 1]])
        cams.append(Camera(f"{i}", 960, 1080, K, np.zeros(5), M))
    return cams


def _posed_subject(model, rng):
    """A non-rest pose (a lunge with an arm up) at a random heading, and its joints in the world."""
    theta = np.zeros(model.n_dofs)
    for name, deg in {"upperleg01.R.flex": 50, "lowerleg01.R.flex": 60, "upperleg01.L.abd": 20,
                      "upperarm01.L.abd": 80, "lowerarm01.L.flex": 40, "upperarm01.R.flex": 30,
                      "spine03.lbend": 15}.items():
        theta[model.dof_names.index(name)] = np.deg2rad(deg)
    theta = model.clip(theta)
    R = so3.exp(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])) @ so3.exp(np.array([np.pi / 2, 0.0, 0.0]))
    world_from_model = np.eye(4)
    world_from_model[:3, :3] = R
    world_from_model[:3, 3] = [0.2, -0.1, 0.95]
    joints, _ = model.joints_and_jacobian(theta)
    return theta, world_from_model, joints @ R.T + world_from_model[:3, 3]


def test_the_fitted_joints_land_on_the_keypoints(builtin_model, rng):
    model = builtin_model
    cams = _ring_cameras()
    theta, world_from_model, joints_w = _posed_subject(model, rng)
    names = list(KEYPOINT_BONES)
    bones = [model.bone_names.index(KEYPOINT_BONES[n]) for n in names]
    uv = np.stack([c.project(joints_w[bones]) for c in cams]) + rng.normal(0, 1.0, (4, len(names), 2))
    confidence = np.full((4, len(names)), 0.9)
    confidence[1, :3] = 0.1  # a few keypoints unsure in one camera
    uv[2, 5] += [80.0, 0.0]  # and one wrong detection
    start = fit_start_pose(model, triangulate_keypoints(cams, uv, confidence), names, UP)
    assert start.names == tuple(names)
    assert start.mean_error_m < 0.02 and np.max(start.joint_error_m) < 0.05, start.joint_error_m
    # Every bone of the fitted model (head and hands too) is near the subject's.
    fitted, _ = model.joints_and_jacobian(start.theta)
    fitted_w = fitted @ start.world_from_model[:3, :3].T + start.world_from_model[:3, 3]
    assert np.mean(np.linalg.norm(fitted_w - joints_w, axis=1)) < 0.04
    assert np.all(start.theta >= model.lower) and np.all(start.theta <= model.upper)


def test_too_few_keypoints_is_a_clear_error(builtin_model, rng):
    cams = _ring_cameras()
    _, _, joints_w = _posed_subject(builtin_model, rng)
    names = list(KEYPOINT_BONES)
    bones = [builtin_model.bone_names.index(KEYPOINT_BONES[n]) for n in names]
    uv = np.stack([c.project(joints_w[bones]) for c in cams])
    confidence = np.zeros((4, len(names)))
    confidence[:, :5] = 1.0
    with pytest.raises(InputError, match="only 5 body keypoints could be triangulated"):
        fit_start_pose(builtin_model, triangulate_keypoints(cams, uv, confidence), names, UP)
