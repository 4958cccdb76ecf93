"""C3D export of the joints (the `c3d` package: pip install 'skintrack[c3d]').

One point per bone head, labelled with the bone's name, in millimetres, in the take's world frame
(+Z up, as motion-capture labs and their C3D readers expect; the TRC and BVH exports turn it to +Y up
instead), at the take's frame rate, frames numbered from 1. The POINT group has LABELS, UNITS ("mm"),
RATE, SCALE (negative: the samples are floats) and DESCRIPTIONS ("joint centre"); TRIAL has the first
and last frame; the header gives the frame count (POINT:LONG_FRAMES beyond 65535 frames). Residuals
are 0 (a tracked joint is always "seen"); no analog channels.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.io_utils import atomic_path

#: C3D labels are at most 30 characters in most readers (Vicon, Visual3D).
MAX_LABEL = 30


def c3d_labels(bone_names) -> list[str]:
    """Unique labels of at most `MAX_LABEL` characters for the bones, in their order."""
    out, seen = [], set()
    for name in bone_names:
        label = str(name)[:MAX_LABEL]
        k = 1
        while label in seen:
            k += 1
            suffix = f"_{k}"
            label = str(name)[:MAX_LABEL - len(suffix)] + suffix
        seen.add(label)
        out.append(label)
    return out


def write_c3d(path: str | Path, motion) -> Path:
    """Write the joints of `motion` (a `Motion`: bone_heads_world (F, B, 3) float64, world frame,
    metres) to the C3D file `path`, atomically."""
    try:
        import c3d
    except ImportError:
        raise InputError("C3D export needs the c3d package: pip install 'skintrack[c3d]'") from None
    heads_mm = np.asarray(motion.bone_heads_world, dtype=np.float64) * 1000.0
    n_frames, n_points = heads_mm.shape[:2]
    if n_frames == 0:
        raise InputError("the motion has no frames to export", motion.path)
    writer = c3d.Writer(point_rate=float(motion.fps), point_scale=-1.0, point_units="mm")
    writer.set_point_labels(c3d_labels(motion.bone_names))
    descriptions, width = c3d.Writer.pack_labels(["joint centre"] * n_points)  # n_points strings of `width`
    writer.point_group.add_str("DESCRIPTIONS", "Channel descriptions.", descriptions, width, n_points)
    points = np.zeros((n_points, 5), np.float32)  # x, y, z, residual, camera mask
    no_analog = np.zeros((0, 0), np.float32)
    for f in range(n_frames):
        points[:, :3] = heads_mm[f]
        writer.add_frames([(points.copy(), no_analog)])
    with atomic_path(path, suffix=".c3d") as tmp, open(tmp, "wb") as handle, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data")  # none is meant: joints only
        writer.write(handle)
    return Path(path)
