"""Procedural motions in a model's own DoF, for the demo and for tests that need no motion file.

`stepping_motion` is a marching step in place with swinging arms, a twisting trunk and a slow turn,
written with the DoF names of the packaged 46-DoF specs (Anny and the built-in subject): positive
hip and shoulder flexion swing the limb forwards, positive knee and elbow flexion bend them. DoFs a
model lacks are left at zero; every frame is clipped to the model's limits.
"""

from __future__ import annotations

import numpy as np

from skintrack.errors import InputError


def stepping_motion(model, seconds: float, fps: float, rest_frames: int = 5, blend_frames: int = 10) -> np.ndarray:
    """theta (F, D) float64: rest pose, a smooth blend, then `seconds` of stepping in place.

    The amplitudes ease in over the blend, so the first `rest_frames` frames are exactly the rest
    pose (what init.json places) and the motion starts without a jump.
    """
    if not (seconds > 0 and fps > 0) or rest_frames < 1 or blend_frames < 0:
        raise InputError("procedural motion needs seconds > 0, fps > 0, rest_frames >= 1, blend_frames >= 0")
    n_motion = int(round(seconds * fps))
    F = rest_frames + blend_frames + n_motion
    t = np.maximum(np.arange(F) - rest_frames, 0) / fps
    ease = np.clip((np.arange(F) - rest_frames) / max(blend_frames, 1), 0.0, 1.0)
    ease = ease * ease * (3.0 - 2.0 * ease)
    phase = 2.0 * np.pi * 0.8 * t  # 0.8 steps per second per leg
    deg = np.deg2rad
    curves = {
        "upperleg01.L.flex": deg(35) * np.maximum(np.sin(phase), 0.0),
        "upperleg01.R.flex": deg(35) * np.maximum(-np.sin(phase), 0.0),
        "lowerleg01.L.flex": deg(60) * np.maximum(np.sin(phase), 0.0),
        "lowerleg01.R.flex": deg(60) * np.maximum(-np.sin(phase), 0.0),
        "upperarm01.L.flex": deg(-30) * np.sin(phase),
        "upperarm01.R.flex": deg(30) * np.sin(phase),
        "lowerarm01.L.flex": deg(35) + deg(15) * np.sin(phase),
        "lowerarm01.R.flex": deg(35) - deg(15) * np.sin(phase),
        "spine03.twist": deg(8) * np.sin(phase),
        "neck01.twist": deg(-6) * np.sin(phase),
        "root.ry": deg(45) * np.sin(2.0 * np.pi * t / (2.0 * max(seconds, 1e-9))),
    }
    theta = np.zeros((F, model.n_dofs))
    for name, curve in curves.items():
        if name in model.dof_names:
            theta[:, model.dof_names.index(name)] = ease * curve
    return np.clip(theta, model.lower, model.upper)
