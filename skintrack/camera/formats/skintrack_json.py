"""skintrack's own calibration JSON.

    {"format": "skintrack-calibration", "version": 1, "units": "m",
     "cameras": [{"name": "01", "width": 1034, "height": 778,
                  "K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "dist": [k1, k2, p1, p2, k3],
                  "cam_from_world": [[...4 rows of 4...]]}, ...]}

Matrices are row-major nested lists; cam_from_world maps world points (metres) to the OpenCV camera frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.camera.formats.common import check_unique_names, make_camera, rigid_from_rt
from skintrack.documents import load_json
from skintrack.errors import InputError, require_file
from skintrack.io_utils import write_json_atomic

FORMAT = "skintrack-calibration"
VERSION = 1


def read_json_calibration(path: str | Path) -> tuple[Camera, ...]:
    """Read cameras from a skintrack calibration JSON file."""
    path = require_file(path, "calibration file")
    data = load_json(path, "calibration file")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"not a skintrack calibration (expected \"format\": \"{FORMAT}\")", path)
    if data.get("version") != VERSION:
        raise InputError(f"unsupported version {data.get('version')!r} (expected {VERSION})", path)
    if data.get("units", "m") != "m":
        raise InputError(f"units must be \"m\", got {data.get('units')!r}", path)
    entries = data.get("cameras")
    if not isinstance(entries, list):
        raise InputError("'cameras' must be a list", path)
    cameras = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise InputError(f"camera {i} is not an object", path)
        missing = [k for k in ("name", "width", "height", "K", "dist", "cam_from_world") if k not in e]
        if missing:
            raise InputError(f"camera {i}: missing {', '.join(missing)}", path)
        try:
            M = np.asarray(e["cam_from_world"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"camera {e['name']}: cam_from_world is not numeric", path) from None
        if M.shape != (4, 4) or not np.allclose(M[3], [0, 0, 0, 1]):
            raise InputError(f"camera {e['name']}: cam_from_world must be 4x4 with last row 0 0 0 1", path)
        M = rigid_from_rt(M[:3, :3], M[:3, 3], f"camera {e['name']}", path)
        try:
            K = np.asarray(e["K"], dtype=np.float64)
            dist = np.asarray(e["dist"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"camera {e['name']}: K or dist is not numeric", path) from None
        cameras.append(make_camera(path, e["name"], e["width"], e["height"], K, dist, M))
    check_unique_names(cameras, path)
    return tuple(cameras)


def write_json_calibration(path: str | Path, cameras: Sequence[Camera]) -> Path:
    """Write `cameras` as skintrack calibration JSON (atomically)."""
    path = Path(path)
    check_unique_names(cameras, path)
    data = {
        "format": FORMAT,
        "version": VERSION,
        "units": "m",
        "cameras": [
            {
                "name": c.name,
                "width": c.width,
                "height": c.height,
                "K": c.K.tolist(),
                "dist": c.dist.tolist(),
                "cam_from_world": c.cam_from_world.tolist(),
            }
            for c in cameras
        ],
    }
    write_json_atomic(path, data)
    return path
