"""Joint positions as tables: CSV (world frame, metres) and TRC (OpenSim's marker format, mm, Y up).

CSV: header ``frame,time,<bone>_x,<bone>_y,<bone>_z,...``; one row per frame (frame from 0, time in
seconds), the bone heads in the take's world frame, metres, as in motion.npz.

TRC (OpenSim "PathFileType 4"): tab-separated; the header lines PathFileType, the DataRate/CameraRate/
NumFrames/NumMarkers/Units/OrigDataRate/OrigDataStartFrame/OrigNumFrames names and values, the marker
names (each followed by two empty cells) and X1 Y1 Z1 ... labels, a blank line, then rows
``Frame# Time X1 Y1 Z1 ...`` with Frame# from 1. Joint centres in millimetres in the Y-up output
frame (`skintrack.export.axes`), which is OpenSim's ground frame convention. Markers are named after
their bones, or with markers="pose2sim" by Pose2Sim's joint-centre names (`skintrack.export.markers`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.export.axes import yup_from_world
from skintrack.export.markers import marker_names
from skintrack.io_utils import write_text_atomic


def csv_text(bone_names: tuple[str, ...], bone_heads_world: np.ndarray, fps: float) -> str:
    """CSV of joint positions: bone_heads_world (F, B, 3) float64, world frame, metres."""
    heads = np.asarray(bone_heads_world, dtype=np.float64)
    header = ["frame", "time"] + [f"{n}_{a}" for n in bone_names for a in "xyz"]
    lines = [",".join(header)]
    for f in range(heads.shape[0]):
        values = ",".join(f"{x:.6f}" for x in heads[f].reshape(-1))
        lines.append(f"{f},{f / fps:.6f},{values}")
    return "\n".join(lines) + "\n"


#: TRC units and their factor from metres: OpenSim's tools take either; Pose2Sim's write metres.
TRC_UNITS = {"mm": 1000.0, "m": 1.0}


def trc_text(bone_names: tuple[str, ...], bone_heads_world: np.ndarray, fps: float, file_name: str,
             up: str = "z", units: str = "mm", markers: str = "bones") -> str:
    """TRC of joint centres: bone_heads_world (F, B, 3) float64, world frame, metres -> `units`, Y up.

    The markers are named by `markers`: "bones" (the bone names) or "pose2sim" (`skintrack.export.markers`).
    """
    if units not in TRC_UNITS:
        raise InputError(f"TRC units must be one of {', '.join(TRC_UNITS)}, got {units!r}")
    names = marker_names(bone_names, markers)
    heads = np.asarray(bone_heads_world, dtype=np.float64)
    R = yup_from_world(up)[:3, :3]
    mm = (heads @ R.T) * TRC_UNITS[units]
    n_frames, n_markers = heads.shape[0], heads.shape[1]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{file_name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{fps:.6g}\t{fps:.6g}\t{n_frames}\t{n_markers}\t{units}\t{fps:.6g}\t1\t{n_frames}",
        "\t".join(["Frame#", "Time"] + [f"{n}\t\t" for n in names]).rstrip("\t"),
        "\t".join(["", ""] + [f"{a}{i + 1}" for i in range(n_markers) for a in "XYZ"]),
        "",
    ]
    for f in range(n_frames):
        values = "\t".join(f"{x:.{4 if units == 'mm' else 7}f}" for x in mm[f].reshape(-1))
        lines.append(f"{f + 1}\t{f / fps:.6f}\t{values}")
    return "\n".join(lines) + "\n"


def write_csv(path: str | Path, motion) -> Path:
    """Write the joint-position CSV of `motion` (a `Motion`) to `path`, atomically."""
    write_text_atomic(path, csv_text(motion.bone_names, motion.bone_heads_world, motion.fps))
    return Path(path)


def write_trc(path: str | Path, motion, up: str = "z", units: str = "mm", markers: str = "bones") -> Path:
    """Write the TRC of `motion` (a `Motion`) to `path`, atomically, in `units` ("mm" or "m"), its markers
    named by `markers` ("bones" or "pose2sim")."""
    write_text_atomic(path, trc_text(motion.bone_names, motion.bone_heads_world, motion.fps, Path(path).name, up,
                                     units, markers))
    return Path(path)
